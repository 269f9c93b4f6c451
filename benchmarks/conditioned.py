"""Throughput of the conditioned super-twisting law (``stjax.arm_conditioned_st``) against the plain law, on the CPU
fast path and on the general engine, on the arm tuner's random-phase family at a limit where the conditioning acts;
with ``--configs`` any of the laws ``plain``, ``conditioned``, ``implicit`` (``stjax.arm_implicit_st``),
``conditioned_implicit`` (``stjax.arm_conditioned_implicit_st``) on any engine.

    python -m benchmarks.conditioned --json benchmarks/results/conditioned_cpu.json [--batch 256] [--steps 1000]
    python -m benchmarks.conditioned --json benchmarks/results/conditioned_gpu.json --gpu --batch 1048576 --steps 200
    python -m benchmarks.conditioned --json benchmarks/results/implicit_cpu.json \
        --configs plain:fast,implicit:fast,conditioned:fast,conditioned_implicit:fast

``--gpu``: the GPU kernel (``backend="pallas"``) and the fast path for both laws, and each law's kernel result
checked against the fast path's on the same batch (``max_rel_state_vs_fast``).

Each configuration: ``stjax.simulate_batch`` compiled and warmed up by a first call (``compile_s`` includes that
call), then timed best of ``--repeats`` calls (``machine.time_calls``); ``realisation_steps_per_s = batch * steps / best_s``. float64, RK4,
dt = 1 ms. The JSON is rewritten after each configuration.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import machine

CONFIGS = (("plain", "fast"), ("conditioned", "fast"), ("conditioned", "generic"))
GPU_CONFIGS = (("plain", "pallas"), ("conditioned", "pallas"), ("plain", "fast"), ("conditioned", "fast"))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", required=True)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--limit", type=float, default=1.8, help="actuator limit [N m]")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--gpu", action="store_true", help="the kernel and the fast path (GPU_CONFIGS)")
    p.add_argument("--configs", default=None,
                   help="LAW:BACKEND,... instead of CONFIGS / GPU_CONFIGS (laws: plain, conditioned, implicit, "
                        "conditioned_implicit)")
    a = p.parse_args(argv)

    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    import stjax

    arm = stjax.anthropomorphic_arm()
    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, a.limit))
    dist = jax.vmap(lambda k: stjax.random_phase_disturbance(k, 4))(
        jax.random.split(jax.random.PRNGKey(0), a.batch))
    laws = {"plain": stjax.arm_super_twisting(arm),
            "conditioned": stjax.arm_conditioned_st(arm, tau_max=np.full(4, a.limit)),
            "implicit": stjax.arm_implicit_st(arm),
            "conditioned_implicit": stjax.arm_conditioned_implicit_st(arm, tau_max=np.full(4, a.limit))}
    configs = (GPU_CONFIGS if a.gpu else CONFIGS) if a.configs is None else tuple(
        tuple(c.split(":")) for c in a.configs.split(","))
    args = sys.argv[1:] if argv is None else argv
    out = {"command": " ".join(["python -m benchmarks.conditioned", *args]), "machine": machine.device_info(),
           "config": vars(a), "records": []}
    path = Path(a.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    finals = {}
    for law, backend in configs:
        def call():
            return stjax.simulate_batch(plant, laws[law], task, dist, horizon=a.steps * 1e-3, dt=1e-3,
                                        backend=backend, transient_s=0.0)

        t0 = time.perf_counter()
        sol = jax.block_until_ready(call())
        compile_s = time.perf_counter() - t0
        best, _, _ = machine.time_calls(call, (), budget_s=float("inf"), max_reps=a.repeats, warm=False)
        rec = {"law": law, "backend": backend, "batch": a.batch, "steps": a.steps, "compile_s": compile_s,
               "best_s": best, "realisation_steps_per_s": a.batch * a.steps / best,
               "saturation_fraction_mean": float(np.mean(np.asarray(sol.metrics["saturation_fraction"]).sum(-1))),
               "load_avg": machine.load()}
        finals[(law, backend)] = np.asarray(sol.final_state)
        if backend == "fast" and (law, "pallas") in finals:
            ref = finals[(law, "fast")]
            rec["max_rel_state_vs_fast"] = float(np.max(np.abs(finals[(law, "pallas")] - ref))
                                                 / max(np.max(np.abs(ref)), 1e-300))
        out["records"].append(rec)
        path.write_text(json.dumps(out, indent=2))
        print(f"{law:20s} {backend:8s} {rec['realisation_steps_per_s']:.3g} realisation-steps/s "
              f"(best {best:.2f} s, compile {compile_s:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
