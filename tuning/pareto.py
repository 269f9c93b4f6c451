"""A tuned Pareto front of held-out mean IAE against the chattering index for arm-st, over the hand grid and the
paper's point.

    python tuning/pareto.py --base results/tuning/arm_st/tuned.json --out results/tuning/pareto \
        [--config tuning/F.toml] [--weights 0.005 0.01 0.02 0.04 0.08]

If ``--base`` does not exist yet, the base run (``stjax tune arm-st --out DIR --config F``) runs first. Then, with
the library (``stjax.tune``): the base recipe's problem (``stjax.tune.preset("arm-st", recipe)``), tuned once per
chattering weight (``problem.replace(objective=...)``: the weights are traced, so every point of the front runs the
one compiled objective) by the recipe's method and settings, each tuned design held out
(``stjax.tune.evaluate``) on the base run's held-out realisations (its seed, count and horizon); the hand grid,
the paper's point and the baselines come from the base run. Writes ``OUT/pareto.json`` (after every point: an
interrupted front keeps its finished points and resumes from them) and ``OUT/pareto.png``.
"""

import argparse
import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import stjax.tune as st  # noqa: E402
from stjax.cli import main as stjax_main  # noqa: E402
from stjax.tune.cli import load_config  # noqa: E402
from stjax.tune.presets import ESTIMATOR_METHOD, _gradient_options  # noqa: E402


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
    p.add_argument("--target", default="arm-st", help="the preset (arm-st, arm-cst, ...)")
    p.add_argument("--weights", type=float, nargs="+", default=[0.005, 0.01, 0.02, 0.04, 0.08])
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not Path(args.base).exists():  # run the base recipe first, in this process (its compiled functions serve all)
        extra = ["--config", args.config] if args.config else []
        rc = stjax_main(["tune", args.target, "--out", str(Path(args.base).parent), *extra, "--no-progress"])
        if rc != 0:
            sys.exit(rc)
    base = json.loads(Path(args.base).read_text())
    cfg = load_config(args.target, args.config)
    prob = st.preset(args.target, {k: v for k, v in cfg.items() if k != "kind"})
    h = base["heldout"]
    done = {}
    if (out / "pareto.json").exists():
        done = {p["w_chattering"]: p for p in json.loads((out / "pareto.json").read_text())["front"]}
    front = []
    for w in args.weights:
        if w in done:
            front.append(done[w])
            continue
        pw = prob.replace(objective=prob.objective._replace(chattering=float(w)))
        res = st.tune(pw, method=ESTIMATOR_METHOD[cfg["estimator"]], iterations=int(cfg["iterations"]),
                      batch=int(cfg["train_batch"]), key=jax.random.PRNGKey(int(cfg["seed"])), progress=False,
                      **_gradient_options(cfg))
        t = st.evaluate(pw, res.params, n=int(h["n"]), key=jax.random.PRNGKey(int(h["seed"])),
                        horizon=float(h["horizon_s"]), transient_s=float(cfg.get("heldout_transient_s", 5.0)),
                        backend="auto", out_dir=str(out / f"w_{w:g}" / "heldout"))
        front.append({"w_chattering": w, **{k: t[k] for k in ("iae_mean", "iae_p95", "chattering_index",
                                                                "lost_tracking_rate", "peak_torque")},
                      "gains": {k: v.tolist() for k, v in res.params.items()}, "feasible": res.feasible,
                      "wall_time_s": res.wall_time_s + t["wall_s"],
                      "compile_s": res.timings["total"]["compile_s"]})
        print(f"w {w:g}: mean IAE {t['iae_mean']:.4g} chattering {t['chattering_index']:.4g} lost "
              f"{t['lost_tracking_rate']:.4f}", flush=True)
        res_ = {"command": "python " + " ".join(sys.argv), "base": args.base, "front": front,
                "hand": base["heldout"]["hand"], "paper": base["heldout"]["paper"]}
        (out / "pareto.json").write_text(json.dumps(res_, indent=1))  # after every point
        plot(front, base, out / "pareto.png")


if __name__ == "__main__":
    main()
