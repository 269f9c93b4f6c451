"""Gradient tuning (ZO-Adam) against CMA-ES and random search, from the tuned.json files of `stjax tune arm-st` runs
held out on the same realisations: a figure of the training objective against rollouts and of the held-out
objective per design, and a JSON summary.

    python tuning/gradient_vs_cma.py --runs results/tuning/grad_vs_cma/*/run/tuned.json \
        --out results/tuning/grad_vs_cma

Each run's label is its folder's parent name (e.g. ``A_cma3x``). The training objective of ZO-Adam is that of its
current iterate on the iteration's training batch; CMA-ES's is the best candidate of a generation (the minimum over
its population: an optimistic figure); random search's the best so far. Rollouts are one realisation over the
training horizon. The held-out objective is the tuner's own formula on the held-out batch (lower is better).
"""

import argparse
import json
from pathlib import Path


def _method(r):
    """The tuner's name from its estimator (the training objective of the pathwise and mixed estimators is that of
    the smoothed law)."""
    return {"zo": "ZO-Adam", "pathwise": "pathwise-Adam", "mix": "mixed-Adam"}[r["config"].get("estimator", "zo")]


def summarise(paths):
    rows = []
    for p in paths:
        r = json.loads(Path(p).read_text())
        label = Path(p).parent.parent.name
        full = r["heldout"]["full"]
        used = r["rollouts_used"]
        for name, m in full.items():
            if name.startswith("hand") or name in ("paper", "initial"):
                continue
            method = _method(r) if name == "tuned" else name
            rollouts = used["gradient"] if name == "tuned" else used.get(name, used.get("baseline"))
            rows.append({"run": label, "design": method, "heldout_objective": m.get("objective"),
                         "iae_mean": m["iae_mean"], "chattering_index": m["chattering_index"],
                         "lost_tracking_rate": m["lost_tracking_rate"], "rollouts": rollouts,
                         "config_changes": {k: v for k, v in r["config"].items()
                                            if k in ("lr_final", "init_slope", "n_pairs", "iterations", "refresh",
                                                     "extra_cma_factor", "zo_directions", "sigma", "seed",
                                                     "estimator", "learning_rate")}})
    return rows


def plot(paths, rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    for p in paths:
        r = json.loads(Path(p).read_text())
        label = Path(p).parent.parent.name
        h = r["history"]["st"]
        a.plot([x["rollouts"] for x in h], [x["objective"] for x in h], lw=1, label=f"{_method(r)} ({label})")
        for name, bh in r.get("baseline_history", {}).items():
            ys = [x["best"] for x in bh]
            a.plot([x["rollouts"] for x in bh], ys, lw=1, ls="--" if name.startswith("cma") else ":",
                   label=f"{name} ({label}), best of generation" if name.startswith("cma") else f"{name} ({label})")
    a.set_ylim(top=3.0)  # the first iterations' objective (up to ~25) would flatten the rest
    a.set_xlabel("rollouts (one realisation x training horizon)")
    a.set_ylabel("training objective J (batch of the iteration)")
    a.set_title("training: objective against rollouts", fontsize=9)
    a.legend(fontsize=6)
    rows = sorted([x for x in rows if x["heldout_objective"] is not None], key=lambda x: x["heldout_objective"])
    names = [f"{x['design']}\n({x['run']}, {x['rollouts']})" for x in rows]
    b.barh(range(len(rows)), [x["heldout_objective"] for x in rows],
           color=["C3" if x["design"].endswith("-Adam") else "C0" for x in rows])
    b.set_yticks(range(len(rows)), names, fontsize=6)
    b.invert_yaxis()
    b.set_xlabel("held-out objective J (256 x 19 s; lower is better)")
    b.set_title("held out: red gradient (Adam), blue CMA-ES / random search (rollouts)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="+", required=True, help="tuned.json files")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarise(args.runs)
    (out / "summary.json").write_text(json.dumps(rows, indent=1))
    plot(args.runs, rows, out / "gradient_vs_cma.png")
    for x in sorted(rows, key=lambda x: x["heldout_objective"] if x["heldout_objective"] is not None else 1e9):
        print(f"{x['run']:14s} {x['design']:14s} J {x['heldout_objective']:.4f} IAE {x['iae_mean']:.4g} "
              f"chat {x['chattering_index']:.4g} lost {x['lost_tracking_rate']:.3f} rollouts {x['rollouts']}")


if __name__ == "__main__":
    main()
