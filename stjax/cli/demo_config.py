"""The configuration of ``stjax demo``: every key, its default, what is allowed and what it means.

A configuration file is TOML (``stjax demo --print-config`` writes the default, with comments) or JSON with the same
tables. Every key is optional. :func:`load_config` validates the whole file before anything runs or is written:
unknown keys (with a did-you-mean), types, ranges, and the relations between keys (``transient_s < horizon_s``,
``Ts`` a multiple of ``dt``, the task inside the arm's workspace); each error is one line naming the key, the value
and what is allowed. ``docs/config.md`` is this table in prose.
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass
from pathlib import Path

from ._common import CliError


@dataclass(frozen=True)
class Key:
    table: str
    name: str
    default: object
    low: float | None = None  # inclusive unless low_open
    high: float | None = None
    doc: str = ""
    low_open: bool = False
    high_open: bool = False

    @property
    def dotted(self):
        return f"{self.table}.{self.name}"

    @property
    def allowed(self) -> str:
        kind = {bool: "true or false", int: "an integer", float: "a number"}[type(self.default)]
        num = (lambda x: str(int(x))) if isinstance(self.default, int) else (lambda x: f"{x:.6g}")  # noqa: E731
        if self.low is None and self.high is None:
            return kind
        if self.low is not None and self.high is not None:
            return (f"{kind} in {'(' if self.low_open else '['}{num(self.low)}, {num(self.high)}"
                    f"{')' if self.high_open else ']'}")
        return f"{kind} {'>' if self.low_open else '>='} {num(self.low)}" if self.high is None else \
            f"{kind} {'<' if self.high_open else '<='} {num(self.high)}"


TABLES = {
    "arm": "The arm paper's arm and task: PD+ against super-twisting (ST) on the paper's disturbance "
           "F = -0.8 cos(2t + 0.5q + 0.2qd) N m per joint, and the certificate of the ST gains.",
    "monte_carlo": "A Monte Carlo batch of the ST loop under the random-phase family "
                   "F = -A cos(2t + 0.5q + 0.2qd + phi), phi ~ U[0, 2 pi), A ~ U[0, amplitude_max] per joint.",
    "tuning": "A short gain tuning of the arm's super-twisting controller (`stjax tune arm-st`: per-joint k1, k2 "
              "and surface slope, certified by construction for the random-phase family's worst-case L, at the "
              "2.5 N m limit), then the tuned gains, the paper's and the tuner's start on the same held-out "
              "realisations. The tuner's other settings are its defaults (docs/tuning.md).",
    "exo": "The exoskeleton paper's case 4: both joints on qr = (-15, 20) sin(0.5 t) deg, from rest, ISTSMC "
           "sampled at Ts = 0.01 s (STSMC beside it).",
}

KEYS = [
    Key("arm", "horizon_s", 4.0, 0.0, 19.0, "simulated part of the paper's 19 s task [s]", low_open=True),
    Key("arm", "transient_s", 1.0, 0.0, None, "'after transient' metrics from this time on [s]; < horizon_s"),
    Key("arm", "dt", 1e-3, 0.0, 0.01, "plant RK4 step [s]", low_open=True),
    Key("arm", "Ts", 1e-3, 0.0, 0.1, "ST controller sample period (zero-order hold) [s]; a multiple of dt",
        low_open=True),
    Key("arm", "k1", 63.0, 0.0, None, "ST gain k1 (the paper's 63)", low_open=True),
    Key("arm", "k2", 1980.0, 0.0, None, "ST gain k2 (the paper's 1980)", low_open=True),
    Key("arm", "slope", 2.9, 0.0, None, "sliding-surface slope: sigma = de/dt + slope e [1/s]", low_open=True),
    Key("arm", "pitch", -0.3, -math.pi, math.pi, "tool pitch of the task [rad] (the paper's -0.3)"),
    Key("arm", "z", 0.066, -1.0, 1.0, "height of the task's straight-line path [m] (the paper's 0.066); the whole "
        "path must be inside the arm's workspace"),
    Key("monte_carlo", "realisations", 1000, 1, 1_000_000, "number of random realisations"),
    Key("monte_carlo", "horizon_s", 4.0, 0.0, 19.0, "simulated time per realisation [s]", low_open=True),
    Key("monte_carlo", "transient_s", 1.0, 0.0, None, "'after transient' metrics from this time on [s]; "
        "< horizon_s"),
    Key("monte_carlo", "seed", 0, 0, 2**31 - 1, "PRNG seed (realisation i uses fold_in(PRNGKey(seed), i))"),
    Key("monte_carlo", "amplitude_max", 0.8, 0.0, 2.5, "A ~ U[0, amplitude_max] N m per joint (the paper's 0.8; "
        "the torque limit is 2.5)"),
    Key("monte_carlo", "tracking_loss_rad", 0.1, 0.0, None, "a realisation has lost tracking when max |e| after "
        "the transient exceeds this on any joint [rad] (a failed realisation counts as lost)", low_open=True),
    Key("monte_carlo", "envelope_realisations", 64, 1, 4096, "realisations (the first ones of the batch) whose "
        "trajectories are recorded for the error-envelope figure; <= realisations"),
    Key("tuning", "enabled", True, doc="run the gain-tuning stage"),
    Key("tuning", "iterations", 8, 1, 10_000, "optimiser iterations (Adam on the antithetic zeroth-order gradient)"),
    Key("tuning", "train_batch", 16, 1, 4096, "realisations of the random-phase family per iteration"),
    Key("tuning", "n_pairs", 2, 1, 256, "antithetic direction pairs per iteration: (2 n_pairs + 1) x train_batch "
        "rollouts per iteration"),
    Key("tuning", "train_horizon_s", 1.0, 0.01, 19.0, "simulated time of each training rollout [s] (dt = 1 ms)"),
    Key("tuning", "heldout_n", 256, 1, 1_000_000, "held-out realisations every design is re-simulated on"),
    Key("tuning", "heldout_horizon_s", 6.0, 5.0, 19.0, "simulated time of each held-out realisation [s]; its "
        "'after transient' metrics start at 5 s", low_open=True),
    Key("tuning", "seed", 0, 0, 2**31 - 1, "PRNG seed of the training batches"),
    Key("tuning", "heldout_seed", 1000, 0, 2**31 - 1, "PRNG seed of the held-out realisations; != seed"),
    Key("exo", "enabled", True, doc="run the exoskeleton stage"),
    Key("exo", "horizon_s", 15.0, 0.0, 60.0, "simulated time [s] (the paper's case 4: 15 s)", low_open=True),
    Key("exo", "transient_s", 4.0, 0.0, None, "'after transient' metrics from this time on [s]; < horizon_s"),
    Key("exo", "k1", 40.0, 0.0, None, "ISTSMC/STSMC gain k1 (the paper's 40)", low_open=True),
    Key("exo", "k2", 200.0, 0.0, None, "ISTSMC/STSMC gain k2 (the paper's 200)", low_open=True),
    Key("exo", "lam", -0.3, -0.5, 0.0, "ISTSMC exponent lambda (the paper's -0.3); STSMC is -0.5",
        low_open=True, high_open=True),
]
_BY_NAME = {k.dotted: k for k in KEYS}


def defaults() -> dict:
    out = {t: {} for t in TABLES}
    for k in KEYS:
        out[k.table][k.name] = k.default
    return out


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def default_toml() -> str:
    """The default configuration as commented TOML (what ``stjax demo --print-config`` writes)."""
    lines = ["# stjax demo configuration (TOML). Every key is optional: delete what you do not change.",
             "# Use it with: stjax demo --config THIS_FILE --out DIR. Reference: docs/config.md.", ""]
    for t, doc in TABLES.items():
        lines += [f"# {doc}", f"[{t}]"]
        for k in KEYS:
            if k.table == t:
                lines.append(f"{k.name} = {_toml_value(k.default)}  # {k.doc}; {k.allowed}")
        lines.append("")
    return "\n".join(lines)


def config_markdown() -> str:
    """``docs/config.md``: the reference of every key (a test keeps the file equal to this)."""
    lines = [_DOC_HEAD]
    for t, doc in TABLES.items():
        lines += [f"## `[{t}]`", "", doc, "", "| key | default | allowed | meaning |", "|---|---|---|---|"]
        lines += [f"| `{k.name}` | `{_toml_value(k.default)}` | {k.allowed} | {k.doc.replace('|', chr(92) + '|')} |"
                  for k in KEYS if k.table == t]
        lines.append("")
    return "\n".join(lines) + _DOC_TAIL


_DOC_HEAD = """# Configuration reference: `stjax demo`

`stjax demo --config FILE --out DIR` reads FILE as TOML (Python's `tomllib`; a `.json` file is read as JSON with
the same tables). Every key is optional and overrides the embedded default; `stjax demo --print-config > my.toml`
writes the default with a comment per key, ready to edit. (This file is generated from
`stjax/cli/demo_config.py`; `tests/test_cli.py` keeps the two equal.)

The whole file is checked before anything runs or is written. Each error is one line on stderr naming the key, the
value and what is allowed, and the command exits with status 2, for example:

```text
stjax demo: error: --config my.toml: unknown key monte_carlo.realisation; did you mean monte_carlo.realisations? ...
stjax demo: error: --config my.toml: monte_carlo.realisations = 0: out of range; allowed: an integer in [1, 1000000]
stjax demo: error: --config my.toml: arm.transient_s = 5.0 is not below arm.horizon_s = 4: the 'after transient' ...
```

Checked besides each key's type and range: `transient_s < horizon_s` in every table (an empty window would
silently give zeros); `arm.Ts` a whole multiple of `arm.dt`; each arm horizon at least 10 steps of `arm.dt`;
`monte_carlo.envelope_realisations <= monte_carlo.realisations`; and the task's path at (`arm.z`, `arm.pitch`)
inside the arm's workspace over the whole 19 s (inverse kinematics at 39 points, before any simulation). Types are
strict: an integer key (`realisations`, `seed`) refuses `1000.0`, a number key accepts `4` or `4.0`, `enabled`
takes only `true` or `false`. A missing, empty or malformed file is refused the same way.
"""

_DOC_TAIL = """
## Example

```toml
# a quicker run: 256 realisations, a 2 s horizon, a shorter tuning, no exoskeleton
[monte_carlo]
realisations = 256
horizon_s = 2.0
transient_s = 0.5

[tuning]
iterations = 4
heldout_n = 64

[exo]
enabled = false
```
"""


def _suggest(name, table=None) -> str:
    pool = [k.name for k in KEYS if k.table == table] if table else list(TABLES)
    best = difflib.get_close_matches(name, pool, n=1, cutoff=0.5)
    if not best:  # a key of another table, or a flat key of an older configuration (mc_realisations)
        tail = name.split("_", 1)[-1] if name.startswith("mc_") else name
        best = difflib.get_close_matches(tail, [k.name for k in KEYS], n=1, cutoff=0.6)
        if best:
            owners = [k.dotted for k in KEYS if k.name == best[0]]
            return f"; did you mean {' or '.join(owners)}?"
        return ""
    return f"; did you mean {(table + '.') if table else ''}{best[0]}?"


def _read(path) -> dict:
    p = Path(path)
    if not p.exists():
        raise CliError(f"--config {path}: no such file")
    if p.is_dir():
        raise CliError(f"--config {path}: is a folder, not a file")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CliError(f"--config {path}: cannot read it: {e}") from None
    if not text.strip():
        raise CliError(f"--config {path}: the file is empty; allowed: TOML (or JSON) tables of keys; "
                       f"`stjax demo --print-config` writes the default")
    if p.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise CliError(f"--config {path}: not valid JSON: {e}") from None
    else:
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise CliError(f"--config {path}: not valid TOML: {e} (a .json file is read as JSON)") from None
    if not isinstance(data, dict):
        raise CliError(f"--config {path}: the top level must be a table of tables "
                       f"({', '.join(f'[{t}]' for t in TABLES)})")
    return data


def _check_value(k: Key, v, src):
    where = f"{src}: {k.dotted} = {json.dumps(v) if not isinstance(v, float) else repr(v)}"
    want = type(k.default)
    if want is bool:
        ok = isinstance(v, bool)
    elif want is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
    else:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool)
    if not ok:
        raise CliError(f"{where}: wrong type; allowed: {k.allowed}")
    if want is float:
        v = float(v)
        if not math.isfinite(v):
            raise CliError(f"{where}: not finite; allowed: {k.allowed}")
    if want is not bool:
        low_bad = k.low is not None and (v <= k.low if k.low_open else v < k.low)
        high_bad = k.high is not None and (v >= k.high if k.high_open else v > k.high)
        if low_bad or high_bad:
            raise CliError(f"{where}: out of range; allowed: {k.allowed}")
    return v


def validate(data: dict, src="config") -> dict:
    """Merge ``data`` over the defaults and check everything that needs no simulation; returns the full config."""
    cfg = defaults()
    for t, table in data.items():
        if t not in TABLES:
            if t in _BY_NAME or any(k.name == t for k in KEYS):
                raise CliError(f"{src}: key {t!r} must be inside its table{_suggest(t)}; allowed tables: "
                               f"{', '.join(TABLES)}")
            raise CliError(f"{src}: unknown table [{t}]{_suggest(t)}; allowed: {', '.join(TABLES)}")
        if not isinstance(table, dict):
            raise CliError(f"{src}: {t} must be a table ([{t}] with keys), got {json.dumps(table)}")
        for name, v in table.items():
            k = _BY_NAME.get(f"{t}.{name}")
            if k is None:
                raise CliError(f"{src}: unknown key {t}.{name}{_suggest(name, t)}; allowed in [{t}]: "
                               f"{', '.join(x.name for x in KEYS if x.table == t)}")
            cfg[t][name] = _check_value(k, v, src)
    for t in ("arm", "monte_carlo", "exo"):
        c = cfg[t]
        if c["transient_s"] >= c["horizon_s"]:
            raise CliError(f"{src}: {t}.transient_s = {c['transient_s']:g} is not below {t}.horizon_s = "
                           f"{c['horizon_s']:g}: the 'after transient' metrics would cover no sample; allowed: "
                           f"transient_s < horizon_s")
    a = cfg["arm"]
    ratio = a["Ts"] / a["dt"]
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise CliError(f"{src}: arm.Ts = {a['Ts']:g} with arm.dt = {a['dt']:g}: Ts must be a whole multiple of dt "
                       f"(>= dt); allowed e.g. Ts = {max(1, round(ratio)) * a['dt']:g}")
    for t in ("arm", "monte_carlo"):
        n = cfg[t]["horizon_s"] / a["dt"]
        if n < 10:
            raise CliError(f"{src}: {t}.horizon_s = {cfg[t]['horizon_s']:g} is only {n:.3g} steps of arm.dt = "
                           f"{a['dt']:g}; allowed: horizon_s >= 10 dt")
    mc = cfg["monte_carlo"]
    if mc["envelope_realisations"] > mc["realisations"]:
        raise CliError(f"{src}: monte_carlo.envelope_realisations = {mc['envelope_realisations']} exceeds "
                       f"monte_carlo.realisations = {mc['realisations']}; allowed: <= realisations")
    tu = cfg["tuning"]
    if tu["heldout_seed"] == tu["seed"]:
        raise CliError(f"{src}: tuning.heldout_seed = {tu['heldout_seed']} equals tuning.seed: the held-out "
                       f"realisations would be the training ones; allowed: heldout_seed != seed")
    return cfg


def load_config(path) -> dict:
    """Read, merge over the defaults and validate a TOML/JSON file (``None``: the defaults)."""
    if path is None:
        return defaults()
    return validate(_read(path), src=f"--config {path}")


def check_task_reachable(cfg, src="config"):
    """The task's path at (pitch, z) must lie in the arm's workspace over the whole 19 s (eager IK on 39 points)."""
    import numpy as np

    from .. import UnreachableTargetError, anthropomorphic_arm, arm_paper_task

    a = cfg["arm"]
    task = arm_paper_task(anthropomorphic_arm(), z_ctrl=np.full(4, a["z"]), pitch=a["pitch"])
    for t in np.linspace(0.0, 19.0, 39):
        try:
            q = np.asarray(task(t))
        except UnreachableTargetError:
            q = np.full(4, np.nan)
        if not np.all(np.isfinite(q)):
            p = np.asarray(task.path(t))
            raise CliError(f"{src}: arm.z = {a['z']:g}, arm.pitch = {a['pitch']:g}: the path leaves the arm's "
                           f"workspace at t = {t:.2g} s (tool point {np.round(p, 4).tolist()} m); allowed: a "
                           f"(z, pitch) whose path the arm can reach, e.g. the paper's z = 0.066, pitch = -0.3")
