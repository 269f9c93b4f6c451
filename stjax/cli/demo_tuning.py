"""The gain-tuning stage of ``stjax demo``: a short ``stjax tune arm-st`` run and its before/after comparison.

The stage calls the tuner exactly as ``stjax tune arm-st --out DIR/tuning --config F --no-resume`` does (with the
demo's ``--progress`` mode) (its public entry points ``stjax.tune.cli.load_config`` / ``cli_main``), with the small configuration of the
demo's ``[tuning]`` table written to ``DIR/tuning/tune_config.toml``, and reads back ``DIR/tuning/tuned.json``. The
tuner certifies every design by construction (Seeber-Horn on the per-joint worst-case L of the random-phase family
along the task) and re-simulates the tuned gains, the arm paper's gains (63, 1980, 2.9) and its starting point with
the exact law on the same held-out realisations (another seed); the stage lays those numbers out as tables.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json

import numpy as np

# demo key -> tuner key (the tuner's defaults fill everything else; the baselines and the hand grid are off: the
# demo compares the tuned gains with the paper's, `stjax tune arm-st` with its defaults runs the full comparison)
_KEYS = ("seed", "heldout_seed", "iterations", "train_batch", "train_horizon_s", "n_pairs", "heldout_n",
         "heldout_horizon_s")
_HELD = [  # tuned.json heldout key, column label, meaning
    ("iae_mean", "mean IAE [rad s]", "the mean over the held-out realisations of the total (over joints) IAE"),
    ("iae_p95", "p95 IAE [rad s]", "the 95 % quantile of the total IAE (a failed realisation counts as infinite)"),
    ("iae_max", "max IAE [rad s]", "the worst realisation's total IAE"),
    ("lost_tracking_rate", "tracking loss", "the fraction of the held-out realisations whose max |e| after the 5 s "
                                            "transient exceeds 0.1 rad on a joint, or that failed"),
    ("n_lost", "lost", "the number of those realisations"),
    ("n_failed", "failed", "realisations whose simulation failed (non-finite state, state bound)"),
    ("peak_torque", "peak |tau| [N m]", "the largest applied torque over the realisations (the limit is 2.5 N m)"),
    ("saturation_fraction", "saturated", "the mean share of samples whose commanded torque exceeds the limit"),
    ("chattering_index", "chattering [N m/s]", "the mean total variation of the torque per second, summed over "
                                               "joints"),
]
_DESIGNS = {"paper": "paper gains (63, 1980, 2.9)", "initial": "tuner's start (Levant margin 2, slope 20)",
            "tuned": "tuned"}
_FIGURES = {"convergence.png": "The tuning objective on the training batches against the rollouts used.",
            "before_after.png": "One held-out realisation: the joint-error sum and joint 4's torque, paper gains "
                                "vs tuned.",
            "iae_distribution.png": "Held-out total IAE: the fraction of realisations above each value."}


class _Lines(io.TextIOBase):
    """A text stream that hands every complete line to ``say`` (the tuner's prints become progress lines)."""

    def __init__(self, say):
        self.say, self.buf = say, ""

    def write(self, s):
        self.buf += s
        while "\n" in self.buf:
            line, self.buf = self.buf.split("\n", 1)
            if line.strip():
                self.say(f"tuning: {line.strip()}")
        return len(s)


def tuner_toml(t: dict) -> str:
    """The tuner's configuration file for the demo's ``[tuning]`` table."""
    lines = [f"{k} = {t[k]!r}" for k in _KEYS] + ["baselines = false", "hand_grid = false"]
    return "# written by stjax demo from its [tuning] table; `stjax tune arm-st --config THIS` reruns it\n" + \
        "\n".join(lines) + "\n"


def stage_tuning(cfg, out, say, progress="lines"):
    """The tuning stage; the tuner's iterations show ``progress`` (stjax._progress: bar, ~10 % lines or none) on
    stderr, its printed lines arrive through ``say``."""
    from ..tune.cli import add_arguments, cli_main, load_config
    from .demo_stages import StageResult, Table, _r

    t = cfg["tuning"]
    d = out / "tuning"
    d.mkdir()
    conf = d / "tune_config.toml"
    conf.write_text(tuner_toml(t))
    load_config("arm-st", str(conf))  # the tuner's own check of the keys (a ValueError is one line in the CLI)
    p = argparse.ArgumentParser(prog="stjax tune")
    add_arguments(p)
    args = p.parse_args(["arm-st", "--out", str(d), "--config", str(conf), "--no-resume"]
                        + (["--no-progress"] if progress == "none" else []))
    args.progress = progress if progress != "none" else None  # read by stjax.tune.cli.cli_main
    rollout_s = t["train_horizon_s"]
    per_it = (2 * t["n_pairs"] + 1) * t["train_batch"]
    say(f"tuning: arm-st, {t['iterations']} iterations x {per_it} rollouts of {rollout_s:g} s, then "
        f"{t['heldout_n']} held-out realisations x {t['heldout_horizon_s']:g} s per design (compile + run)")
    with contextlib.redirect_stdout(_Lines(say)):
        cli_main(args)
    r = json.loads((d / "tuned.json").read_text())
    for f in d.glob("checkpoint_*"):  # the resumable state of an interrupted tuning; this run has finished
        f.unlink()

    h = r["heldout"]
    full = h.get("full", {})
    row = lambda name: {**h.get(name, {}), **full.get(name, {})}  # noqa: E731
    designs = [n for n in _DESIGNS if row(n)]
    held_rows = [[_DESIGNS[n]] + [(_r(row(n).get(k)) if isinstance(row(n).get(k), float) else row(n).get(k))
                                  for k, _, _ in _HELD] for n in designs]
    htab = Table(f"Before/after: each design re-simulated with the exact law on the same {h['n']} held-out "
                 f"realisations of the random-phase family (seed {h['seed']}, not the training seed), "
                 f"{h['horizon_s']:g} s at dt = {r['config']['dt']:g} s, actuator limit {r['torque_limit']:g} N m; "
                 f"metrics after the transient from 5 s on.",
                 ["design"] + [lab for _, lab, _ in _HELD], held_rows, {lab: doc for _, lab, doc in _HELD})
    cert = r["certificate"]
    certs = h.get("certificates", {})
    L = np.asarray(cert["L"], dtype=float)
    g = r["gains"]
    from ..papers import ARM_ST_K1, ARM_ST_K2, ARM_ST_SLOPE

    paper = {"k1": ARM_ST_K1, "k2": ARM_ST_K2, "surface_slope": ARM_ST_SLOPE}
    grows = [["k1", "paper"] + [paper["k1"]] * 4, ["k1", "tuned"] + _r(g["k1"]),
             ["k2", "paper"] + [paper["k2"]] * 4, ["k2", "tuned"] + _r(g["k2"]),
             ["surface slope [1/s]", "paper"] + [paper["surface_slope"]] * 4,
             ["surface slope [1/s]", "tuned"] + _r(g["surface_slope"]),
             ["L (worst case over the family)", ""] + _r(L)]
    for name in ("paper", "tuned"):
        c = certs.get(name, cert if name == "tuned" else None)
        if c:
            grows.append(["Seeber-Horn holds", name] + list(c["per_joint"]))
            grows.append(["k2 / L - 1", name] + _r(c["margins"]["k2_over_L_minus_1"]))
    gtab = Table("The gains per joint and their certificate: the Seeber-Horn (2017) condition for the per-joint "
                 "perturbation-rate bound L of the random-phase family, exact worst case along the task's "
                 "reference. The tuner's parameterisation keeps every design inside the certified region.",
                 ["quantity", "design", "joint 1", "joint 2", "joint 3", "joint 4"], grows,
                 {"L (worst case over the family)": "sup over phases and amplitudes of |d/dt (M^-1 F)| along the "
                                                    "reference, per joint",
                  "Seeber-Horn holds": "whether the gains satisfy the sufficient condition for that joint's L",
                  "k2 / L - 1": "the relative margin of k2 over L (negative: the condition fails)"})
    tp, tt = row("paper"), row("tuned")
    used = r["rollouts_used"]["gradient"]
    word = lambda ok: "certified" if ok else "NOT certified"  # noqa: E731
    summary = (f"{t['iterations']} iterations ({used} rollouts of {rollout_s:g} s) tuned per-joint (k1, k2, slope) "
               f"in {r['wall_time_s']:.1f} s; the tuned gains are {word(cert['seeber_horn'])} for the family's "
               f"worst-case L, the paper's gains {word(certs.get('paper', {}).get('seeber_horn'))}. On the "
               f"same {h['n']} held-out realisations x {h['horizon_s']:g} s: mean IAE {tp['iae_mean']:.4g} -> "
               f"{tt['iae_mean']:.4g} rad s, tracking loss {tp['lost_tracking_rate']:.2%} -> "
               f"{tt['lost_tracking_rate']:.2%}, chattering {tp['chattering_index']:.4g} -> "
               f"{tt['chattering_index']:.4g} N m/s (paper -> tuned). A short run: `stjax tune arm-st` with its "
               f"defaults tunes longer and adds CMA-ES, random search and the hand grid.")
    figures = {f"tuning/{f}": cap for f, cap in _FIGURES.items() if (d / f).exists()}
    data = {"gains": g, "certificate": cert, "heldout": {n: row(n) for n in designs},
            "heldout_n": h["n"], "heldout_horizon_s": h["horizon_s"], "heldout_seed": h["seed"],
            "rollouts_used": r["rollouts_used"], "wall_time_s": r["wall_time_s"], "tuner_config": r["config"],
            "plot_error": r.get("plot_error"), "tuned_json": "tuning/tuned.json"}
    return StageResult("Gain tuning: a short run of `stjax tune arm-st`, before and after", summary,
                       {"tuning_heldout": htab, "tuning_gains": gtab}, figures, data)
