"""Validation objective against wall time for the tuning methods on one preset, at the device's scale.

    python tuning/methods_vs_time.py --out results/tuning/methods_vs_time [--preset arm-st] [--scale auto]
        [--methods zo-adam cma-es random pathwise] [--validation-n 1024] [--validation-horizon 4]

Each method runs on the preset's problem (``stjax.tune.preset``) with the recipe's iterations, batch and settings
(CMA-ES and random search with the rollouts the gradient method used, as ``stjax tune`` gives them). Every
iteration's design (``TuningResult.history[i]["raw"]``) is then scored on one validation batch (``--validation-n``
realisations of the family, another key, ``--validation-horizon`` seconds, the exact law), all designs of a method
in one call; the x axis is the method's wall time up to that iteration (its compile included, the validation not).
Writes OUT/methods_vs_time.json (after every method) and OUT/methods_vs_time.png. The pathwise estimator's rollouts
run on ``TuningProblem.tangent_backend()``: the GPU kernel's tangent kernel on a GPU where it runs the law, the CPU
fast path on a CPU.
"""

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import stjax.tune as st  # noqa: E402
from stjax.tune.cli import load_config  # noqa: E402
from stjax.tune.presets import ESTIMATOR_METHOD, _gradient_options, resolve_scale  # noqa: E402
from stjax.tune.tuner import _objective_caller, _Timings  # noqa: E402


def _validation(prob, raws, n, horizon, key):
    """The exact-law objective of every design ``raws`` (m, P) on ``n`` realisations over ``horizon``."""
    vp = prob.replace(horizon=horizon, transient_s=min(5.0, horizon / 2))
    keys = jax.random.split(key, n)
    f, _ = _objective_caller(vp, raws.shape[0], n, jax.local_devices(), _Timings(), "validation")(raws, keys)
    return np.asarray(f)


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for m, r in res["methods"].items():
        ax.plot(r["wall_s"], r["validation_objective"], "-o", ms=3, label=f"{m} ({r['rollouts']} rollouts)")
    ax.set_xscale("log")
    ax.set_xlabel("wall time of the method [s] (compile included)")
    ax.set_ylabel("validation objective J (exact law)")
    ax.set_title(f"{res['preset']} on {res['device']}: batch {res['batch']}, validation {res['validation_n']} x "
                 f"{res['validation_horizon_s']:g} s", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    p.add_argument("--preset", default="arm-st")
    p.add_argument("--scale", default="auto", choices=["auto", "cpu", "gpu"])
    p.add_argument("--methods", nargs="+", default=["zo-adam", "cma-es", "random", "pathwise"])
    p.add_argument("--iterations", type=int, default=None, help="override the recipe's iterations")
    p.add_argument("--validation-n", type=int, default=1024)
    p.add_argument("--validation-horizon", type=float, default=4.0)
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = resolve_scale({**load_config(args.preset), "scale": args.scale})
    if args.iterations:
        cfg["iterations"] = args.iterations
    prob = st.preset(args.preset, {k: v for k, v in cfg.items() if k in load_config(args.preset)})
    B, iters, pop = int(cfg["train_batch"]), int(cfg["iterations"]), 2 * int(cfg["n_pairs"]) + 1
    key = jax.random.PRNGKey(int(cfg["seed"]))
    res = {"command": "python " + " ".join(sys.argv), "preset": args.preset, "scale": cfg["scale_resolved"],
           "device": str(jax.devices()[0]), "host": platform.node(), "batch": B, "iterations": iters,
           "validation_n": args.validation_n, "validation_horizon_s": args.validation_horizon, "methods": {}}
    budget = None
    for m in args.methods:
        t0 = time.perf_counter()
        if m in ("zo-adam", "pathwise", "mixed"):
            opts = _gradient_options({**cfg, "estimator": {v: k for k, v in ESTIMATOR_METHOD.items()}[m]})
            r = st.tune(prob, method=m, iterations=iters, batch=B, key=key, progress="lines", **opts)
            budget = budget or r.rollouts
        else:
            gens = max(1, (budget or iters * pop * B) // (pop * B))
            opts = {"popsize": pop}
            opts.update({"sigma0": float(cfg["cma_sigma0"]), "seed": int(cfg["seed"]), "refresh": int(cfg["refresh"])}
                        if m == "cma-es" else {"radius": float(cfg["rs_radius"])})
            r = st.tune(prob, method=m, iterations=gens, batch=B, key=jax.random.fold_in(key, 7 if m == "cma-es" else 8),
                        progress="lines", **opts)
        wall = time.perf_counter() - t0
        compile_s = r.timings["total"]["compile_s"]
        run_walls = np.cumsum([h["wall_s"] for h in r.history])
        raws = jnp.asarray(np.stack([h["raw"] for h in r.history] + [r.raw]))
        val = _validation(prob, raws, args.validation_n, args.validation_horizon, jax.random.PRNGKey(4242))
        res["methods"][m] = {"wall_s": (compile_s + np.append(run_walls, run_walls[-1])).tolist(),
                             "validation_objective": val.tolist(), "rollouts": r.rollouts, "total_wall_s": wall,
                             "compile_s": compile_s, "final_validation": float(val[-1]),
                             "best_validation": float(val.min())}
        print(f"{m}: final validation {val[-1]:.4g} (best {val.min():.4g}), {wall:.1f} s, {r.rollouts} rollouts",
              flush=True)
        (out / "methods_vs_time.json").write_text(json.dumps(res, indent=1))
        plot(res, out / "methods_vs_time.png")
    ms = res["methods"]
    grads = [m for m in ms if m in ("zo-adam", "pathwise", "mixed")]
    if "cma-es" in ms and grads:
        best_cma = ms["cma-es"]["best_validation"]
        t_cma = next(t for t, v in zip(ms["cma-es"]["wall_s"], ms["cma-es"]["validation_objective"]) if v <= best_cma)
        goal = {}
        for g in grads:
            hit = [t for t, v in zip(ms[g]["wall_s"], ms[g]["validation_objective"]) if v <= best_cma]
            goal[g] = {"reaches_cma_best": bool(hit), "wall_s_to_cma_best": hit[0] if hit else None,
                       "cma_wall_s_to_its_best": t_cma,
                       "within_a_third": bool(hit) and hit[0] <= t_cma / 3}
        res["goal_gradient_reaches_cma_best_in_a_third_of_its_time"] = goal
        (out / "methods_vs_time.json").write_text(json.dumps(res, indent=1))
        print(json.dumps(goal), flush=True)


if __name__ == "__main__":
    main()
