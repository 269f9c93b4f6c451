"""Batched rollouts of arm designs on the random-phase family, and the tuning objective over a batch.

A *design* is a dict ``{"k1", "k2", "surface_slope"}`` of per-joint arrays. :func:`arm_rollouts` simulates
``n_designs x n_realisations`` closed loops in one :func:`stjax.simulate_batch` call (the CPU fast path for the
explicit, conditioned, implicit and conditioned implicit super-twisting laws; the GPU kernel for the plain law
only), sharing the realisations across designs
(common random numbers, which the antithetic estimator and the derivative-free baselines need).

Per realisation (:func:`realisation_terms`, all totals over joints): the tracking term
``track = min(iae, clip_iae) + w_lost * lost`` (``iae`` the time integral of ``|e|`` [rad s], ``lost`` the
tracking-loss indicator, which enters the zeroth-order estimator only: it has no derivative), and the cost term
``cost = w_chat * chattering + w_sat * saturation_fraction`` (``chattering`` the total variation of the applied
torque per second [N m/s]; ``saturation_fraction`` the share of samples whose *commanded* torque exceeds the limit:
the plant still saturates, the objective also penalises asking for more). A failed realisation (non-finite state,
state bound) has ``track = clip_iae + w_lost`` and ``cost = w_fail`` (:func:`realisation_terms`). The design's
objective
(:func:`design_objective`) is

    J = log( (1 - w_cvar) mean(track) + w_cvar CVaR_alpha(track) ) + mean(cost),

CVaR the mean of the worst ``1 - alpha`` fraction. Why the logarithm: the tracking term spans four decades between
the paper's gains and a good design, so that with a plain sum any fixed chattering weight either dominates or
vanishes; in log form ``w_chat`` is scale-free -- one N m/s of chattering is worth a relative change ``w_chat`` of
the tracking aggregate, on a 3 s training horizon as on the 19 s held-out one -- and the optimum of the trade-off
sits where ``d log(IAE) / d chattering = -w_chat``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..control.arm import arm_super_twisting
from ..control.conditioned import arm_conditioned_st
from ..control.implicit import arm_conditioned_implicit_st, arm_implicit_st
from ..metrics import LOST_TRACKING_BOUND, Status, has_window
from ..montecarlo import simulate_batch
from .family import random_phase_disturbance

__all__ = ["ARM_KINDS", "ObjectiveWeights", "arm_rollouts", "realisation_terms", "design_objective", "objective_from_metrics",
           "crn_rollouts", "tail_weights", "aggregate", "lost_mask", "LOST_THRESHOLD"]

LOST_THRESHOLD = LOST_TRACKING_BOUND  # [rad] max |e| after the transient on any joint


class ObjectiveWeights(NamedTuple):
    chattering: float = 0.01  # per N m/s, on the log of the tracking aggregate
    saturation: float = 1.0
    lost: float = 1.0
    cvar: float = 0.5
    cvar_alpha: float = 0.9
    clip_iae: float = 10.0  # per-realisation IAE is clipped here (a lost realisation's IAE says only "lost")
    fail: float = 10.0  # the cost term of a failed realisation: what an infeasible design pays (Objective.constraint)


ARM_KINDS = ("st", "cst", "ist", "cist")  # explicit, conditioned, implicit, conditioned implicit super-twisting


def _controller(arm, design, kind, tau_max, smooth_width, Ts=1e-3):
    """The arm controller of law ``kind`` (:data:`ARM_KINDS`) with a design's gains: ``smooth_width`` smooths the
    explicit laws (``None``: exact); the implicit laws have nothing to smooth (their input is continuous in sigma)
    and ignore it, and are built for the loop's sampling period ``Ts``."""
    k = dict(k1=design["k1"], k2=design["k2"], slope=design["surface_slope"])
    if kind == "st":
        return arm_super_twisting(arm, **k, smooth_width=smooth_width)
    if kind == "cst":
        return arm_conditioned_st(arm, **k, tau_max=tau_max, smooth_width=smooth_width)
    if kind == "ist":
        return arm_implicit_st(arm, **k, Ts=float(Ts))
    if kind == "cist":
        return arm_conditioned_implicit_st(arm, **k, tau_max=tau_max, Ts=float(Ts))
    raise ValueError(f"arm_rollouts: `kind` must be one of {ARM_KINDS}, got {kind!r}.")


def arm_rollouts(plant, task, designs, keys, *, kind="st", horizon, dt=1e-3, transient_s=None, smooth_width=None,
                 backend="auto"):
    """Metrics of every design on every realisation: ``designs`` a dict of ``(n_designs, n)`` arrays, ``keys``
    ``(n_real, 2)`` PRNG keys of the random-phase family; returns ``(metrics, status)`` with a leading
    ``(n_designs, n_real)``. ``transient_s`` defaults to ``min(5, horizon / 2)``; the loop samples at ``dt``."""
    transient_s = min(5.0, horizon / 2) if transient_s is None else transient_s
    return crn_rollouts(plant, task, designs, keys,
                        lambda d: _controller(plant.arm, d, kind, plant.tau_max, smooth_width, Ts=dt),
                        lambda k: random_phase_disturbance(k, plant.n_dof), horizon=horizon, dt=dt,
                        transient_s=transient_s,
                        backend=backend if kind == "st" or backend != "pallas" else "auto")


def design_axes(controller, design: dict):
    """The ``in_axes`` of ``controller(design)`` under a ``vmap`` over designs: 0 for the leaves that depend on the
    design, None for the rest (its nominal model, a fixed exponent): read off the builder's jaxpr, so that the
    engines get one shared model and pack only the gains per realisation (the GPU kernel compiles a per-realisation
    model and a second Newton-Euler pass otherwise)."""
    from jax.extend.core import Literal

    closed, shape = jax.make_jaxpr(controller, return_shape=True)(design)
    jaxpr = closed.jaxpr
    dep = set(jaxpr.invars)
    for eqn in jaxpr.eqns:  # forward: an equation's outputs depend on the design if any of its inputs does
        if any(not isinstance(v, Literal) and v in dep for v in eqn.invars):
            dep.update(eqn.outvars)
    flags = [0 if not isinstance(v, Literal) and v in dep else None for v in jaxpr.outvars]
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(shape), flags)


def crn_rollouts(plant, task, designs: dict, keys, controller, disturbance, **sim):
    """Every design on every realisation (common random numbers across designs): ``designs`` a dict of
    ``(n_designs, ...)`` arrays, ``controller(design) -> controller`` of one design's dict, ``disturbance(key)`` of
    one of the ``(n_real, 2)`` PRNG ``keys``; ``sim`` are :func:`stjax.simulate_batch`'s keywords. Returns
    ``(metrics, status)`` with a leading ``(n_designs, n_real)``. The controller is batched only in the leaves
    that depend on the design (:func:`design_axes`)."""
    nd = jnp.shape(jax.tree_util.tree_leaves(designs)[0])[0]
    nr = keys.shape[0]
    flat = {k: jnp.repeat(jnp.asarray(v), nr, axis=0) for k, v in designs.items()}
    dist = jax.vmap(disturbance)(jnp.tile(keys, (nd, 1)))
    axes = design_axes(controller, jax.tree_util.tree_map(lambda v: v[0], flat))
    ctrl = jax.vmap(controller, out_axes=axes)(flat)
    sol = simulate_batch(plant, ctrl, task, dist, in_axes=(None, axes, 0, None), **sim)
    shape = lambda x: x.reshape((nd, nr) + x.shape[1:])  # noqa: E731
    return jax.tree_util.tree_map(shape, sol.metrics), shape(sol.status)


# Compiled objectives of the problems whose weights are closed over (exo-istsmc, arm-pdplus), keyed by the
# problem's fields (plant and task by identity: a run keeps one of each), so that the tuner and both baselines
# share one executable per shape; the problem is kept alive with its function (the key holds ids).
def lost_mask(metrics, status):
    """Per realisation: the status is not ok, or max |e| after the transient exceeds ``LOST_THRESHOLD`` on a joint.
    Under a disturbance with an overload window (``window_*`` metrics) only the status: the engines excuse the
    window and its grace there (stjax.metrics), which the error's maximum cannot see."""
    if has_window(metrics):
        return status != Status.OK
    return jnp.any(metrics["max_abs_error_after_transient"] > LOST_THRESHOLD, -1) | (status != Status.OK)


def realisation_terms(metrics, status, w: ObjectiveWeights, *, with_lost=True):
    """``(track, cost)`` per realisation (module docstring). A failed or non-finite realisation (its chattering is
    not a number) gets the clipped maximum tracking term and the cost ``w.fail``, what an infeasible design pays, so
    that a design cannot buy a lower cost by failing (docs/tuning.md, "The engine")."""
    iae = jnp.sum(metrics["iae_integral"], -1)
    chat = jnp.sum(metrics["chattering_index"], -1)
    sat = jnp.sum(metrics["saturation_fraction"], -1)
    # A simulation failure (non-finite state, state bound) vs a loss of tracking (stjax.Status.LOST_TRACKING, or the
    # error above LOST_THRESHOLD after the transient): the latter keeps its metrics and pays the `lost` penalty.
    failed = (status == Status.NONFINITE) | (status == Status.BOUND)
    track = jnp.minimum(iae, w.clip_iae)
    if with_lost:
        track = track + w.lost * lost_mask(metrics, status)
    cost = w.chattering * chat + w.saturation * sat
    bad = failed | ~jnp.isfinite(track) | ~jnp.isfinite(cost)
    return jnp.where(bad, w.clip_iae + w.lost, track), jnp.where(bad, w.fail, cost)


def design_objective(track, cost, w: ObjectiveWeights, axis=-1):
    """``J = log(aggregate(track)) + mean(cost)`` along the realisations' ``axis``."""
    return jnp.log(aggregate(track, w, axis=axis)) + cost.mean(axis)


def objective_from_metrics(metrics, status, w: ObjectiveWeights, *, with_lost=True, aux=False):
    """``(n_designs,)`` objective values from the ``(n_designs, n_real)`` metrics and status of a batch of rollouts
    (any plant: it reads only the shared metrics); with ``aux`` also ``{"saturation", "lost", "iae", "chattering"}``
    per design (batch means: commanded-torque saturation fraction summed over joints, tracking-loss share, IAE,
    chattering index)."""
    track, cost = realisation_terms(metrics, status, w, with_lost=with_lost)
    f = design_objective(track, cost, w)
    if not aux:
        return f
    lost = lost_mask(metrics, status)
    m = metrics
    return f, {"saturation": jnp.sum(m["saturation_fraction"], -1).mean(-1), "lost": lost.mean(-1),
               "iae": jnp.sum(m["iae_integral"], -1).mean(-1), "chattering": jnp.sum(m["chattering_index"], -1).mean(-1)}


def tail_weights(track, w: ObjectiveWeights):
    """The weight of each realisation in :func:`aggregate` (``(B,)``, summing to 1): ``(1 - w_cvar) / B`` plus
    ``w_cvar / k`` on the ``k`` worst."""
    n = track.shape[0]
    k = max(1, int(np.ceil((1 - w.cvar_alpha) * n)))
    tail = track >= jnp.sort(track)[n - k]  # ties at the threshold share the tail's weight
    return (1 - w.cvar) / n + w.cvar * tail / jnp.sum(tail)


def aggregate(losses, w: ObjectiveWeights, axis=-1):
    """``(1 - w.cvar) mean + w.cvar CVaR_alpha`` along ``axis``."""
    n = losses.shape[axis]
    k = max(1, int(np.ceil((1 - w.cvar_alpha) * n)))
    srt = jnp.sort(losses, axis=axis)
    tail = jax.lax.slice_in_dim(srt, n - k, n, axis=axis % losses.ndim).mean(axis)
    return (1 - w.cvar) * losses.mean(axis) + w.cvar * tail
