"""Scratch probe for the CPU fast path (``stjax.simulate_batch(..., backend="fast")``): A/B timings of option
variants, interleaved in one process, with the load average printed next to every number, and counts of what the
optimised HLO contains.

    python -m benchmarks.cpu_probe --devices 2 --dtype float64 \
        --variant '{}' --variant '{"sincos": "lib"}' --rounds 3 [--hlo]

Each variant is a dict of extra options of ``stjax.simulate_batch(..., backend="fast")``. The timed function is
the Monte Carlo chunk function (keys -> cosine disturbances -> closed loop -> metrics), as in
benchmarks/throughput.py's ``job_throughput``, sharded over ``--devices`` forced host devices (one per core).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--devices", type=int, default=1)
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--variant", action="append", default=None)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--hlo", action="store_true", help="print op counts of the optimised HLO")
    ap.add_argument("--dump", default=None, help="write the optimised HLO of each variant to DUMP_<i>.txt")
    ap.add_argument("--xla-flags", default="")
    a = ap.parse_args(argv)
    flags = os.environ.get("XLA_FLAGS", "")
    if a.devices > 1:
        flags += f" --xla_force_host_platform_device_count={a.devices}"
    flags += " " + a.xla_flags
    os.environ["XLA_FLAGS"] = flags.strip()
    import jax
    import numpy as np

    from benchmarks.loops import arm_loop
    from benchmarks.loops import cosine_family as family
    from stjax import montecarlo as mc

    stjax, arm, plant, ctrl, task = arm_loop(a.dtype)
    variants = [json.loads(v) for v in (a.variant or ["{}"])]

    devices = jax.devices()[: a.devices]
    mesh = mc.batch_mesh(devices)
    key = jax.random.PRNGKey(0)
    x0 = mc.default_initial_state(plant, task)
    idx = np.arange(a.batch)
    print(f"devices={len(devices)} dtype={a.dtype} batch={a.batch} steps={a.steps} XLA_FLAGS={flags.strip()!r}",
          flush=True)
    calls = []
    outs = []
    labels = [json.dumps(v) for v in variants]
    for i, v in enumerate(variants):
        # "xla": {flag: value} are XLA compiler options for this variant's compile only
        xla_opts = v.get("xla")
        v = {k: x for k, x in v.items() if k != "xla"}
        opts = dict(horizon=round(a.steps * 1e-3, 9), dt=1e-3, **v)
        spec = mc.chunk_spec("fast", plant, ctrl, family, opts)  # as monte_carlo builds it
        t0 = time.perf_counter()
        compiled = mc.compile_chunk(spec, plant, ctrl, task, key, x0, a.batch, mesh, xla_opts or {})
        cs = time.perf_counter() - t0
        if a.hlo or a.dump:
            txt = compiled.executable.as_text()
            if a.dump:
                with open(f"{a.dump}_{i}.txt", "w") as fh:
                    fh.write(txt)
            counts = hlo_counts(txt)
            print(f"  variant {i} {v}: HLO {counts}", flush=True)

        def call(idx, compiled=compiled):
            return compiled.run(idx)

        out = call(idx)
        jax.block_until_ready(out)
        outs.append(out)
        calls.append(call)
        print(f"  variant {i} {labels[i]}: compile {cs:.1f} s", flush=True)
    # agreement of the metrics with variant 0
    ref = jax.tree_util.tree_leaves(outs[0][0])
    for i in range(1, len(outs)):
        rel = 0.0
        for r0, ri in zip(ref, jax.tree_util.tree_leaves(outs[i][0])):
            r0, ri = np.asarray(r0, np.float64), np.asarray(ri, np.float64)
            ok = np.isfinite(r0)
            if ok.any():
                rel = max(rel, float(np.max(np.abs(ri[ok] - r0[ok]) / (np.abs(r0[ok]) + 1e-30))))
        print(f"  variant {i} vs 0: max relative metric difference {rel:.2e}", flush=True)
    best = [float("inf")] * len(variants)
    best_cpu = [float("inf")] * len(variants)
    rs = a.batch * a.steps
    for r in range(a.rounds):
        line = []
        for i, call in enumerate(calls):
            ts, cs_ = [], []
            for _ in range(a.reps):
                t0, c0 = time.perf_counter(), time.process_time()
                jax.block_until_ready(call(idx))
                ts.append(time.perf_counter() - t0)
                cs_.append(time.process_time() - c0)
            b, bc = min(ts), min(cs_)
            best[i] = min(best[i], b)
            best_cpu[i] = min(best_cpu[i], bc)
            line.append(f"v{i} {rs / b:.3g} ({rs / bc:.3g}/cpu-s)")
        print(f"round {r}: load {os.getloadavg()[0]:.2f}  rs/s: " + "  ".join(line), flush=True)
    for i in range(len(variants)):
        print(f"BEST v{i} {labels[i]}: {rs / best[i]:.3g} rs/s wall, {rs / best_cpu[i]:.3g} rs per cpu-s",
              flush=True)


def hlo_counts(txt):
    comps = re.findall(r"^(?:ENTRY )?%?([\w.\-]+) ", txt, flags=re.M)
    n_fusion_comps = sum(1 for c in comps if "fused" in c or "fusion" in c)
    n_fusion_calls = len(re.findall(r"= \S+ fusion\(", txt))
    ops = {}
    for op in ("sine", "cosine", "divide", "sqrt", "multiply", "add", "subtract", "while", "rsqrt"):
        ops[op] = len(re.findall(rf"= \S+ {op}\(", txt))
    return dict(fusion_calls=n_fusion_calls, fused_computations=n_fusion_comps, **ops)


if __name__ == "__main__":
    sys.exit(main())
