"""Online closed-loop metrics and the status of a realisation, shared by every engine.

The metrics are an optax-style state threaded through the time loop::

    m = metrics_init(n_dof, dtype, t0)
    m = metrics_update(m, t, h, e, ws_err, tau, tau_cmd, sigma, tau_max, z_abs, cfg, active)   # every sample
    out = metrics_finalize(m, h, cfg, has_workspace)                                            # once, at the end

:class:`MetricsState` is a NamedTuple of arrays; every update is element-wise per joint except the three shared
fields (``n``, ``ws_max``, ``ws_max_after``), so the same functions serve a realisation's ``(n_dof,)`` vectors
(:func:`stjax.simulate`), batch-minor ``(n_dof, batch)`` arrays (the CPU fast path) and one joint's ``(block,)``
registers inside the GPU kernel. Memory does not grow with the horizon.

Status (:class:`Status`, names in ``STATUS_NAMES``): ``ok``; ``non-finite state`` and ``state left the bound``
(failures: the realisation is frozen at its last good state, its metrics cover the time before the failure);
``lost_tracking``: ``|e|`` exceeded ``lost_tracking_bound`` on some joint after the transient, or the controller's
integrator left ``integrator_bound`` -- the simulation continues and its metrics stay valid; its time is the first
crossing.

**Overload windows.** A disturbance that states one (``overload_window() -> (w0, w1)``, :class:`stjax.LoadPulse`) is
allowed to exceed the actuator from ``w0`` to ``w1``; no law tracks through that. The engines then excuse lost
tracking from ``w0`` to ``w1 + cfg.window_grace_s`` (``metrics_update(..., excused=...)``) and thread a
:class:`WindowState` beside the metrics (:func:`window_init`, :func:`window_update`, :func:`window_finalize`):
per joint, the peak error after the window, the recovery time (from ``w1`` until ``|e| <= cfg.recovery_tol`` for
good; ``inf``: still above it at the last sample), the IAE from ``w0`` on and the saturated share of the window's
samples. Without a window none of this is traced.
"""

from __future__ import annotations

import enum
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["MetricsState", "Status", "STATUS_NAMES", "metrics_init", "metrics_update", "metrics_finalize",
           "failure_step", "freeze", "finalize_status", "summarize", "window_is_empty", "WindowState",
           "overload_window", "window_init", "window_excused", "window_update", "window_finalize", "has_window",
           "quantile_sorted"]


class Status(enum.IntEnum):
    """Status codes of a realisation (``Solution.status``); ``STATUS_NAMES`` maps them to names."""

    OK = 0
    NONFINITE = 1
    BOUND = 2
    LOST_TRACKING = 3

    @property
    def label(self) -> str:
        return STATUS_NAMES[int(self)]


STATUS_NAMES = {Status.OK.value: "ok", Status.NONFINITE.value: "non-finite state",
                Status.BOUND.value: "state left the bound", Status.LOST_TRACKING.value: "lost_tracking"}
# The default tracking-loss bound [rad]: max |e| after the transient on any joint (simulate, monte_carlo, the tuner).
LOST_TRACKING_BOUND = 0.1
_FAILURES = (Status.NONFINITE, Status.BOUND)  # frozen; lost_tracking is not a failure of the simulation


class MetricsState(NamedTuple):
    """Running sums and extrema of one realisation (per joint unless marked shared). ``lost_time``: first sample
    time at which the joint lost track (``inf`` while it has not)."""

    n: jax.Array  # shared: samples so far
    ie: jax.Array
    iae: jax.Array
    se: jax.Array
    ie_int: jax.Array
    iae_int: jax.Array
    ise_int: jax.Array
    itae_int: jax.Array
    max_err: jax.Array
    max_err_after: jax.Array
    ws_max: jax.Array  # shared
    ws_max_after: jax.Array  # shared
    peak_tau: jax.Array
    tau_sq: jax.Array
    tv_tau: jax.Array
    sat: jax.Array
    sigma_last_out: jax.Array
    tau_prev: jax.Array
    lost_time: jax.Array


SHARED_FIELDS = ("n", "ws_max", "ws_max_after")


def initial_value(name: str, t0: float) -> float:
    """The value of a field of :class:`MetricsState` before the first sample (one joint's, or a shared one)."""
    return {"sigma_last_out": float(t0), "lost_time": float("inf")}.get(name, 0.0)


def metrics_init(n, dtype, t0) -> MetricsState:
    return MetricsState(*(jnp.full(() if k in SHARED_FIELDS else (n,), initial_value(k, t0), dtype)
                          for k in MetricsState._fields))


def metrics_update(m: MetricsState, t, h, e, ws_err, tau, tau_cmd, sigma, tau_max, z_abs, cfg, active,
                   excused=None):
    """One sample at time ``t`` (period ``h``): tracking error ``e``, tool-position error ``ws_err`` (shared),
    applied and commanded torques, sliding variable, actuator limit and ``|z|`` of the controller's integrator
    (for ``cfg.integrator_bound``). A joint loses track at the first sample after the transient with
    ``|e| > cfg.lost_tracking_bound`` (so ``max_abs_error_after_transient`` exceeds the bound exactly when it
    did), or when ``|z|`` exceeds ``cfg.integrator_bound``. ``active``: the realisation has not failed (a failed one keeps its metrics).
    ``excused`` (optional, boolean): no loss of track counts there (an overload window, :func:`window_excused`)."""
    after = t >= cfg.t0 + cfg.transient_s
    ae = jnp.abs(e)
    first = m.n == 0
    lost = after & (ae > cfg.lost_tracking_bound)
    if cfg.integrator_bound is not None:
        lost = lost | (z_abs > cfg.integrator_bound)
    if excused is not None:
        lost = lost & ~excused
    new = MetricsState(
        n=m.n + 1,
        ie=m.ie + e,
        iae=m.iae + ae,
        se=m.se + e * e,
        ie_int=m.ie_int + h * e,
        iae_int=m.iae_int + h * ae,
        ise_int=m.ise_int + h * e * e,
        itae_int=m.itae_int + h * (t - cfg.t0) * ae,
        max_err=jnp.maximum(m.max_err, ae),
        max_err_after=jnp.where(after, jnp.maximum(m.max_err_after, ae), m.max_err_after),
        ws_max=jnp.maximum(m.ws_max, ws_err),
        ws_max_after=jnp.where(after, jnp.maximum(m.ws_max_after, ws_err), m.ws_max_after),
        peak_tau=jnp.maximum(m.peak_tau, jnp.abs(tau)),
        tau_sq=m.tau_sq + h * tau * tau,
        tv_tau=m.tv_tau + jnp.where(first, 0.0, jnp.abs(tau - m.tau_prev)),
        sat=m.sat + (jnp.abs(tau_cmd) > tau_max),
        sigma_last_out=jnp.where(jnp.abs(sigma) > cfg.sigma_tol, t, m.sigma_last_out),
        tau_prev=tau,
        lost_time=jnp.where(lost, jnp.minimum(m.lost_time, t), m.lost_time),
    )
    return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, m)


class WindowState(NamedTuple):
    """Per joint, for a disturbance with an overload window ``[w0, w1]`` (module docstring)."""

    peak_during: jax.Array  # max |e| over the samples in [w0, w1] [rad]
    peak_after: jax.Array  # max |e| over the samples t >= w1 [rad]
    last_above: jax.Array  # last sample t >= w1 with |e| > cfg.recovery_tol (-inf: none) [s]
    last_lost: jax.Array  # last sample t >= w1 with |e| > cfg.lost_tracking_bound (-inf: none) [s]
    iae_from: jax.Array  # integral of |e| dt over the samples t >= w0 [rad s]
    sat_in: jax.Array  # samples in [w0, w1] with |tau_cmd| > tau_max
    n_in: jax.Array  # samples in [w0, w1]


def overload_window(disturbance):
    """The disturbance's overload window ``(w0, w1)``, or ``None`` (also for a plain function or ``None``)."""
    f = getattr(disturbance, "overload_window", None)
    return None if f is None else f()


def window_init(n, dtype) -> WindowState:
    return WindowState(*(jnp.full((n,), -jnp.inf if k.startswith("last_") else 0.0, dtype)
                         for k in WindowState._fields))


def window_excused(t, window, cfg):
    """Lost tracking is excused at ``w0 <= t <= w1 + cfg.window_grace_s``."""
    w0, w1 = window
    return (t >= w0) & (t <= w1 + cfg.window_grace_s)


def window_update(w: WindowState, t, h, e, tau_cmd, tau_max, window, cfg, active) -> WindowState:
    """One sample at time ``t`` (the same arguments as :func:`metrics_update`; ``window`` broadcasts against ``e``)."""
    w0, w1 = window
    ae = jnp.abs(e)
    after, inside = t >= w1, (t >= w0) & (t <= w1)
    new = WindowState(
        peak_during=jnp.where(inside, jnp.maximum(w.peak_during, ae), w.peak_during),
        peak_after=jnp.where(after, jnp.maximum(w.peak_after, ae), w.peak_after),
        last_above=jnp.where(after & (ae > cfg.recovery_tol), t, w.last_above),
        last_lost=jnp.where(after & (ae > cfg.lost_tracking_bound), t, w.last_lost),
        iae_from=w.iae_from + jnp.where(t >= w0, h * ae, 0.0),
        sat_in=w.sat_in + (inside & (jnp.abs(tau_cmd) > tau_max)),
        n_in=w.n_in + inside,
    )
    return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, w)


def window_finalize(w: WindowState, h, window, cfg) -> dict:
    """The window metrics by name, per joint. ``window_recovery_time``: from ``w1`` until ``|e| <= recovery_tol`` for
    good (0: never above it after ``w1``; ``inf``: above it at the last sample); a realisation's recovery is the
    largest over its joints. ``window_recovery_time_to_bound``: the same for ``lost_tracking_bound``."""
    t_last = cfg.t0 + (cfg.n_macro - 1) * h
    w1 = window[1]

    def recovery(last):
        return jnp.where(last >= t_last - 0.5 * h, jnp.inf, jnp.where(jnp.isfinite(last), last + h - w1, 0.0))

    return {"window_peak_error_during": w.peak_during,  # [rad]
            "window_peak_error_after": w.peak_after,  # [rad]
            "window_recovery_time": recovery(w.last_above),  # [s]
            "window_recovery_time_to_bound": recovery(w.last_lost),  # [s]
            "window_iae_from": w.iae_from,  # [rad s]
            "window_saturation_fraction": w.sat_in / jnp.maximum(w.n_in, 1)}


def has_window(metrics) -> bool:
    """Whether ``metrics`` (an engine's, by name) carry the window metrics of :func:`window_finalize`: the run's
    disturbance stated an overload window, and its loss of track was excused there."""
    return "window_recovery_time" in metrics


def window_is_empty(cfg) -> bool:
    """No sample lies at or after ``t0 + transient_s`` (the after-transient metrics are then undefined)."""
    last = cfg.t0 + (cfg.n_macro - 1) * cfg.dt * cfg.n_sub
    return not last >= cfg.t0 + cfg.transient_s


def warn_if_window_empty(cfg) -> None:
    if window_is_empty(cfg):
        warnings.warn(f"stjax: transient_s = {cfg.transient_s:g} s leaves no sample of the horizon "
                      f"{cfg.n_macro * cfg.dt * cfg.n_sub:g} s; the after-transient metrics are NaN.",
                      RuntimeWarning, stacklevel=2)


def metrics_finalize(m: MetricsState, h, cfg, has_workspace) -> dict:
    """The metrics by name (per joint ``(..., n_dof)`` unless shared), with units."""
    n = jnp.maximum(m.n, 1)
    span = jnp.maximum(m.n * h, h)
    empty = window_is_empty(cfg)
    warn_if_window_empty(cfg)  # at trace time: once per compiled engine

    def after(v):
        return jnp.full_like(v, jnp.nan) if empty else v

    out = {
        "ie_sum": m.ie,  # arm paper eq. 61: sum over samples [rad]
        "iae_sum": m.iae,  # eq. 62 [rad]
        "mse": m.se / n,  # eq. 63 [rad^2]
        "ie_integral": m.ie_int,  # integral of e dt [rad s]
        "iae_integral": m.iae_int,  # integral of |e| dt [rad s]
        "ise_integral": m.ise_int,  # integral of e^2 dt [rad^2 s]
        "itae_integral": m.itae_int,  # integral of t |e| dt [rad s^2]
        "max_abs_error": m.max_err,  # [rad]
        "max_abs_error_after_transient": after(m.max_err_after),  # t >= t0 + transient_s [rad]
        "peak_torque": m.peak_tau,  # applied (saturated) torque [N m]
        "rms_torque": jnp.sqrt(m.tau_sq / span),  # [N m]
        "saturation_fraction": m.sat / n,  # fraction of samples with |tau_cmd| > tau_max
        "chattering_index": m.tv_tau / span,  # total variation of applied tau per second [N m/s]
        "reaching_time": m.sigma_last_out - cfg.t0,  # last time |sigma| > sigma_tol [s]
        "n_samples": m.n,
    }
    if has_workspace:
        out["max_workspace_error"] = m.ws_max  # ||FK(q) - FK(q_ref)|| [m]
        out["max_workspace_error_after_transient"] = after(m.ws_max_after)
    return out


def failure_step(status, fail_time, finite, inside, t_end):
    """One step of the failure flags: a realisation still ``ok`` whose new state is not ``finite`` or not
    ``inside`` the state bound gets that status and the failure time ``t_end``. Returns ``(status, fail_time,
    keep)``; ``keep``: take the new state (else freeze at the old one, with :func:`freeze`)."""
    active = status == Status.OK
    new_status = jnp.where(~active, status, jnp.where(~finite, Status.NONFINITE.value,
                                                      jnp.where(~inside, Status.BOUND.value, Status.OK.value)))
    failing = active & (new_status != Status.OK)
    fail_time = jnp.where(failing, t_end, fail_time)
    return new_status, fail_time, new_status == Status.OK


def freeze(keep, new, old):
    """``new`` where ``keep``, else ``old`` (leaf by leaf)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), new, old)


def finalize_status(status, fail_time, lost_time, joint_axis=-1):
    """``lost_tracking`` for a realisation that is ``ok`` at the end but lost track, with the first crossing over
    its joints (``lost_time`` of :class:`MetricsState`, joints along ``joint_axis``) in ``fail_time``; failures
    keep theirs."""
    lost_time = jnp.min(lost_time, axis=joint_axis)
    lost = (status == Status.OK) & jnp.isfinite(lost_time)
    return (jnp.where(lost, Status.LOST_TRACKING.value, status).astype(jnp.result_type(status)),
            jnp.where(lost, lost_time, fail_time))


def frozen_time(status, fail_time):
    """On the host, per realisation: the time from which its state and metrics are frozen -- ``fail_time`` for a
    failure (non-finite state, state bound), ``inf`` otherwise. A ``lost_tracking`` realisation keeps running to the
    end of the horizon (its ``fail_time`` is the first time it lost track), so its trajectory is valid throughout."""
    status, fail_time = np.asarray(status), np.asarray(fail_time, dtype=float)
    failed = np.isin(status, [s.value for s in _FAILURES])
    return np.where(failed, fail_time, np.inf)


def summarize(sol, *, quantiles=(0.05, 0.5, 0.95), cvar_alpha=0.9) -> dict:
    """Aggregate a batch of solutions (leading batch axis) over the realisations that completed (``ok`` and
    ``lost_tracking``: their metrics are valid; failed ones are frozen and left out).

    Returns ``{"n", "n_failed", "failures": {status name: count}, "n_lost_tracking", "lost_tracking_rate",
    "metrics": {name: {"mean", "std", "q05", "q50", "q95", "cvar90", "max"}}}``: ``n_failed`` and ``failures``
    count every status other than ``ok`` (``lost_tracking`` included); CVaR is the mean of the worst
    ``1 - cvar_alpha`` fraction.
    """
    status = np.asarray(sol.status).reshape(-1)
    done = (status == Status.OK) | (status == Status.LOST_TRACKING)
    failures = {STATUS_NAMES[s]: int(np.sum(status == s)) for s in STATUS_NAMES if s != Status.OK}
    n_lost = failures[STATUS_NAMES[Status.LOST_TRACKING]]
    out = {"n": int(status.size), "n_failed": int((status != Status.OK).sum()), "failures": failures,
           "n_lost_tracking": n_lost, "lost_tracking_rate": n_lost / max(int(status.size), 1), "metrics": {}}
    for name, v in sol.metrics.items():
        v = np.asarray(v)
        v = v.reshape((status.size,) + v.shape[v.ndim - (v.ndim - 1):]) if v.ndim else v.reshape(1)
        good = v[done]
        if good.shape[0] == 0:
            continue
        out["metrics"][name] = _statistics(good, quantiles, cvar_alpha)
    return out


def _statistics(good, quantiles, cvar_alpha):
    # One sort per component, along contiguous rows (the statistics along axis 0 of (N, k) are strided and
    # np.quantile partitions again per call: 5x slower at N = 10^6); the quantiles are read off the sorted
    # rows by np.quantile's default (linear) rule, in float64.
    shape = good.shape[1:]
    rows = np.sort(np.ascontiguousarray(good.reshape(good.shape[0], -1).T), axis=-1)
    m = rows.shape[-1]
    tail = rows[:, int(np.floor(cvar_alpha * m)):]
    with np.errstate(invalid="ignore"):  # the std of a component holding inf is nan, as np.std's
        mean, std = rows.mean(-1), rows.std(-1)
    stats = {"mean": mean, "std": std, "max": rows[:, -1], f"cvar{int(round(cvar_alpha * 100))}": tail.mean(-1)}
    for qq in quantiles:
        stats[f"q{int(round(qq * 100)):02d}"] = quantile_sorted(rows, qq)
    return {k: np.asarray(v).reshape(shape).tolist() for k, v in stats.items()}


def quantile_sorted(rows, q: float):
    """The ``q`` quantile along the last axis of ``rows``, sorted ascending along it, by np.quantile's default
    (linear) rule in float64, with infinite entries kept: where the rule lands on an entry (no interpolation) it
    is that entry, and between a finite entry and ``inf`` it is ``inf`` (np.quantile computes ``inf - inf`` or
    ``0 * inf`` there and returns nan)."""
    rows = np.asarray(rows)
    m = rows.shape[-1]
    h = float(q) * (m - 1)
    lo = int(np.floor(h))
    t = h - lo
    a, b = rows[..., lo].astype(np.float64), rows[..., min(lo + 1, m - 1)].astype(np.float64)
    with np.errstate(invalid="ignore"):  # the where keeps a where a == b (inf - inf) or t == 0 (0 * inf)
        return np.where((a == b) | (t == 0.0), a, a + (b - a) * t)
