"""The closed-loop simulator: one ``jax.lax.scan`` over a static number of steps, metrics in the carry.

One call simulates one realisation; a batch is ``jax.vmap`` over disturbances, initial states, plant or controller
parameters (all pytrees), with no Python loop over realisations::

    sol = stjax.simulate(plant, controller, task, disturbance, horizon=19.0, dt=1e-3)
    sols = jax.vmap(lambda d: stjax.simulate(plant, controller, task, d, horizon=19.0, dt=1e-3))(disturbances)

Controller modes:

* ``controller_mode="sampled"`` (default): zero-order hold at period ``Ts`` (a multiple of ``dt``, default ``dt``).
  At each sample instant the controller sees the (optionally noisy) state, its command is saturated and held while
  the plant is integrated over ``Ts / dt`` steps, and the controller state advances by ``Ts * cstate_dot``.
  References come from a table computed once per call (unbatched under ``vmap`` when the task is shared).
* ``controller_mode="continuous"``: the controller is evaluated inside the integrator (its state integrated with
  the plant's); references come from a table at every stage time of the integrator, computed once per call.

Metrics are sampled at the control instants (sampled mode) or at every step (continuous mode), accumulated online
(memory independent of the horizon). Full trajectories are recorded only with ``record_every > 0`` (decimated).

A realisation whose state becomes non-finite or exceeds ``state_bound`` is frozen at its last good state and flagged
in ``Solution.status`` (``STATUS_NAMES``) with ``fail_time``; its metrics cover only the time before the failure and
:func:`summarize` excludes it from aggregates. ``throw=True`` raises instead.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from .closed_loop import hold_update, saturate, state_status
from .integrators import STAGE_FRACTIONS, integrator_step
from .metrics import STATUS_NAMES, Status, failure_step, finalize_status, freeze, metrics_finalize, metrics_init
from .metrics import LOST_TRACKING_BOUND, metrics_update, overload_window, window_excused, window_finalize
from .metrics import window_init, window_update
from .metrics import summarize as summarize
from .disturbances import NoDisturbance
from .tasks import time_derivatives

__all__ = ["simulate", "Solution", "STATUS_NAMES", "SimulationError", "summarize", "sim_config",
           "default_initial_state"]

STATUS_OK, STATUS_NONFINITE, STATUS_BOUND = Status.OK.value, Status.NONFINITE.value, Status.BOUND.value


class SimulationError(RuntimeError):
    """Raised by ``simulate(..., throw=True)`` when a realisation fails."""


class Solution(eqx.Module):
    """The result of one closed-loop simulation (or a batch of them, with a leading batch axis everywhere).

    Attributes:
        metrics: dict of online metrics (see :func:`stjax.metrics.metrics_finalize` for names and units).
        status: a :class:`stjax.Status` code (``STATUS_NAMES``): 0 ok, 1 non-finite state, 2 state left the
            bound, 3 lost_tracking.
        fail_time: time of the failure [s] (``inf`` if none).
        final_state: plant state at the end (or at the last good step).
        final_cstate: controller state at the end.
        trajectory: ``None`` or a dict of decimated time series (``t``, ``q``, ``qd``, ``q_ref``, ``tau``,
            ``tau_cmd``, ``sigma``, ``x``, and ``workspace_error`` where the plant defines a workspace).
    """

    metrics: dict
    status: Any
    fail_time: Any
    final_state: Any
    final_cstate: Any
    trajectory: Any = None


class SimConfig(NamedTuple):
    dt: float
    n_macro: int
    n_sub: int
    continuous: bool
    integrator: str
    transient_s: float
    record_every: int
    sigma_tol: float
    state_bound: float
    t0: float
    noisy: bool
    lost_tracking_bound: float = LOST_TRACKING_BOUND
    integrator_bound: float | None = None
    window_grace_s: float = 2.0
    recovery_tol: float = 1e-3


def sim_config(*, horizon, dt, controller_mode="sampled", Ts=None, integrator="rk4", transient_s=5.0,
               record_every=0, sigma_tol=1e-3, state_bound=1e3, t0=0.0, noisy=False, lost_tracking_bound=LOST_TRACKING_BOUND,
               integrator_bound=None, window_grace_s=2.0, recovery_tol=1e-3) -> SimConfig:
    """Validate the static options (plain ``ValueError``s that say what to write instead)."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"simulate: `dt` must be a positive number of seconds, got {dt!r}.")
    if not (np.isfinite(horizon) and horizon > 0):
        raise ValueError(f"simulate: `horizon` must be a positive number of seconds, got {horizon!r}.")
    if controller_mode not in ("sampled", "continuous"):
        raise ValueError(f"simulate: `controller_mode` must be 'sampled' or 'continuous', got {controller_mode!r}.")
    continuous = controller_mode == "continuous"
    if continuous:
        if Ts is not None:
            raise ValueError("simulate: `Ts` is the sampling period of a sampled controller; "
                             "leave it out (None) with controller_mode='continuous'.")
        n_sub, h = 1, dt
    else:
        Ts = dt if Ts is None else Ts
        ratio = Ts / dt
        n_sub = int(round(ratio))
        if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * max(1.0, ratio):
            raise ValueError(
                f"simulate: the sampling period Ts = {Ts!r} s must be a whole multiple of dt = {dt!r} s "
                f"(Ts/dt = {ratio:.6g}); use e.g. Ts = {max(1, n_sub) * dt!r}."
            )
        h = n_sub * dt
    n_macro = int(round(horizon / h))
    if n_macro < 1 or abs(n_macro * h - horizon) > 1e-9 * max(1.0, horizon):
        raise ValueError(
            f"simulate: the horizon {horizon!r} s must be a whole number of {'steps' if continuous else 'periods'} "
            f"of {h!r} s; use horizon = {max(1, n_macro) * h!r}."
        )
    if record_every < 0 or (record_every and n_macro % record_every):
        raise ValueError(
            f"simulate: `record_every` ({record_every}) must divide the number of samples ({n_macro}); "
            f"divisors near it: {[d for d in range(max(1, record_every - 5), record_every + 6) if n_macro % d == 0]}."
        )
    integrator_step(integrator)  # validates the name
    for name, v in (("lost_tracking_bound", lost_tracking_bound), ("integrator_bound", integrator_bound)):
        if v is not None and not (float(v) > 0):
            raise ValueError(f"simulate: `{name}` must be a positive bound (or inf), got {v!r}.")
    for name, v in (("window_grace_s", window_grace_s), ("recovery_tol", recovery_tol)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"simulate: `{name}` must be a non-negative Python number, got {v!r}.")
    cfg = SimConfig(float(dt), n_macro, n_sub, continuous, integrator, float(transient_s), int(record_every),
                     float(sigma_tol), float(state_bound), float(t0), bool(noisy), float(lost_tracking_bound),
                     None if integrator_bound is None else float(integrator_bound), float(window_grace_s),
                     float(recovery_tol))
    return cfg


# --------------------------------------------------------------------------------------------------------------
# The scan


def _core(plant, controller, task, disturbance, x0, key, noise_std, cfg: SimConfig, x0_from_table=False):
    n = plant.n_dof
    dtype = x0.dtype
    tau_max = jnp.asarray(plant.tau_max, dtype)
    order = controller.ref_order
    step = integrator_step(cfg.integrator)
    split = plant.kinematic_split()
    h = cfg.dt * cfg.n_sub
    has_ws = hasattr(plant, "workspace_position")

    def refs_at(t):
        return time_derivatives(task, t, order).astype(dtype)

    def measure(x, k):
        if not cfg.noisy:
            return x
        return x + noise_std * jax.random.normal(jax.random.fold_in(key, k), x.shape, dtype)

    def ws_error(q, q_ref):
        if not has_ws:
            return jnp.zeros((), dtype)
        d = plant.workspace_position(q) - plant.workspace_position(q_ref)
        return jnp.sqrt(jnp.sum(d * d))

    if cfg.continuous:
        # References at every stage time of every step, computed once outside the loop (and unbatched under vmap
        # when the task is shared): the loop body then holds no inverse kinematics or nested JVPs.
        fracs = jnp.asarray(STAGE_FRACTIONS[cfg.integrator], dtype)
        ts = cfg.t0 + (jnp.arange(cfg.n_macro, dtype=dtype)[:, None] + fracs[None, :]) * cfg.dt
        xs = jax.vmap(jax.vmap(refs_at))(ts)  # (n_steps, n_stage_times, order + 1, n_dof)
        refs0 = xs[0, 0]
    else:
        ts = cfg.t0 + jnp.arange(cfg.n_macro, dtype=dtype) * h  # index * h: no accumulated rounding
        xs = jax.vmap(refs_at)(ts)
        refs0 = xs[0]
    if x0_from_table:
        # The default start, on the reference, from the very table the loop reads: e(t0) = e'(t0) = 0 and so
        # sigma(t0) = 0 exactly (evaluated by another path, the derivatives differed by rounding: sigma(0) = +-1e-18,
        # and the integrator's first step moved by +-k2 dt instead of 0).
        x0 = plant.initial_state(refs0[0], refs0[1]).astype(dtype)
    cstate0 = controller.init(measure(x0, cfg.n_macro), refs0)  # an index no sample uses

    if cfg.continuous:
        _, unravel = jax.flatten_util.ravel_pytree((x0, cstate0))

        def macro(x, c, k, t, ref_k):
            def f_flat(Xf, t_, j):
                x_, c_ = unravel(Xf)
                out = controller(c_, t_, x_, ref_k[j])
                tau = saturate(out.tau, tau_max)
                xd = plant.dynamics(x_, tau, t_, disturbance)
                return jax.flatten_util.ravel_pytree((xd, out.cstate_dot))[0], (out, tau)

            Xf, (out, tau) = step(f_flat, jax.flatten_util.ravel_pytree((x, c))[0], t, cfg.dt, split)
            x_new, c_new = unravel(Xf)
            return x_new, c_new, out, tau, ref_k[0]
    else:
        def macro(x, c, k, t, ref_k):
            out = controller(c, t, measure(x, k), ref_k)
            tau = saturate(out.tau, tau_max)

            def plant_f(x_, t_, j):
                return plant.dynamics(x_, tau, t_, disturbance), None

            def sub(i, x_):
                return step(plant_f, x_, t + i * cfg.dt, cfg.dt, split)[0]

            x_new = jax.lax.fori_loop(0, cfg.n_sub, sub, x) if cfg.n_sub > 1 else sub(0, x)
            c_new = hold_update(c, h, out.cstate_dot)
            return x_new, c_new, out, tau, ref_k

    window = overload_window(disturbance)
    if window is not None:
        window = tuple(jnp.asarray(w, dtype) for w in window)

    def body(carry, ref_k):
        x, c, (m, wm), status, fail_time, k = carry
        t = cfg.t0 + k.astype(dtype) * h
        x_new, c_new, out, tau, refs = macro(x, c, k, t, ref_k)
        q = plant.joint_positions(x)
        e = refs[0] - q
        active = status == STATUS_OK
        ws = ws_error(q, refs[0])
        excused = None if window is None else window_excused(t, window, cfg)
        m = metrics_update(m, t, h, e, ws, tau, out.tau, out.sigma, tau_max, _integrator_abs(c, n), cfg, active,
                           excused)
        if window is not None:
            wm = window_update(wm, t, h, e, out.tau, tau_max, window, cfg, active)
        finite, inside = state_status([x_new], jax.tree_util.tree_leaves(c_new), cfg.state_bound, reduce=jnp.all)
        new_status, fail_time, keep = failure_step(status, fail_time, finite, inside, t + h)
        x_next, c_next = freeze(keep, (x_new, c_new), (x, c))
        rec = None
        if cfg.record_every:
            rec = dict(t=t, x=x, q=q, qd=plant.joint_velocities(x), q_ref=refs[0], tau=tau, tau_cmd=out.tau,
                       sigma=out.sigma)
            if has_ws:
                rec["workspace_error"] = ws
        return (x_next, c_next, (m, wm), new_status, fail_time, k + 1), rec

    wm0 = () if window is None else window_init(n, dtype)
    carry0 = (x0, cstate0, (metrics_init(n, dtype, cfg.t0), wm0), jnp.asarray(STATUS_OK),
              jnp.asarray(jnp.inf, dtype), jnp.asarray(0))
    if cfg.record_every > 1:
        r = cfg.record_every
        n_out = cfg.n_macro // r

        def outer(carry, xs_chunk):
            carry, recs = jax.lax.scan(body, carry, xs_chunk, length=r)
            return carry, jax.tree_util.tree_map(lambda a: a[0], recs)

        xs_chunks = jax.tree_util.tree_map(lambda a: a.reshape((n_out, r) + a.shape[1:]), xs)
        carry, traj = jax.lax.scan(outer, carry0, xs_chunks, length=n_out)
    else:
        carry, traj = jax.lax.scan(body, carry0, xs, length=cfg.n_macro)
    x, c, (m, wm), status, fail_time, _ = carry
    status, fail_time = finalize_status(status, fail_time, m.lost_time)
    metrics = metrics_finalize(m, h, cfg, has_ws)
    if window is not None:
        metrics.update(window_finalize(wm, h, window, cfg))
    return Solution(metrics, status, fail_time, x, c, traj)


def _integrator_abs(c, n):
    """``|z|`` per joint of a controller state that is one ``(n,)`` integrator, else the largest ``|leaf|``."""
    leaves = jax.tree_util.tree_leaves(c)
    if len(leaves) == 1 and jnp.shape(leaves[0]) == (n,):
        return jnp.abs(leaves[0])
    sizes = [jnp.max(jnp.abs(a)) for a in leaves if jnp.size(a)]
    return jnp.max(jnp.stack(sizes)) if sizes else 0.0


_core_jit = eqx.filter_jit(_core)


def default_initial_state(plant, task, t0=0.0):
    """On the reference at ``t0``, moving with it (:func:`simulate`'s default start takes the same values from its
    reference table, which can differ from these in the last bit; pass ``x0=None`` to get that exact start)."""
    return _default_initial_state(plant, task, jnp.asarray(t0, float))


@eqx.filter_jit
def _default_initial_state(plant, task, t0):
    # Compiled: op by op, the derivatives of an inverse-kinematics task (the arm paper's) took 2 s.
    r = time_derivatives(task, t0, 1)
    return plant.initial_state(r[0], r[1])


def simulate(
    plant,
    controller,
    task,
    disturbance=None,
    *,
    horizon: float,
    dt: float,
    controller_mode: str = "sampled",
    Ts: float | None = None,
    integrator: str = "rk4",
    x0=None,
    key=None,
    noise_std=None,
    transient_s: float = 5.0,
    record_every: int = 0,
    sigma_tol: float = 1e-3,
    state_bound: float = 1e3,
    t0: float = 0.0,
    lost_tracking_bound: float = LOST_TRACKING_BOUND,
    integrator_bound: float | None = None,
    window_grace_s: float = 2.0,
    recovery_tol: float = 1e-3,
    throw: bool = False,
    check: bool = True,
) -> Solution:
    """Simulate one closed-loop realisation.

    Args:
        plant: a :class:`stjax.Plant` (e.g. :class:`stjax.ManipulatorPlant`); the *true* system.
        controller: a :class:`stjax.Controller` (its nominal model may differ from the plant).
        task: joint references ``task(t) -> (n_dof,)``; derivatives are taken exactly.
        disturbance: the plant's disturbance pytree (``None``: none).
        horizon: simulated time [s]; a whole number of samples.
        dt: plant integration step [s].
        controller_mode: ``"sampled"`` (zero-order hold at ``Ts``) or ``"continuous"``.
        Ts: sampling period [s], a multiple of ``dt`` (default ``dt``); sampled mode only.
        integrator: ``"euler"``, ``"semi_implicit_euler"``, ``"rk4"`` or ``"sdirk2"`` (L-stable, for stiff loops).
        x0: initial plant state (default: on the reference and moving with it,
            ``plant.initial_state(q_ref(t0), qd_ref(t0))``).
        key: PRNG key for measurement noise.
        noise_std: standard deviation of additive Gaussian noise on the measured state (sampled mode).
        transient_s: metrics with ``after_transient`` in their name start at ``t0 + transient_s``.
        record_every: record the trajectory every this many samples (0: no trajectory).
        sigma_tol: band for the reaching time of the sliding variable.
        state_bound: a realisation whose ``max |x|`` exceeds this is flagged and frozen.
        lost_tracking_bound: a realisation with ``|e| >`` this on some joint after the transient [rad] is flagged
            ``lost_tracking`` (first crossing in ``fail_time``); it is not frozen, its metrics stay valid.
        integrator_bound: optional bound on ``|z|`` of the controller's integrator state: leaving it is also
            ``lost_tracking``.
        window_grace_s: for a disturbance with an overload window ``[w0, w1]`` (:class:`stjax.LoadPulse`): lost
            tracking is excused from ``w0`` to ``w1 + window_grace_s`` [s], and the metrics gain ``window_*``
            (:mod:`stjax.metrics`).
        recovery_tol: the error band of ``window_recovery_time`` [rad].
        throw: raise :class:`SimulationError` if the (unbatched) realisation fails.
        check: run the controller's trace-time checks (e.g. the sampled PD+ loop's stability); ``False`` lets a
            diagnosed-unstable configuration run, to be flagged by ``status`` instead.

    Works under ``jax.jit``/``vmap``/``grad`` (the static options above are Python values; gains, plant parameters,
    disturbances and initial states are traced, so new values do not recompile).
    """
    noisy = noise_std is not None
    cfg = sim_config(horizon=horizon, dt=dt, controller_mode=controller_mode, Ts=Ts, integrator=integrator,
                     transient_s=transient_s, record_every=record_every, sigma_tol=sigma_tol,
                     state_bound=state_bound, t0=t0, noisy=noisy, lost_tracking_bound=lost_tracking_bound,
                     integrator_bound=integrator_bound, window_grace_s=window_grace_s, recovery_tol=recovery_tol)
    if noisy and key is None:
        raise ValueError("simulate: measurement noise (`noise_std`) needs a PRNG `key`.")
    if noisy and cfg.continuous:
        raise ValueError("simulate: measurement noise is defined per sample; use controller_mode='sampled'.")
    return simulate_config(plant, controller, task, disturbance, x0, cfg, key=key, noise_std=noise_std,
                           throw=throw, check=check)


def simulate_config(plant, controller, task, disturbance, x0, cfg: SimConfig, *, key=None, noise_std=None,
                    throw=False, check=True) -> Solution:
    """:func:`simulate` with its static options already validated (:func:`sim_config`): what the general batch
    engine maps over realisations."""
    disturbance = NoDisturbance() if disturbance is None else disturbance
    from_table = x0 is None
    if from_table:  # for the checks below; the loop starts from its reference table (see _core)
        x0 = default_initial_state(plant, task, cfg.t0)
    x0 = jnp.asarray(x0)
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        x0 = x0.astype(float)
    if x0.shape != (2 * plant.n_dof,) and not hasattr(plant, "state_size"):
        raise ValueError(f"simulate: `x0` must have shape ({2 * plant.n_dof},) for this plant, got {x0.shape}.")
    validate = getattr(controller, "validate", None)
    if check and validate is not None:
        validate(plant, dt=cfg.dt, Ts=None if cfg.continuous else cfg.dt * cfg.n_sub, y0=x0,
                 integrator=cfg.integrator)
    key = jax.random.PRNGKey(0) if key is None else key
    noise = jnp.asarray(0.0 if noise_std is None else noise_std, x0.dtype)
    sol = _core_jit(plant, controller, task, disturbance, x0, key, noise, cfg, from_table)
    if throw:
        status = np.asarray(sol.status)
        if status.ndim == 0 and int(status) in (STATUS_NONFINITE, STATUS_BOUND):
            raise SimulationError(
                f"simulate: the realisation failed at t = {float(sol.fail_time):.6g} s: "
                f"{STATUS_NAMES[int(status)]}."
            )
    return sol
