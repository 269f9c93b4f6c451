"""A/B timings of the whole-loop GPU kernel's options through the Monte Carlo chunk function (keys -> cosine
disturbances -> kernel -> metrics), as benchmarks/throughput.py's ``job_throughput`` times it, interleaved in one
process.

    python -m benchmarks.kernel_variants --dtype float32 --batch 1048576 \
        --variant '{"fold": false, "sincos": "lib", "runtime_classic": false}' --variant '{}'

Each variant is a dict of options of ``stjax.simulate_batch(..., backend="pallas")`` (``block``, ``num_warps``,
``sincos``, ``runtime_classic``, ``rsqrt``, ``fold``, ``classic``, ``same_arm``; ``fold``, ``classic`` and
``same_arm`` absent: what monte_carlo decides on the host). Variant 0 is the reference of the agreement check.
Writes ``--json`` (default ``$OUT/kernel_variants_<dtype>.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--batch", type=int, action="append", default=None)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--variant", action="append", default=None)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json", default=None, help="output path (default: $OUT/kernel_variants_<dtype>.json)")
    a = ap.parse_args(argv)
    import jax

    if a.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import numpy as np

    from benchmarks.loops import arm_loop, cosine_family
    from stjax import montecarlo as mc

    stjax, arm, plant, ctrl, task = arm_loop(a.dtype)
    dev = jax.devices()[0]
    info = dict(device=getattr(dev, "device_kind", str(dev)), platform=dev.platform, jax_version=jax.__version__,
                dtype=a.dtype, steps=a.steps, command="python -m benchmarks.kernel_variants " + " ".join(
                    sys.argv[1:] if argv is None else argv))
    print(info, flush=True)
    variants = [json.loads(v) for v in (a.variant or ["{}"])]
    mesh = mc.batch_mesh([dev])
    key = jax.random.PRNGKey(0)
    x0 = mc.default_initial_state(plant, task)
    out_path = a.json or os.path.join(os.environ.get("OUT", "/tmp"), f"kernel_variants_{a.dtype}.json")
    recs = []
    for B in a.batch or [1 << 20]:
        idx = np.arange(B)
        calls, outs = [], []
        for i, v in enumerate(variants):
            spec = mc.chunk_spec("pallas", plant, ctrl, cosine_family,
                                 dict(horizon=round(a.steps * 1e-3, 9), dt=1e-3, **v))
            t0 = time.perf_counter()
            try:
                compiled = mc.compile_chunk(spec, plant, ctrl, task, key, x0, B, mesh)
            except Exception as exc:  # a variant that does not compile is reported, not fatal
                print(f"B={B} v{i} {v}: FAILED {type(exc).__name__}: {str(exc)[:800]}", flush=True)
                calls.append(None)
                outs.append(None)
                continue
            cs = time.perf_counter() - t0

            def call(compiled=compiled):
                return compiled.run(idx)

            out = jax.block_until_ready(call())
            calls.append(call)
            outs.append(out)
            rel = None
            if outs[0] is not None and i > 0:
                ok = np.asarray(outs[0][1]) == 0
                per = {}
                for name in outs[0][0]:
                    r0 = np.asarray(outs[0][0][name], np.float64)[ok]
                    ri = np.asarray(out[0][name], np.float64)[ok]
                    d = np.abs(ri - r0) / np.maximum(np.abs(r0), 1e-30)
                    per[name] = dict(max=float(d.max(initial=0.0)), median=float(np.median(d)),
                                     n_above_1e_6=int((d > 1e-6).sum()))
                worst = max(per, key=lambda k: per[k]["max"])
                rel = dict(max_rel_metric_diff=per[worst]["max"], worst_metric=worst, per_metric=per,
                           n_ok=int(ok.sum()),
                           status_equal=bool(np.array_equal(np.asarray(outs[0][1]), np.asarray(out[1]))))
            short = None if rel is None else {k: rel[k] for k in rel if k != "per_metric"}
            if rel is not None:
                short["worst"] = rel["per_metric"][rel["worst_metric"]]
            print(f"B={B} v{i} {v}: compile {cs:.1f} s, agreement with v0 {short}", flush=True)
            recs.append(dict(info, kind="compile", batch=B, variant=v, compile_s=cs, agreement=rel))
        best = [float("inf")] * len(variants)
        for r in range(a.rounds):
            for i, call in enumerate(calls):
                if call is None:
                    continue
                for _ in range(a.reps):
                    t0 = time.perf_counter()
                    jax.block_until_ready(call())
                    best[i] = min(best[i], time.perf_counter() - t0)
        for i, v in enumerate(variants):
            if calls[i] is None:
                continue
            rs = B * a.steps / best[i]
            print(f"B={B} v{i} {v}: best {best[i] * 1e3:.2f} ms, {rs:.3g} rs/s", flush=True)
            recs.append(dict(info, kind="throughput", batch=B, variant=v, best_s=best[i], realisation_steps_per_s=rs))
        with open(out_path, "w") as f:
            json.dump(recs, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
