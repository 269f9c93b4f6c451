"""Which family should arm-cst train on? Its default (the random-phase family) against the overload family
(docs/windup.md), each design held out on both families, on the same realisations.

    python tuning/arm_cst_family.py --runs results/tuning/arm_cst_default results/tuning/arm_cst_overload \
        --n-random 256 --n-overload 1000 --out results/tuning/arm_cst_family

For each run's tuned.json: its conditioned design (``gains``) and the plain law tuned beside it
(``designs.plain_st_tuned``), each evaluated by :func:`stjax.tune.evaluate` on arm-cst's problem with
``family = "random-phase"`` and with ``family = "overload"`` (19 s, the recipe's held-out seed and transient, lost
tracking excused to 2 s after the pulse on the overload family). Writes OUT/compare.json after every evaluation (a
rerun skips the ones present) and OUT/compare.png. Public API only.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import stjax  # noqa: E402
from stjax.tune.cli import DEFAULTS  # noqa: E402
from stjax.tune.run import arm_problem  # noqa: E402

KEYS = ("iae_mean", "iae_p50", "iae_p95", "lost_tracking_rate", "n_failed", "chattering_index", "saturation_fraction",
        "window_recovery_p50", "window_recovery_p95", "window_not_recovered", "window_peak_after_p50",
        "window_peak_after_p95", "wall_s")


def designs_of(run: Path) -> dict:
    d = json.loads((run / "tuned.json").read_text())
    fam = d["config"].get("family", "random-phase")
    out = {f"{run.name}: conditioned": ("cst", d["gains"]),
           f"{run.name}: plain tuned beside it": ("st", d["designs"]["plain_st_tuned"])}
    return {k: (kind, g, fam, float(d["torque_limit"])) for k, (kind, g) in out.items()}


def plot(res, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res["designs"])
    panels = (("random-phase", "iae_mean", "random-phase family: mean IAE [rad s]"),
              ("overload", "iae_mean", "overload family: mean IAE [rad s]"),
              ("overload", "window_recovery_p50", "overload family: median recovery to 1e-3 rad [s]"),
              ("overload", "lost_tracking_rate", "overload family: lost outside the windows"))
    fig, ax = plt.subplots(1, 4, figsize=(17, 4.2))
    for a, (fam, key, title) in zip(ax, panels):
        vals = [res["rows"].get(f"{n} | {fam}", {}).get(key, np.nan) for n in names]
        a.barh(range(len(names)), vals, color=["tab:blue" if "conditioned" in n else "tab:red" for n in names])
        a.set_yticks(range(len(names)))
        a.set_yticklabels(names if a is ax[0] else [""] * len(names), fontsize=8)
        a.set_title(title, fontsize=9)
        if key == "iae_mean":
            a.set_xscale("log")
        a.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", nargs="+", required=True, help="arm-cst output folders (each with tuned.json)")
    p.add_argument("--n-random", type=int, default=256)
    p.add_argument("--n-overload", type=int, default=1000)
    p.add_argument("--horizon", type=float, default=19.0)
    p.add_argument("--out", default="results/tuning/arm_cst_family")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "compare.json"
    res = json.loads(path.read_text()) if path.exists() else {"rows": {}}
    res["command"] = "python tuning/arm_cst_family.py " + " ".join(sys.argv[1:] if argv is None else argv)
    res["device"] = str(jax.devices()[0])
    designs = {}
    for r in a.runs:
        designs.update(designs_of(Path(r)))
    res["designs"] = {k: {"kind": v[0], "gains": v[1], "trained_on": v[2], "torque_limit": v[3]}
                      for k, v in designs.items()}
    base = DEFAULTS["arm-cst"]
    for fam, n in (("random-phase", a.n_random), ("overload", a.n_overload)):
        cfg = {**base, "family": fam}
        probs = {kind: arm_problem(cfg, kind) for kind in ("cst", "st")}
        for name, (kind, g, _, lim) in designs.items():
            row = f"{name} | {fam}"
            if row in res["rows"] and res["rows"][row]["n"] >= n:
                continue
            if abs(lim - float(cfg["torque_limit"])) > 1e-12:
                raise SystemExit(f"arm_cst_family: {name} is tuned at {lim} N m, arm-cst's limit is "
                                 f"{cfg['torque_limit']} N m.")
            t0 = time.perf_counter()
            met = stjax.tune.evaluate(probs[kind], {k: np.asarray(v) for k, v in g.items()}, n=n,
                                      key=jax.random.PRNGKey(int(cfg["heldout_seed"])), horizon=a.horizon,
                                      transient_s=float(cfg["heldout_transient_s"]))
            res["rows"][row] = {"n": n, **{k: met[k] for k in KEYS if k in met}}
            path.write_text(json.dumps(res, indent=1))
            print(f"{row}: {res['rows'][row]} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    plot(res, out / "compare.png")


if __name__ == "__main__":
    main()
