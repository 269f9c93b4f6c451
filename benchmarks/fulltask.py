"""Full-task job: ``stjax.monte_carlo`` over the arm paper's whole 19 s task (19 000 RK4 steps per realisation),
streamed to a temporary folder; the rate excludes the compile, ``seconds`` includes it."""

from __future__ import annotations

import tempfile

from . import machine
from .loops import arm_loop, cosine_family


def job_fulltask(job, base):
    import jax

    dtype = job["dtype"]
    stjax, arm, plant, ctrl, task = arm_loop(dtype)
    n = job["n"]
    load0 = machine.load()
    with tempfile.TemporaryDirectory() as tmp:
        res = stjax.monte_carlo(plant, ctrl, task, cosine_family, n, jax.random.PRNGKey(0), horizon=19.0, dt=1e-3,
                                out_dir=tmp, progress=False, chunk_size=job.get("chunk_size"),
                                compiler_options=job.get("compiler_options"))
    r, s = res.record, res.summary
    q95 = s["metrics"].get("max_abs_error_after_transient", {}).get("q95")
    machine.emit(dict(base, name="arm-st-rk4-full-task", backend="jax", engine=r.backend, dtype=dtype, batch=n,
                      steps=19000, n_devices=r.n_devices, chunk_size=r.chunk_size, n_chunks=r.n_chunks,
                      realisation_steps_per_s=n * 19000 / (r.seconds - r.compile_seconds), seconds=r.seconds,
                      compile_s=r.compile_seconds, n_failed=s["n_failed"], failures=s["failures"],
                      iae_sum_mean=s["metrics"].get("iae_sum", {}).get("mean"),
                      max_abs_error_after_transient_q95=q95,
                      timings=r.timings, compiler_options=r.compiler_options, xla_memory_bytes=r.memory_bytes,
                      load_before=load0, load_after=machine.load(), **machine.peak_memory()))
