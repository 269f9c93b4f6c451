"""The batch engines' problem and options: one typed problem (what is simulated) and one typed, frozen options
object per engine (how). Everything static is decided on the host once, before tracing."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import concrete
from ..disturbances import NoDisturbance

__all__ = ["Problem", "make_problem", "Exponent", "exponent_form", "GenericOptions", "FastOptions",
           "KernelOptions"]


class Exponent(enum.Enum):
    """How the batch engines evaluate the super-twisting powers (:func:`stjax._math.st_powers`)."""

    CLASSIC = "classic"  # the exponent is -1/2 (known on the host): sqrt and sign only, no pow compiled
    POW = "pow"  # any exponent: pow
    RUNTIME = "runtime"  # a traced exponent: one uniform run-time branch between the two per step


def _exponent(law):
    """The super-twisting powers' exponent of a controller (its :class:`~stjax.control.arm.ArmLaw`'s ``lam``) or of
    anything with a ``lam`` (a reaching law); -1/2 for a law that fixes it (``lam=None``)."""
    if not hasattr(law, "lam"):
        from ..control.arm import arm_law

        found, why = arm_law(law)
        if found is None:
            raise ValueError(f"the exponent's form: {why}.")
        law = found
    return -0.5 if law.lam is None else law.lam


def exponent_form(law, classic=None, runtime=True) -> Exponent:
    """The exponent's form from the exponent ``lam`` of ``law`` (a controller, its :class:`~stjax.control.arm.ArmLaw`
    or a reaching law): ``classic=None`` from its value (``RUNTIME`` if it is traced and ``runtime``, else
    ``POW``); ``True`` vouches for -1/2 (a ``ValueError`` if it is concretely not); ``False``: ``POW``."""
    lam = concrete(_exponent(law))
    known = None if lam is None else bool(np.all(lam == -0.5))
    if classic is None:
        if known is None:
            return Exponent.RUNTIME if runtime else Exponent.POW
        return Exponent.CLASSIC if known else Exponent.POW
    if classic and known is False:
        raise ValueError("classic=True but the reaching law's exponent `lam` is not -1/2 for every joint; pass "
                         "classic=None (decide from `lam`) or False.")
    return Exponent.CLASSIC if classic else Exponent.POW


@dataclasses.dataclass(frozen=True)
class GenericOptions:
    """The general engine (``vmap`` of :func:`stjax.simulate`) has no options of its own."""


@dataclasses.dataclass(frozen=True)
class FastOptions:
    """The CPU fast path's options.

    Attributes:
        remat: ``r``: the time loop is a scan over blocks of ``r`` steps under ``jax.checkpoint`` (reverse-mode
            memory ~ steps / r + r).
        unroll: ``unroll`` of the inner scan.
        stage_loop: the four RK4 stages as a loop over :data:`stjax.integrators.RK4_TABLEAU` (one copy of the
            dynamics in the program; compiles ~2x faster, as fast on CPU).
        materialize: cut XLA's fusion at the stages of the recursion (see ``_rigid_body._materialize``).
        sincos: ``"poly"`` (:func:`stjax.engines.poly_sincos`, vectorised, ~2 ulp) or ``"lib"``.
        special_disturbance: a disturbance that states the cosine form (:meth:`stjax.Disturbance.closed_form`:
            :class:`stjax.CosineStateDisturbance`) by the form's expression over batch-minor arrays (the class's
            expression and order) instead of by ``vmap`` of its call.
        exponent: the powers' form (:class:`Exponent`); ``None``: from ``lam`` when the engine runs.
        fold: the arms' exact zeros and ones folded in: ``True`` (from the concrete values at the call), ``False``
            or a :func:`stjax.engines.fold_spec` computed beforehand (what :func:`stjax.monte_carlo` passes).
    """

    remat: int | None = None
    unroll: int = 1
    stage_loop: bool = True
    materialize: bool = True
    sincos: str = "poly"
    special_disturbance: bool = True
    exponent: Exponent | None = None
    fold: Any = True


@dataclasses.dataclass(frozen=True)
class KernelOptions:
    """The GPU kernel's options.

    Attributes:
        block: realisations per kernel program (a power of two); num_warps: GPU warps per program.
        interpret: run the kernel in Pallas's interpreter (any back end; for tests).
        sincos: ``"poly"`` (one shared reduction per angle) or ``"lib"``.
        exponent, fold: as :class:`FastOptions`.
        rsqrt: the Cholesky solve's inverse pivots by ``rsqrt`` instead of ``1 / sqrt`` (one operation, not two;
            measured faster, docs/performance.md).
        same_arm: the plant's arm is the controller's model in every parameter (shared): with one plant step per
            sample and RK4, the first RK4 stage's mass matrix, bias and kinematics also give the equivalent
            control (``M v + bias``) and the tool position. ``None``: from the concrete values; ``True`` vouched
            for (a ``ValueError`` if concretely different); ``False``: off.
    """

    block: int = 128
    num_warps: int = 4
    interpret: bool = False
    sincos: str = "poly"
    exponent: Exponent | None = None
    fold: Any = True
    rsqrt: bool = True
    same_arm: bool | None = None


class Problem(eqx.Module):
    """A batch of closed loops: what every engine's ``supported`` and ``run`` take.

    ``plant``, ``controller``, ``disturbance`` and ``x0`` carry a leading batch axis where their entry of
    ``in_axes`` is 0 (``x0=None``: on the reference, moving with it); ``config`` is :func:`stjax.simulate`'s
    validated static configuration; ``noise_std`` and ``key`` are the general engine's (measurement noise);
    ``check``: every engine calls the controller's ``validate`` (``False``: none does)."""

    plant: Any
    controller: Any
    task: Any
    disturbance: Any
    x0: Any
    noise_std: Any = None
    key: Any = None
    in_axes: tuple = eqx.field(static=True, default=(None, None, 0, None))
    config: Any = eqx.field(static=True, default=None)
    batch_size: int | None = eqx.field(static=True, default=None)
    dtype: Any = eqx.field(static=True, default=None)
    check: bool = eqx.field(static=True, default=True)


def _is_none(v):
    return v is None


def _axis_leaves(ax):
    return jax.tree_util.tree_leaves(ax, is_leaf=_is_none)


def _batched(ax) -> bool:
    """Whether an axis entry (0, None, or a pytree of them) batches anything."""
    return any(a == 0 for a in _axis_leaves(ax))


class LawAxes(NamedTuple):
    """Which parts of an arm law (:class:`stjax.control.arm.ArmLaw`) carry the batch axis: the nominal model and
    each gain (``True``: a leading batch axis)."""

    nominal: bool
    gains: dict


def law_axes(controller, axis) -> LawAxes:
    """The batched parts of ``controller``'s arm law for its entry ``axis`` of ``in_axes``: 0 or None (the whole
    controller), or a pytree of 0/None shaped like the controller (as :func:`jax.vmap` takes; a sweep of gains
    over one shared model, say): the law the controller states is then read off the axes themselves."""
    from ..control.arm import arm_law

    law, why = arm_law(controller)
    if law is None:
        raise ValueError(f"stjax.engines: {why}.")
    if axis is None or axis == 0:
        return LawAxes(axis == 0, {k: axis == 0 for k in law.gains})
    ax, _ = arm_law(axis)
    return LawAxes(_batched(ax.nominal), {k: _batched(ax.gains.get(k)) for k in law.gains})


def _batched_leaves(tree, ax):
    if ax is None or ax == 0:
        return jax.tree_util.tree_leaves(tree) if ax == 0 else []
    picked = jax.tree_util.tree_map(lambda a, sub: sub if a == 0 else None, ax, tree, is_leaf=_is_none)
    return jax.tree_util.tree_leaves(picked)


def make_problem(plant, controller, task, disturbance=None, *, x0=None, in_axes=(None, None, 0, None),
                 batch_size=None, noise_std=None, key=None, check=True, **sim_options) -> Problem:
    """Validate and assemble a :class:`Problem`; ``sim_options`` are :func:`stjax.simulate`'s static options
    (``horizon`` and ``dt`` required)."""
    from ..simulate import sim_config

    in_axes = tuple(in_axes)
    if len(in_axes) != 4 or any(a not in (0, None) for i, a in enumerate(in_axes) if i != 1) or any(
            a not in (0, None) for a in _axis_leaves(in_axes[1])):
        raise ValueError(f"simulate_batch: `in_axes` must be 4 entries of 0 or None (the controller's may be a "
                         f"pytree of 0 and None shaped like it, as jax.vmap takes), got {in_axes!r}.")
    cfg = sim_config(noisy=noise_std is not None, **sim_options)
    disturbance = NoDisturbance() if disturbance is None else disturbance
    dtype = jnp.asarray(x0).dtype if x0 is not None else jnp.zeros(()).dtype
    B = batch_size
    for tree, ax in zip((plant, controller, disturbance, x0), in_axes):
        leaves = [a for a in _batched_leaves(tree, ax) if eqx.is_array_like(a) and np.ndim(a) > 0]
        if leaves:
            B = int(np.shape(leaves[0])[0])
            break
    return Problem(plant, controller, task, disturbance, x0, noise_std, key, in_axes, cfg,
                   None if B is None else int(B), jnp.dtype(dtype), bool(check))
