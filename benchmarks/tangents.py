"""Throughput of tangent rollouts against forward ones, per engine: the batch's mean total IAE of the arm's
super-twisting loop, its ``jax.jvp`` along one gain direction and its ``jax.jacfwd`` over (k1, k2, slope), on the GPU
kernel (``backend="pallas"``: a custom_jvp whose rule runs the tangent kernel) and the CPU fast path (plain JAX).

    python -m benchmarks.tangents --json benchmarks/results/tangents_gpu.json --batch 131072 --steps 200
    python -m benchmarks.tangents --json benchmarks/results/tangents_cpu.json --backends fast --batch 64 --steps 1000

Each: compiled and warmed up by a first call, then best of ``--repeats``; the tangent results of the engines are
compared with each other (``max_rel_vs_first``). float64 unless ``--float32``; RK4, dt = 1 ms, the random cosine
family, a start off the reference (q_std = 0.02 rad).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import machine


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", required=True)
    p.add_argument("--batch", type=int, default=131072)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--backends", default="pallas,fast")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--float32", action="store_true")
    a = p.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    if not a.float32:
        jax.config.update("jax_enable_x64", True)
    import stjax

    dt_ = jnp.float32 if a.float32 else jnp.float64
    arm = stjax.anthropomorphic_arm().astype(dt_)
    plant, task = stjax.ManipulatorPlant(arm), stjax.arm_paper_task(arm)
    keys = jax.random.split(jax.random.PRNGKey(0), a.batch)
    dist = jax.vmap(lambda k: stjax.random_cosine_disturbance(k, 4))(keys)
    x_ref = stjax.montecarlo.default_initial_state(plant, task).astype(dt_)
    x0 = jax.vmap(lambda k: stjax.sample_initial_state(k, x_ref, q_std=0.02))(keys).astype(dt_)
    g0 = jnp.asarray([63.0, 1980.0, 2.9], dt_)
    direction = jnp.asarray([0.0, 1.0, 0.0], dt_)

    def objective(backend):
        def f(g):
            c = stjax.arm_super_twisting(arm, k1=g[0], k2=g[1], slope=g[2])
            sol = stjax.simulate_batch(plant, c, task, dist, x0=x0, in_axes=(None, None, 0, 0),
                                       horizon=a.steps * 1e-3, dt=1e-3, backend=backend)
            return jnp.mean(jnp.sum(sol.metrics["iae_integral"], -1))
        return f

    out = {"command": " ".join(["python -m benchmarks.tangents", *(sys.argv[1:] if argv is None else argv)]),
           "machine": machine.device_info(), "config": vars(a), "records": []}
    path = Path(a.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    first = {}
    for backend in a.backends.split(","):
        f = objective(backend)
        modes = {"forward": jax.jit(f),
                 "jvp": jax.jit(lambda g, f=f: jax.jvp(f, (g,), (direction,))),
                 "jacfwd3": jax.jit(jax.jacfwd(f))}
        base = None
        for mode, fn in modes.items():
            t0 = time.perf_counter()
            val = jax.block_until_ready(fn(g0))
            compile_s = time.perf_counter() - t0
            best, _, _ = machine.time_calls(fn, (g0,), budget_s=float("inf"), max_reps=a.repeats, warm=False)
            base = best if mode == "forward" else base
            rec = {"backend": backend, "mode": mode, "batch": a.batch, "steps": a.steps, "compile_s": compile_s,
                   "best_s": best, "realisation_steps_per_s": a.batch * a.steps / best, "x_forward": best / base,
                   "load_avg": machine.load()}
            tangent = np.asarray(val[1] if mode == "jvp" else val, np.float64)
            if mode != "forward":
                if mode in first:
                    rec["max_rel_vs_first"] = float(np.max(np.abs(tangent - first[mode]) / np.abs(first[mode])))
                else:
                    first[mode] = tangent
            out["records"].append(rec)
            path.write_text(json.dumps(out, indent=2))
            print(f"{backend:7s} {mode:8s} {rec['realisation_steps_per_s']:.3g} rs/s, {rec['x_forward']:.2f}x forward "
                  f"(compile {compile_s:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
