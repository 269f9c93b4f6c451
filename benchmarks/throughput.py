"""Throughput job: realisation-steps per second of the Monte Carlo chunk function (realisation keys -> disturbances
-> closed loop -> metrics in the carry), built as ``stjax.monte_carlo`` builds it (``stjax.montecarlo.chunk_spec``
/ ``compile_chunk``: the engine's typed options decided on the host from the concrete values), at each batch size
until a call exceeds the job's time limit."""

from __future__ import annotations

import dataclasses

from . import machine
from .loops import loop
from .opcount import ops_per_realisation_step

# The benchmark's backend names -> the engine of stjax.engines that runs them.
ENGINE_OF_BACKEND = {"jax": "generic", "mjx": "generic", "jax-pallas": "pallas", "jax-fast": "fast"}


def engine_fields(options) -> dict:
    """An engine's options object as a JSON-friendly dict (the exponent's form by name)."""
    return {k: (v.value if hasattr(v, "value") else v) for k, v in dataclasses.asdict(options).items()}


def chunk_options(job, engine, sim_opts):
    """The keyword options of ``stjax.montecarlo.chunk_spec`` for ``job``: the simulator's (horizon from the job's
    steps at dt = 1 ms) and the engine options that the job sets (the engine's own defaults otherwise, except
    those written here)."""
    opts = dict(sim_opts, horizon=round(job["steps"] * 1e-3, 9))
    if engine == "fast":
        opts.update(stage_loop=job.get("stage_loop", True), materialize=job.get("materialize", True))
        if job.get("unroll"):
            opts["unroll"] = job["unroll"]
    elif engine == "pallas":
        opts.update(block=job.get("block", 128), num_warps=job.get("num_warps", 4))
    if "fold" in job:
        opts["fold"] = job["fold"]
    return opts


def job_throughput(job, base):
    import jax
    import numpy as np

    from stjax import montecarlo as mc

    dtype, loop_name = job["dtype"], job.get("loop", "arm")
    stjax, arm, plant, ctrl, task, family, sim_opts = loop(loop_name, dtype)
    name = "exo-istsmc-rk4" if loop_name == "exo" else "arm-st-rk4"
    backend = job["backend"]
    engine = ENGINE_OF_BACKEND.get(backend, "fast")
    if backend == "mjx":
        plant = stjax.MJXManipulatorPlant.from_arm(arm)
    steps = job["steps"]
    spec = mc.chunk_spec(engine, plant, ctrl, family, chunk_options(job, engine, sim_opts))
    devices = jax.devices()[: job.get("devices", 1)]
    mesh = stjax.batch_mesh(devices)
    key = jax.random.PRNGKey(0)
    x0 = mc.default_initial_state(plant, task)
    peak, peak_note = machine.peak(dtype, len(devices))
    flops_per_rs, flops_tried = None, False
    for B in job["batches"]:
        idx = np.arange(B)
        xla_opts = job.get("compiler_options")
        xla_opts = mc.default_compiler_options(devices) if xla_opts is None else xla_opts  # as monte_carlo
        compiled = mc.compile_chunk(spec, plant, ctrl, task, key, x0, B, mesh, xla_opts)

        load0 = machine.load()
        best, median, reps = machine.time_calls(compiled.run, (idx,), job.get("rep_budget_s", 5.0))
        out = compiled.run(idx)
        n_failed = int(np.sum(np.asarray(out[1]) != 0))
        if flops_per_rs is None and job.get("flops") and B >= job.get("flops_batch", 256) and not flops_tried:
            flops_tried = True
            flops_per_rs = ops_per_realisation_step(stjax, plant, ctrl, task, loop_name, engine,
                                                    dict(spec.sim_options), spec.engine_options, B)
        rs = B * steps / best
        rec = dict(base, name=name, backend=backend, engine=engine, dtype=dtype, batch=B, steps=steps,
                   compiler_options=xla_opts,
                   n_devices=len(devices), realisation_steps_per_s=rs, best_s=best, median_s=median, reps=reps,
                   compile_s=compiled.compile_seconds, n_failed=n_failed, xla_memory_bytes=compiled.memory_bytes,
                   load_before=load0, load_after=machine.load(),
                   options={k: (bool(v) if k == "fold" else v) for k, v in
                            dict(spec.sim_options, **engine_fields(spec.engine_options)).items()},
                   **machine.peak_memory())
        if flops_per_rs is not None:
            rec.update(flops_per_realisation_step=flops_per_rs, achieved_flops_per_s=flops_per_rs * rs,
                       peak_flops_per_s=peak, peak_note=peak_note,
                       fraction_of_peak=None if peak is None else flops_per_rs * rs / peak)
        machine.emit(rec)
        if best > job.get("stop_after_s", 20.0):
            break
