"""Gradient job: the tuning objective ``mean over the batch of sum over joints of IAE`` (smooth surrogate) and its
gradient with respect to three gains, in forward mode (``jax.jacfwd``, 3 tangents) and reverse mode (``jax.grad``;
on the arm's fast path the time loop checkpointed in blocks of ``remat`` steps), against the forward simulation's
cost. Arm: (k1, k2, slope) of the paper's super-twisting, fast path; exoskeleton: (k1, k2, lambda) of the ISTSMC,
general engine."""

from __future__ import annotations

import time

from . import machine
from .loops import loop


def job_grad(job, base):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from stjax import montecarlo as mc

    dtype = job["dtype"]
    exo = job.get("loop") == "exo"
    stjax, arm, plant, ctrl, task, family, sim_opts = loop("exo" if exo else "arm", dtype)
    rec_name, p0 = ("exo-istsmc-rk4-grad-iae", [40.0, 200.0, -0.3]) if exo else ("arm-st-rk4-grad-iae",
                                                                               [63.0, 1980.0, 2.9])
    B, steps, remat = job["batch"], job["steps"], job.get("remat", 20)
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    dist = jax.vmap(family)(keys)
    x0 = mc.default_initial_state(plant, task)
    width = job.get("smooth_width", 0.05)
    engine = "generic" if exo else job.get("engine", "fast")

    def objective(p, remat_blocks=None):
        w = jnp.asarray(width, p.dtype)
        if exo:
            c = stjax.exo_super_twisting(k1=p[0], k2=p[1], lam=p[2], smooth_width=w)
        else:
            c = stjax.arm_super_twisting(arm, k1=p[0], k2=p[1], slope=p[2], smooth_width=w)
        options = stjax.GenericOptions() if engine == "generic" else stjax.FastOptions(remat=remat_blocks)
        sol = stjax.simulate_batch(plant, c, task, dist, x0=x0, horizon=steps * 1e-3, backend=engine,
                                   options=options, **sim_opts)
        return jnp.mean(jnp.sum(sol.metrics["iae_integral"], axis=-1))

    p0 = jnp.asarray(p0)
    variants = {
        "forward": jax.jit(lambda p: objective(p)),
        "jacfwd": jax.jit(jax.jacfwd(lambda p: objective(p))),
        "grad": jax.jit(jax.grad(lambda p: objective(p, remat if engine == "fast" else None))),
    }
    res = {}
    for name, fn in variants.items():
        t0 = time.perf_counter()
        c = fn.lower(p0).compile()
        comp = time.perf_counter() - t0
        best, median, reps = machine.time_calls(c, (p0,), job.get("rep_budget_s", 5.0), max_reps=3)
        res[name] = dict(best_s=best, compile_s=comp, value=np.asarray(c(p0)).tolist(),
                         xla_memory_bytes=mc.memory_bytes(c))
    g_fwd, g_rev = np.asarray(res["jacfwd"]["value"]), np.asarray(res["grad"]["value"])
    fwd = res["forward"]
    for name in ("jacfwd", "grad"):
        rec = dict(base, name=rec_name, backend="jax", engine=engine, dtype=dtype, batch=B,
                   steps=steps, mode=name, n_devices=1,
                   realisation_steps_per_s=B * steps / res[name]["best_s"],
                   seconds=res[name]["best_s"], compile_s=res[name]["compile_s"],
                   forward_seconds=fwd["best_s"], forward_compile_s=fwd["compile_s"],
                   cost_relative_to_forward=res[name]["best_s"] / fwd["best_s"],
                   gradient=res[name]["value"], objective=fwd["value"], smooth_width=width,
                   remat_block=remat if name == "grad" and engine == "fast" else None,
                   xla_memory_bytes=res[name]["xla_memory_bytes"],
                   forward_xla_memory_bytes=fwd["xla_memory_bytes"],
                   rel_diff_jacfwd_vs_grad=float(np.max(np.abs(g_fwd - g_rev) / np.abs(g_fwd))),
                   load_after=machine.load(), **machine.peak_memory())
        machine.emit(rec)
