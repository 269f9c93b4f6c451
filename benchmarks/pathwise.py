"""Wall time of the tuner's pathwise gradient (:func:`stjax.tune.pathwise_objective_grad`: forward-mode Jacobian of
the per-realisation terms over the raw parameters, smoothed law) per engine, on the arm-st preset's problem (12 raw
parameters, random-phase family, 2.5 N m): the engine :meth:`stjax.tune.TuningProblem.tangent_backend` picks
against the others, interleaved in one process.

    python3 -m benchmarks.pathwise --json benchmarks/results/pathwise_gpu.json --batch 1024 --horizon 2 \\
        --backends pallas,fast
    python3 -m benchmarks.pathwise --json benchmarks/results/pathwise_cpu.json --batch 16 --horizon 0.5 \\
        --backends fast,fast-reverse,generic

``fast-reverse``: the same rows by reverse mode on the fast path (one ``jax.vjp`` of the realisations' terms, each
realisation under its own copy of the parameters, the cotangent the objective's weights), the alternative the library
does not take. Each variant is compiled and warmed up by a first call, then timed ``--repeats`` times in rounds
(every variant once per round); the gradients are compared with the first variant's (``max_rel_vs_first``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import machine


def _reverse_grad(prob, raw, keys, width):
    """The pathwise gradient's rows by one reverse pass (fast path): realisation ``i`` under raw copy ``i``."""
    import jax
    import jax.numpy as jnp

    import stjax
    from stjax.tune.estimators import robust_rows
    from stjax.tune.objective import realisation_terms, tail_weights

    w = prob._weights(prob.weight_vector())
    B = keys.shape[0]

    def terms(raws):
        designs = jax.vmap(prob.parameterisation.from_raw)(raws)
        ctrl = jax.vmap(lambda d: prob.build(d, width))(designs)
        sim = {**prob.simulate_options, "backend": "fast"}
        sol = stjax.simulate_batch(prob.plant, ctrl, prob.task, jax.vmap(prob.family)(keys), in_axes=(None, 0, 0, None),
                                   horizon=prob.horizon, dt=prob.dt, **sim)
        return realisation_terms(sol.metrics, sol.status, w, with_lost=False)

    (track, cost), pull = jax.vjp(terms, jnp.broadcast_to(raw, (B, raw.shape[0])))
    wt = tail_weights(track, w)
    (rows,) = pull((B * wt / jnp.sum(wt * track), jnp.ones_like(cost)))
    return robust_rows(rows, jnp.full((B,), 1.0 / B))[0]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", required=True)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--horizon", type=float, default=0.5)
    p.add_argument("--width", type=float, default=0.05)
    p.add_argument("--backends", default="pallas,fast")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--interpret", action="store_true", help="the kernel through Pallas's interpreter (CPU)")
    a = p.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from stjax.tune.cli import DEFAULTS
    from stjax.tune.presets import resolve_scale
    from stjax.tune.run import arm_problem
    from stjax.tune.tuner import pathwise_objective_grad

    cfg = resolve_scale({**DEFAULTS["arm-st"], "scale": "cpu"})
    base = arm_problem(cfg, "st").replace(horizon=a.horizon, transient_s=min(5.0, a.horizon / 2))
    keys = jax.random.split(jax.random.PRNGKey(0), a.batch)
    width = jnp.asarray(a.width)
    fns, records = {}, []
    out = {"command": " ".join(["python3 -m benchmarks.pathwise", *(sys.argv[1:] if argv is None else argv)]),
           "machine": machine.device_info(), "config": vars(a), "raw_parameters": int(base.raw0.shape[0]),
           "auto_tangent_backend": base.tangent_backend(a.width), "records": records}
    path = Path(a.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    first = None
    for name in a.backends.split(","):
        if name == "fast-reverse":
            prob = base.replace(backend="fast")
            fn = jax.jit(lambda r, k, w, prob=prob: _reverse_grad(prob, r, k, w))
        else:
            prob = base.replace(backend=name, **({"interpret": True} if a.interpret and name == "pallas" else {}))
            assert prob.tangent_backend(a.width) == name, (name, prob.tangent_backend(a.width))
            fn = jax.jit(lambda r, k, w, prob=prob: pathwise_objective_grad(prob, r, k, w)[0])
        t0 = time.perf_counter()
        g = np.asarray(jax.block_until_ready(fn(base.raw0, keys, width)))
        rec = {"variant": name, "batch": a.batch, "horizon_s": a.horizon,
               "compile_and_first_s": time.perf_counter() - t0, "times_s": [], "load_avg_at_compile": machine.load()}
        if first is None:
            first = g
        rec["max_rel_vs_first"] = float(np.max(np.abs(g - first)) / np.max(np.abs(first)))
        fns[name] = fn
        records.append(rec)
        path.write_text(json.dumps(out, indent=2))
        print(f"{name:13s} compiled and first call {rec['compile_and_first_s']:.1f} s, max rel vs first "
              f"{rec['max_rel_vs_first']:.2e}", flush=True)
    for _ in range(a.repeats):
        for rec in records:
            t0 = time.perf_counter()
            jax.block_until_ready(fns[rec["variant"]](base.raw0, keys, width))
            rec["times_s"].append(time.perf_counter() - t0)
            rec["load_avg"] = machine.load()
    ref = min(records[0]["times_s"])
    for rec in records:
        rec["best_s"] = min(rec["times_s"])
        rec["median_s"] = float(np.median(rec["times_s"]))
        rec["x_first_best"] = rec["best_s"] / ref
        print(f"{rec['variant']:13s} best {rec['best_s']:.3f} s, median {rec['median_s']:.3f} s, "
              f"{rec['x_first_best']:.2f}x the first (load {rec['load_avg']})", flush=True)
    path.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
