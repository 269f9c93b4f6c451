"""A tuned Pareto front of held-out mean IAE against the chattering index for arm-st, over the hand grid and the
paper's point.

    python tuning/pareto.py --base results/tuning/arm_st/tuned.json --out results/tuning/pareto \
        [--config tuning/F.toml] [--weights 0.005 0.01 0.02 0.04 0.08]

If ``--base`` does not exist yet, the base run (``stjax tune arm-st --out DIR --config F``) runs first. For each
chattering weight ``w_chattering`` it runs ``stjax tune arm-st`` (the base run's recipe, ``--config``, with
that weight, no baselines and no hand grid: those come from the base run, held out on the same realisations) into
``OUT/w_<weight>/`` and collects the tuned designs' held-out statistics into ``OUT/pareto.json`` and
``OUT/pareto.png``.
"""

import argparse
import json
import sys
import tomllib
from pathlib import Path

from stjax.cli import main as stjax_main


def _toml(d):
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    return "".join(f"{k} = {val(v)}\n" for k, v in d.items())


def plot(front, base, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = base["heldout"]
    fig, ax = plt.subplots(figsize=(7, 5))
    for p in h["hand"]:
        ax.plot(p["chattering_index"], p["iae_mean"], "x", color="0.4")
        ax.annotate(f"m{p['m']:g}/s{p['slope']:g}", (p["chattering_index"], p["iae_mean"]), fontsize=5)
    ax.plot([], [], "x", color="0.4", label="hand grid (Levant margin m / slope)")
    ax.plot(h["paper"]["chattering_index"], h["paper"]["iae_mean"], "ks", label="paper (63, 1980, 2.9)")
    for name, style in (("baseline", "b^"), ("random_search", "gv")):
        if h.get(name):
            ax.plot(h[name]["chattering_index"], h[name]["iae_mean"], style,
                    label={"baseline": "CMA-ES", "random_search": "random search"}[name])
    pts = sorted(front, key=lambda p: p["chattering_index"])
    ax.plot([p["chattering_index"] for p in pts], [p["iae_mean"] for p in pts], "r*-", ms=10,
            label="tuned (ZO-Adam), one per chattering weight")
    for p in pts:
        ax.annotate(f"w={p['w_chattering']:g}", (p["chattering_index"], p["iae_mean"]), fontsize=6, color="r")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("chattering index [N m/s] (held out)")
    ax.set_ylabel("mean total IAE over 19 s [rad s] (held out)")
    ax.set_title(f"arm-st, {h['n']} held-out realisations x {h['horizon_s']:g} s", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--base", required=True, help="tuned.json of the base run (hand grid, paper, baselines)")
    p.add_argument("--out", required=True)
    p.add_argument("--config", default=None)
    p.add_argument("--weights", type=float, nargs="+", default=[0.005, 0.01, 0.02, 0.04, 0.08])
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not Path(args.base).exists():  # run the base recipe first, in this process (its compiled functions serve all)
        extra = ["--config", args.config] if args.config else []
        rc = stjax_main(["tune", "arm-st", "--out", str(Path(args.base).parent), *extra, "--no-progress"])
        if rc != 0:
            sys.exit(rc)
    base = json.loads(Path(args.base).read_text())
    cfg = tomllib.loads(Path(args.config).read_text()) if args.config else {}
    front = []
    for w in args.weights:
        d = out / f"w_{w:g}"
        if w == base["config"]["w_chattering"]:  # the base run is this point of the front
            d = Path(args.base).parent
        d.mkdir(exist_ok=True)
        if d != Path(args.base).parent:
            (d / "config.toml").write_text(_toml({**cfg, "w_chattering": w, "baselines": False, "hand_grid": False,
                                                  "heldout_n": base["heldout"]["n"],
                                                  "heldout_seed": base["heldout"]["seed"]}))
        if d != Path(args.base).parent and not (d / "tuned.json").exists():  # a finished point is reused
            rc = stjax_main(["tune", "arm-st", "--out", str(d), "--config", str(d / "config.toml"), "--no-progress"])
            if rc != 0:
                sys.exit(rc)
        r = json.loads((d / "tuned.json").read_text())
        t = r["heldout"]["tuned"]
        front.append({"w_chattering": w, **{k: t[k] for k in ("iae_mean", "iae_p95", "chattering_index",
                                                                "lost_tracking_rate", "peak_torque")},
                      "gains": r["gains"], "seeber_horn": r["certificate"]["seeber_horn"],
                      "wall_time_s": r["wall_time_s"]})
        print(f"w {w:g}: mean IAE {t['iae_mean']:.4g} chattering {t['chattering_index']:.4g} lost "
              f"{t['lost_tracking_rate']:.4f}", flush=True)
        res = {"command": "python " + " ".join(sys.argv), "base": args.base, "front": front,
               "hand": base["heldout"]["hand"], "paper": base["heldout"]["paper"]}
        (out / "pareto.json").write_text(json.dumps(res, indent=1))  # after every point
        plot(front, base, out / "pareto.png")


if __name__ == "__main__":
    main()
