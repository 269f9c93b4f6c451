"""Per-realisation loops without JAX (loop over realisations, loop over steps), timed once and checked against
``stjax.simulate_batch(..., backend="generic")`` on the same realisations (``agreement_with_jax``): the arm's loop in
pure NumPy (``backend="numpy-loop"``, benchmarks/numpy_loop.py) or with Pinocchio's C++ rigid-body algorithms
(``"pinocchio-loop"``, benchmarks/pinocchio_loop.py, needs the ``bench`` extra), and the exoskeleton's loop in
NumPy (benchmarks/numpy_exo_loop.py). The baselines are independent implementations of the loops (their own
dynamics and control law; only the reference table comes from stjax)."""

from __future__ import annotations

import time

from . import machine
from .loops import EXO_OPTS, arm_loop, cosine_family, exo_family, exo_loop


def _agreement(sol, xf, iae):
    import numpy as np

    return dict(max_abs_final_state=float(np.max(np.abs(np.asarray(sol.final_state) - xf))),
                max_rel_iae_sum=float(np.max(np.abs(np.asarray(sol.metrics["iae_sum"]) - iae) / np.abs(iae))))


def _record(base, name, backend, job, seconds, agreement, load0):
    B, steps = job["batch"], job["steps"]
    return dict(base, name=name, backend=backend, engine=backend.split("-")[0], dtype="float64", batch=B,
                steps=steps, n_devices=1, realisation_steps_per_s=B * steps / seconds, best_s=seconds, compile_s=0.0,
                agreement_with_jax=agreement, load_before=load0, load_after=machine.load(), **machine.peak_memory())


def job_numpy(job, base):
    if job.get("loop") == "exo":
        return _job_numpy_exo(job, base)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from stjax import montecarlo as mc

    from . import numpy_loop as nl

    backend = job.get("backend", "numpy-loop")
    if backend == "pinocchio-loop":
        try:
            from . import pinocchio_loop as loop_mod
        except ImportError as exc:
            machine.emit(dict(base, name="numpy-skipped", backend=backend, dtype="float64",
                              error=f"pinocchio is not installed ({exc}); pip install -e '.[bench]'"))
            return
    else:
        loop_mod = nl

    stjax, arm, plant, ctrl, task = arm_loop("float64")
    steps, B = job["steps"], job["batch"]
    ts = jnp.arange(steps) * 1e-3
    refs = np.asarray(jax.vmap(lambda t: stjax.time_derivatives(task, t, 2))(ts))
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    dist = jax.vmap(cosine_family)(keys)
    dnp = {k: np.asarray(getattr(dist, k)) for k in ("amplitude", "omega", "q_gain", "qd_gain", "phase")}
    x0 = np.asarray(mc.default_initial_state(plant, task))
    x0 = np.concatenate([x0[:4] + 0.02, x0[4:]])  # off the reference: sign(sigma(0)) not decided by rounding
    x0s = np.tile(x0, (B, 1))
    load0 = machine.load()
    t0 = time.perf_counter()
    xf, zf, iae = loop_mod.simulate_batch(nl.arm_to_numpy(arm), refs, dnp, x0s, dt=1e-3)
    seconds = time.perf_counter() - t0
    sol = stjax.simulate_batch(plant, ctrl, task, dist, x0=jnp.asarray(x0s), in_axes=(None, None, 0, 0),
                               horizon=steps * 1e-3, dt=1e-3, backend="generic")
    machine.emit(_record(base, "arm-st-rk4", backend, job, seconds, _agreement(sol, xf, iae), load0))


def _job_numpy_exo(job, base):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from stjax import montecarlo as mc

    from . import numpy_exo_loop as ne

    stjax, plant, ctrl, task = exo_loop("float64")
    steps, B = job["steps"], job["batch"]
    n_sub = round(EXO_OPTS["Ts"] / EXO_OPTS["dt"])
    dist = jax.vmap(exo_family)(jax.random.split(jax.random.PRNGKey(0), B))
    x0 = np.asarray(mc.default_initial_state(plant, task))
    x0s = np.tile(x0 + np.r_[0.02, -0.03, np.zeros(6)], (B, 1))  # off the reference, as the arm's loop
    refs = ne.reference_table(task, steps // n_sub, EXO_OPTS["Ts"])
    load0 = machine.load()
    t0 = time.perf_counter()
    xf, zf, iae = ne.simulate_batch(ne.params_to_numpy(plant.params), refs, ne.disturbance_to_numpy(dist), x0s,
                                    dt=EXO_OPTS["dt"], Ts=EXO_OPTS["Ts"])
    seconds = time.perf_counter() - t0
    sol = stjax.simulate_batch(plant, ctrl, task, dist, x0=jnp.asarray(x0s), in_axes=(None, None, 0, 0),
                               horizon=round(steps * EXO_OPTS["dt"], 9), backend="generic", **EXO_OPTS)
    machine.emit(_record(base, "exo-istsmc-rk4", "numpy-loop", job, seconds, _agreement(sol, xf, iae), load0))
