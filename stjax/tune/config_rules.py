"""Every setting of ``stjax tune``, checked before anything compiles: one table of rules per recipe.

For each recipe (``arm-st``, ``arm-cst``, ``arm-ist``, ``arm-cist``, ``exo-istsmc``, ``exo-ist``, ``arm-pdplus``)
:data:`RULES` holds, per key, its type, its range and a one-line meaning; :func:`check_config` checks a whole
configuration against them and against the relations between keys, and raises ``ValueError`` with ONE line naming
the key, its value and what is allowed::

    iterations = -5: must be an integer >= 1
    heldout_horizon_s = 1.0: must be > 5 s: the held-out 'after transient' metrics start at 5 s ...

The same table renders ``docs/config.md``'s tuning section (:func:`config_markdown`) and the commented TOML of
``stjax tune NAME --print-config`` (:func:`default_toml`). The defaults themselves stay in
``stjax.tune.cli.DEFAULTS``; a test keeps the two key sets equal.

API::

    RULES: dict[str, dict[str, Rule]]        # recipe -> key -> rule
    check_config(target: str, cfg: dict) -> None   # ValueError (one line) on the first bad key
    default_toml(target: str) -> str         # the defaults as commented TOML
    config_markdown() -> str                 # the markdown reference of all four recipes

Types are strict, as TOML writes them: an integer key refuses ``3.0`` and ``true`` (a TOML boolean is not 1), a
number key takes ``2`` or ``2.0`` but not ``true``, a boolean key takes only ``true``/``false``, a list key a TOML
array of numbers.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

__all__ = ["Rule", "RULES", "check_config", "default_toml", "config_markdown"]

# The held-out verification of the arm recipes computes its 'after transient' metrics from 5 s on
# (stjax.tune.verify.heldout's transient_s, which stjax.tune.run does not override).
ARM_HELDOUT_TRANSIENT_S = 5.0
# Start of the arm tuner: k2 = 1.1 m L must exceed L (1 + REGION_FLOOR) (stjax.tune.params.seeber_region_inv);
# k1 = 1.5 sqrt(m L) then is inside as well (it needs m > 0.873).
_INIT_MARGIN_MIN = (1.0 + 1e-3) / 1.1
_SEED_MAX = 2**31 - 1
# Horizons must be a whole number of steps to this relative tolerance (the one stjax.simulate uses).
_REL_TOL = 1e-9


@dataclass(frozen=True)
class Rule:
    """One key: ``kind`` is ``"int"``, ``"float"``, ``"bool"``, ``"str"`` (one of ``choices``), ``"list"`` (a list
    of numbers, at least one) or ``"range"`` (two numbers ``[lo, hi]`` with ``lo <= hi``); ``low``/``high`` bound
    the value (each element for lists), inclusive unless ``low_open``/``high_open``."""

    kind: str
    doc: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    unit: str = ""
    why: str = ""  # appended to the error message: what a value outside the range would do

    def allowed(self) -> str:
        """What is allowed, as a phrase: 'an integer >= 1', 'a number in (0, 1)', 'one of "zo", "pathwise"'."""
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            return "one of " + ", ".join(json.dumps(c) for c in self.choices)
        noun = {"int": "an integer", "float": "a number", "list": "a list of numbers",
                "range": "a pair [lo, hi] of numbers with lo <= hi"}[self.kind]
        bound = self._bound()
        if not bound:
            return noun
        return f"{noun}, each {bound}" if self.kind in ("list", "range") else f"{noun} {bound}"

    def _bound(self) -> str:
        num = (lambda x: str(int(x))) if self.kind == "int" else (lambda x: f"{x:g}")  # noqa: E731
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            return f"in {'(' if self.low_open else '['}{num(lo)}, {num(hi)}{')' if self.high_open else ']'}"
        if lo is not None:
            return f"{'>' if self.low_open else '>='} {num(lo)}"
        if hi is not None:
            return f"{'<' if self.high_open else '<='} {num(hi)}"
        return ""

    def _in_range(self, x) -> bool:
        if self.low is not None and (x <= self.low if self.low_open else x < self.low):
            return False
        return not (self.high is not None and (x >= self.high if self.high_open else x > self.high))


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _show(v) -> str:
    """A value as TOML would write it (true, "many", [1.0, 2.0])."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    if isinstance(v, (int, str)):
        return json.dumps(v)
    return repr(v)


def _bad(key, v, what):
    return ValueError(f"{key} = {_show(v)}: must be {what}")


def _check_rule(key: str, r: Rule, v):
    if r.kind == "bool":
        ok = isinstance(v, bool)
    elif r.kind == "int":
        ok = _is_int(v) and r._in_range(v)
    elif r.kind == "float":
        ok = _is_num(v) and r._in_range(v)
    elif r.kind == "str":
        ok = isinstance(v, str) and v in r.choices
    else:  # list, range
        ok = (isinstance(v, (list, tuple)) and len(v) >= 1 and all(_is_num(x) and r._in_range(x) for x in v))
        if r.kind == "range":
            ok = ok and len(v) == 2 and v[0] <= v[1]
    if not ok:
        raise _bad(key, v, r.allowed() + (f" ({r.why})" if r.why else ""))


# ---- the tables -------------------------------------------------------------------------------------------------

def _f(doc, low=None, high=None, low_open=False, high_open=False, unit="", why=""):
    return Rule("float", doc, low, high, low_open, high_open, unit=unit, why=why)


def _i(doc, low=None, high=None):
    return Rule("int", doc, low, high)


def _b(doc):
    return Rule("bool", doc)


def _s(doc, *choices):
    return Rule("str", doc, choices=choices)


def _pos(doc, unit="", why=""):
    return _f(doc, 0.0, None, low_open=True, unit=unit, why=why)


def _nonneg(doc):
    return _f(doc, 0.0, None)


# The device scale (the tuner picks GPU sizes where jax.default_backend() is a GPU).
_SCALE = {
    "scale": _s("problem sizes: auto (gpu where the default JAX backend is a GPU), cpu or gpu", "auto", "cpu", "gpu"),
    "gpu_train_batch": _i("at the GPU scale: realisations per design and iteration (at least)", 1),
    "gpu_heldout_n": _i("at the GPU scale: held-out realisations per design (at least)", 1),
}
_SEEDS = {
    "seed": _i("PRNG seed of the training batches, the perturbation directions and the baselines", 0, _SEED_MAX),
    "heldout_seed": _i("PRNG seed of the held-out realisations", 0, _SEED_MAX),
}
_OPTIMISER = {
    "iterations": _i("optimiser iterations (Adam steps; the checkpoint is written after each)", 1),
    "learning_rate": _pos("Adam's first step size in the raw coordinates (0.25: a 28 % change of a gain)"),
    "lr_final": _pos("Adam's last step size (cosine decay from learning_rate)"),
    "sigma": _pos("zeroth-order smoothing radius in the raw coordinates"),
    "n_pairs": _i("antithetic direction pairs per iteration: (2 n_pairs + 1) x train_batch rollouts", 1),
    "refresh": _i("iterations (CMA-ES: generations) on one training batch before a fresh one is drawn", 1),
    "train_batch": _i("realisations per training batch", 1),
    "cma_sigma0": _pos("CMA-ES's initial step size in the raw coordinates"),
    "rs_radius": _pos("random search: half-width of the box around the start, in the raw coordinates"),
    "baselines": _b("run the derivative-free baselines (CMA-ES and random search) at the tuner's rollouts"),
    "baseline_budget_factor": _pos("the baselines' rollouts = this x the tuner's"),
    "hand_grid": _b("verify the hand-tuned grid beside the tuned design"),
}
_OBJECTIVE = {
    "w_chattering": _nonneg("weight of the chattering index (per N m/s) against the log tracking aggregate"),
    "w_saturation": _nonneg("weight of the saturated-time fraction"),
    "w_lost": _nonneg("weight of the lost-tracking share"),
    "w_cvar": _f("weight of the CVaR tail against the mean in the tracking aggregate", 0.0, 1.0),
    "cvar_alpha": _f("CVaR level: the tail is the worst (1 - cvar_alpha) share of the batch", 0.0, 1.0,
                     low_open=True, high_open=True),
    "heldout_n": _i("held-out realisations every design is re-simulated on (exact law, full horizon)", 1),
}

_ARM = {
    **_SEEDS,
    "dt": _f("plant RK4 step and controller period [s]; divides train_horizon_s and heldout_horizon_s", 0.0, 0.1,
             low_open=True, unit="s"),
    "train_horizon_s": _f("simulated time of each training rollout [s] (its transient: min(5, horizon / 2))", 0.0,
                          19.0, low_open=True, unit="s"),
    **_OPTIMISER,
    "estimator": _s("gradient estimator: zeroth-order, pathwise (smoothed law) or their variance-weighted mix",
                    "zo", "pathwise", "mix"),
    "zo_directions": _s("zeroth-order perturbation directions", "gaussian", "orthogonal"),
    "rs_radius": _pos("random search box half-width in log space (slopes 20 e^{+-3}: 1 to 400)"),
    "family": _s("the disturbance family of the training and held-out rollouts: the arm paper's random-phase family, "
                 "or it plus one load pulse beyond the torque limit (stjax.random_overload_disturbance; lost "
                 "tracking excused from the pulse to window_grace_s after it; docs/windup.md)", "random-phase",
                 "overload"),
    "window_grace_s": _nonneg("family = 'overload': lost tracking is excused until this long after the pulse [s]"),
    "init_margin": _f("the start's Levant margin m (k1 = 1.5 sqrt(m L), k2 = 1.1 m L); inside the Seeber-Horn "
                      f"region needs m > {_INIT_MARGIN_MIN:.4g}", _INIT_MARGIN_MIN, None, low_open=True),
    "init_slope": _f("the start's surface slope [1/s] (the parameterisation's floor is 0.1)", 0.1, None,
                     low_open=True),
    **_OBJECTIVE,
    "heldout_horizon_s": _f("simulated time of each held-out realisation [s]; > heldout_transient_s (5 s unless "
                            "set)", 0.0, 19.0, low_open=True, unit="s", why="the task lasts 19 s"),
    "heldout_transient_s": _nonneg("held-out 'after transient' metrics and the tracking-loss flag from this time "
                                   "on [s]; < heldout_horizon_s"),
    "L_samples": _i("extra sampled L over this many draws (0: the exact worst case only)", 0),
    "extra_cma_factor": _nonneg("> 0: CMA-ES also with this x the tuner's rollouts"),
    "plots": _b("write the figures (false: tuned.json only)"),
    "hand_margins": Rule("list", "Levant margins m of the hand grid", 0.0, None, low_open=True),
    "hand_slopes": Rule("list", "surface slopes of the hand grid [1/s]", 0.0, None, low_open=True),
    "torque_limit": _pos("actuator limit on every joint [N m]", unit="N m",
                         why="the actuator limit in N m; 0 would leave no torque to track with"),
}

RULES: dict[str, dict[str, Rule]] = {
    "arm-st": {**_ARM, **_SCALE, "kind": _s("the law tuned (arm-st: the plain super-twisting law)", "st")},
    "arm-cst": {**_ARM, **_SCALE, "kind": _s("the law tuned (arm-cst: the conditioned super-twisting law; the plain one "
                                   "is tuned beside it)", "cst")},
    "arm-ist": {**_ARM, **_SCALE, "kind": _s("the law tuned (arm-ist: the proper implicit super-twisting law, "
                                             "Seeber & Andritsch 2025, built for Ts = dt)", "ist")},
    "arm-cist": {**_ARM, **_SCALE, "kind": _s("the law tuned (arm-cist: the conditioned implicit super-twisting law; "
                                              "the plain implicit one is tuned beside it)", "cist")},
    "exo-istsmc": {
        **_SEEDS,
        "dt": _f("plant RK4 step [s]; divides Ts", 0.0, 0.1, low_open=True, unit="s"),
        "Ts": _f("controller period (the paper's Table 1) [s]; a whole multiple of dt, divides the horizons", 0.0,
                 1.0, low_open=True, unit="s"),
        "transient_s": _nonneg("lost tracking: |e| > 0.1 rad on a joint after this time [s]; below both horizons"),
        "train_horizon_s": _pos("simulated time of each training rollout [s]; a whole multiple of Ts", unit="s"),
        "train_fault_onset_s": Rule("range", "training fault onset range [s], inside [0, train_horizon_s]", 0.0),
        **_OPTIMISER,
        "estimator": _s("gradient estimator (the pathwise one is implemented for the arm only)", "zo"),
        "rs_radius": _pos("random search box half-width in raw coordinates (gains and poles x e^{+-radius})"),
        "fault_gain": Rule("range", "range of joint 2's actuator gain after the fault (case 2: 1.5)", 0.0,
                           low_open=True),
        "sines_bound": Rule("list", "two bounds: |w1| (link side, unmatched), |w2| (motor side) [N m]", 0.0),
        "sines_terms": _i("sines per channel and joint", 1, 1000),
        "sines_omega": Rule("range", "frequency range of the sines [rad/s]", 0.0, low_open=True),
        "torque_limit": _nonneg("actuator limit [N m]; 0 means none (the paper names no limit)"),
        **_OBJECTIVE,
        "heldout_horizon_s": _pos("simulated time of each held-out realisation [s] (the paper's cases 2-4: 15 s); "
                                  "a whole multiple of Ts", unit="s"),
        "heldout_fault_onset_s": Rule("range", "held-out fault onset range [s], inside [0, heldout_horizon_s]",
                                      0.0),
        "extra_cma_factor": _nonneg("> 0: CMA-ES also with this x the tuner's rollouts"),
        "hand_margins": Rule("list", "Levant margins of the hand grid (gains for m L, L of the case-2 fault)", 0.0,
                             low_open=True),
        "hand_pole_scales": Rule("list", "surface pole scales of the hand grid (x the default's triple pole at -5)",
                                 0.0, low_open=True),
        "case2_runs": _b("simulate the paper's case 2 itself for paper / default / tuned (and its figure)"),
        "plots": _b("write the figures (false: tuned.json only)"),
        **_SCALE,
    },
    "arm-pdplus": {
        **_SEEDS,
        "torque_limit": _pos("actuator limit on every joint [N m] (the arm paper's 2.5)", unit="N m"),
        "dt": _f("RK4 step of the continuous PD+ loop [s]; divides both horizons", 0.0, 0.1, low_open=True,
                 unit="s"),
        "train_horizon_s": _f("simulated time of each training rollout [s]", 0.0, 19.0, low_open=True, unit="s"),
        "transient_s": _nonneg("training rollouts: lost tracking counts after this time [s]; < train_horizon_s"),
        **_OPTIMISER,
        "estimator": _s("gradient estimator (the only one implemented for PD+)", "zo"),
        "rs_radius": _pos("random search box half-width in raw coordinates"),
        **_OBJECTIVE,
        "heldout_horizon_s": _f("simulated time of each held-out realisation [s]", 0.0, 19.0, low_open=True,
                                unit="s"),
        "heldout_transient_s": _nonneg("held-out 'after transient' metrics from this time on [s]; "
                                       "< heldout_horizon_s"),
        "hand_wn_scales": Rule("list", "natural-frequency scales of the hand grid (x the paper's wn)", 0.0,
                               low_open=True),
        "hand_zetas": Rule("list", "damping ratios of the hand grid (one for every joint)", 0.0, low_open=True),
        **_SCALE,
    },
}
RULES["exo-ist"] = {**RULES["exo-istsmc"], "kind": _s(
    "the law tuned: ist (the proper implicit STSMC, Seeber & Andritsch 2025, built for Ts) or st (the explicit Euler "
    "STSMC, lam = -1/2), on the same problem", "ist", "st")}

# ---- relations between keys ---------------------------------------------------------------------------------------

def _steps(key, cfg, step_key):
    """``cfg[key]`` must be a whole number (>= 1) of ``cfg[step_key]``."""
    h, step = cfg[key], cfg[step_key]
    n = round(h / step)
    if n < 1 or abs(n * step - h) > _REL_TOL * max(1.0, h):
        near = max(1, n) * step
        raise _bad(key, h, f"a whole number of {step_key} = {step:g} s steps (e.g. {near:.10g})")


def _below(key, cfg, other, why):
    if not cfg[key] < cfg[other]:
        raise _bad(key, cfg[key], f"< {other} = {cfg[other]:g} ({why})")


def _inside(key, cfg, horizon_key):
    lo, hi = cfg[key]
    if hi > cfg[horizon_key]:
        raise _bad(key, cfg[key], f"inside [0, {horizon_key} = {cfg[horizon_key]:g}] (a fault after the horizon "
                                  f"never happens)")


# The latest end of an overload window of stjax.OVERLOAD_FAMILY (start 2 s + duration 1 s + ramp 0.02 s) [s].
_OVERLOAD_END_S = 3.02


def _relations(target, cfg):
    if target in ("arm-st", "arm-cst", "arm-ist", "arm-cist"):
        _steps("train_horizon_s", cfg, "dt")
        _steps("heldout_horizon_s", cfg, "dt")
        if cfg.get("family") == "overload":
            end = _OVERLOAD_END_S + cfg.get("window_grace_s", 0.0)
            for key in ("train_horizon_s", "heldout_horizon_s"):
                if not cfg[key] > end:
                    raise _bad(key, cfg[key], f"> {end:g} s with family = 'overload': the latest pulse ends at "
                                              f"{_OVERLOAD_END_S:g} s and lost tracking is excused window_grace_s "
                                              f"after it, so a shorter rollout never sees the recovery")
        tr = cfg.get("heldout_transient_s", ARM_HELDOUT_TRANSIENT_S)
        if not cfg["heldout_horizon_s"] > tr:
            raise _bad("heldout_horizon_s", cfg["heldout_horizon_s"],
                       f"> heldout_transient_s = {tr:g} s: the held-out 'after transient' metrics start there, so a "
                       f"shorter horizon leaves them no sample and every design would read as lost")
    elif target in ("exo-istsmc", "exo-ist"):
        _steps("Ts", cfg, "dt")
        _steps("train_horizon_s", cfg, "Ts")
        _steps("heldout_horizon_s", cfg, "Ts")
        why = "the lost-tracking window after it would be empty"
        _below("transient_s", cfg, "train_horizon_s", why)
        _below("transient_s", cfg, "heldout_horizon_s", why)
        _inside("train_fault_onset_s", cfg, "train_horizon_s")
        _inside("heldout_fault_onset_s", cfg, "heldout_horizon_s")
        if len(cfg["sines_bound"]) != 2:
            raise _bad("sines_bound", cfg["sines_bound"], "two numbers >= 0: [|w1| bound, |w2| bound] in N m")
    elif target == "arm-pdplus":
        _steps("train_horizon_s", cfg, "dt")
        _steps("heldout_horizon_s", cfg, "dt")
        why = "the 'after transient' window would be empty"
        _below("transient_s", cfg, "train_horizon_s", why)
        _below("heldout_transient_s", cfg, "heldout_horizon_s", why)


def check_config(target: str, cfg: dict) -> None:
    """Check a whole tuning configuration (the defaults merged with a file's keys) for ``target``: every key known,
    none missing, each of its type and in its range, then the relations between keys. Raises ``ValueError`` with
    one line on the first problem, naming the key, its value and what is allowed (``iterations = -5: must be an
    integer >= 1``). Runs in microseconds and imports nothing heavy: call it before anything compiles or writes."""
    if target not in RULES:
        raise ValueError(f"target {target!r} is not a tuning recipe; allowed: {', '.join(RULES)}")
    known = _defaults(target)
    # A rule whose key this version's defaults lack is not checked (the table may run ahead of the defaults).
    rules = {k: r for k, r in RULES[target].items() if k in known}
    if not isinstance(cfg, dict):
        raise ValueError(f"the configuration must be a table of keys, got {_show(cfg)}")
    unknown = sorted(set(cfg) - set(known))
    if unknown:
        raise ValueError(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for {target}; "
                         f"allowed: {', '.join(sorted(known))}")
    missing = [k for k in known if k not in cfg]
    if missing:
        raise ValueError(f"missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} for {target} "
                         f"(start from stjax.tune.cli.DEFAULTS[{target!r}])")
    for key, r in rules.items():
        _check_rule(key, r, cfg[key])
    _relations(target, cfg)


# ---- rendering ------------------------------------------------------------------------------------------------------

_RELATIONS_DOC = {
    "arm-st": ["`train_horizon_s` and `heldout_horizon_s` whole numbers of `dt` steps",
               "`heldout_horizon_s > heldout_transient_s` (5 s where the key is absent): the held-out 'after "
               "transient' metrics start there",
               "with `family = 'overload'`: both horizons beyond 3.02 s (the latest pulse's end) plus `window_grace_s`"],
    "exo-istsmc": ["`Ts` a whole multiple of `dt`; `train_horizon_s` and `heldout_horizon_s` whole multiples of "
                   "`Ts`", "`transient_s` below both horizons",
                   "each fault onset range inside `[0, its horizon]`", "`sines_bound` exactly two numbers",
                   "`torque_limit = 0` means no actuator limit"],
    "arm-pdplus": ["`train_horizon_s` and `heldout_horizon_s` whole numbers of `dt` steps",
                   "`transient_s < train_horizon_s`, `heldout_transient_s < heldout_horizon_s`"],
}
_RELATIONS_DOC["arm-cst"] = _RELATIONS_DOC["arm-ist"] = _RELATIONS_DOC["arm-cist"] = _RELATIONS_DOC["arm-st"]
_RELATIONS_DOC["exo-ist"] = _RELATIONS_DOC["exo-istsmc"]


def _defaults(target):
    from .cli import DEFAULTS  # here, not at the top: stjax.tune.cli calls check_config

    return DEFAULTS[target]


def default_toml(target: str) -> str:
    """``target``'s defaults as TOML, a comment per key (its meaning and what is allowed): what
    ``stjax tune TARGET --print-config`` writes, ready to edit and pass back with ``--config``."""
    d = _defaults(target)
    lines = [f"# stjax tune {target}: the default configuration (TOML). Every key is optional: delete what you do "
             "not change.", f"# Use it with: stjax tune {target} --out DIR --config THIS_FILE. Reference: "
             "docs/config.md.", "# Also checked: " + "; ".join(s.replace("`", "") for s in _RELATIONS_DOC[target])
             + ".", ""]
    for key in d:
        lines.append(f"{key} = {_show(d[key])}  # {RULES[target][key].doc}; {RULES[target][key].allowed()}")
    return "\n".join(lines) + "\n"


def config_markdown() -> str:
    """The tuning part of ``docs/config.md``: per recipe a table (key, default, allowed, meaning) and the
    relations checked."""
    lines = ["# Configuration reference: `stjax tune`", "",
             "`stjax tune NAME --out DIR --config FILE` reads FILE as TOML: every key is optional and overrides "
             "the recipe's embedded default (a file may hold one table per recipe, `[arm-st]`, ...; the recipe's "
             "table is used). `stjax tune NAME --print-config` writes the defaults with a comment per key. The "
             "whole configuration is checked before anything compiles or is written "
             "(`stjax.tune.config_rules.check_config`, also for the library API): each error is one line naming "
             "the key, its value and what is allowed, and the command exits with status 2, for example:", "",
             "```text", "iterations = -5: must be an integer >= 1",
             'iterations = "many": must be an integer >= 1',
             "heldout_horizon_s = 1.0: must be a number in (5, 19] (the held-out 'after transient' metrics start at 5 s; "
             "the task lasts 19 s)", "```", "",
             "Types are strict: an integer key refuses `3.0` and `true` (TOML's true is not 1), a number key "
             "accepts `2` or `2.0`, a boolean key only `true` or `false`. (This section is generated from "
             "`stjax/tune/config_rules.py`; `tests/test_tune_config.py` keeps the two equal.)", ""]
    for target, rules in RULES.items():
        d = _defaults(target)
        lines += [f"## `stjax tune {target}`", "", "Also checked: " + "; ".join(_RELATIONS_DOC[target]) + ".", "",
                  "| key | default | allowed | meaning |", "|---|---|---|---|"]
        lines += [f"| `{k}` | `{_show(d[k])}` | {rules[k].allowed()} | {rules[k].doc.replace('|', chr(92) + '|')} |"
                  for k in d]
        lines.append("")
    return "\n".join(lines)
