"""Disturbances and uncertainty for rigid manipulators, deterministic and keyed random families.

A disturbance here is a :class:`~stjax.Disturbance` called as ``F(t, q, qd) -> (n_dof,)`` [N m]; it enters the plant
as in the arm paper's eq. (11), ``M qdd + C qd + G + B qd + F = tau``. Random families are *functions of a PRNG key*
returning such a pytree, so a batch of realisations is ``jax.vmap(family)(keys)``. Every family exposes ``bound``,
the sup-norm bound ``|F_i| <= bound_i`` it implies.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._types import ArrayLike, Float, JointVector
from ..papers import ARM_F_AMPLITUDE, ARM_F_OMEGA, ARM_F_Q_GAIN, ARM_F_QD_GAIN
from .base import CosineForm, Disturbance

if TYPE_CHECKING:  # annotation only: disturbances sit beside the plants, not above them
    from ..plants.manipulator import SerialManipulator

__all__ = [
    "CosineStateDisturbance",
    "SumOfSines",
    "SumDisturbance",
    "arm_paper_disturbance",
    "random_cosine_disturbance",
    "random_phase_disturbance",
    "random_sum_of_sines",
    "perturb_arm",
    "sample_initial_state",
]


class CosineStateDisturbance(Disturbance):
    """``F_i = -amplitude_i cos(omega_i t + q_gain_i q_i + qd_gain_i qd_i + phase_i)`` [N m].

    The arm paper's ``F = -0.8 cos(2t + 0.5 q + 0.2 qd)`` (element-wise per joint) is ``amplitude = 0.8, omega = 2,
    q_gain = 0.5, qd_gain = 0.2, phase = 0``. Lipschitz in (t, q, qd) with constants ``amplitude * (omega, q_gain,
    qd_gain)``; ``bound = amplitude``.
    """

    amplitude: JointVector
    omega: JointVector
    q_gain: JointVector
    qd_gain: JointVector
    phase: JointVector

    def __call__(self, t, q, qd):
        return -self.amplitude * jnp.cos(self.omega * t + self.q_gain * q + self.qd_gain * qd + self.phase)

    def closed_form(self) -> CosineForm | None:
        """Its fields as the batch engines' :class:`~stjax.disturbances.base.CosineForm` (``None`` for a subclass
        that redefines ``__call__``)."""
        if type(self).__call__ is not CosineStateDisturbance.__call__:
            return None
        return CosineForm(self.amplitude, self.omega, self.q_gain, self.qd_gain, self.phase)

    @property
    def bound(self):
        return jnp.abs(self.amplitude)


class SumOfSines(Disturbance):
    """``F_i = sum_k amplitude_ik sin(omega_ik t + phase_ik)`` [N m]; arrays of shape ``(n_dof, n_terms)``."""

    amplitude: Float[ArrayLike, "n_dof n_terms"]
    omega: Float[ArrayLike, "n_dof n_terms"]
    phase: Float[ArrayLike, "n_dof n_terms"]

    def __call__(self, t, q, qd):
        return jnp.sum(self.amplitude * jnp.sin(self.omega * t + self.phase), axis=-1)

    @property
    def bound(self):
        return jnp.sum(jnp.abs(self.amplitude), axis=-1)


class SumDisturbance(Disturbance):
    """The sum of several manipulator disturbances (``parts``: a tuple of them); ``bound`` sums theirs."""

    parts: tuple[Disturbance, ...]

    def __call__(self, t, q, qd):
        return sum(p(t, q, qd) for p in self.parts)

    @property
    def bound(self):
        return sum(p.bound for p in self.parts)


def arm_paper_disturbance(n_dof: int = 4) -> CosineStateDisturbance:
    """The arm paper's ``F(t, q, qd) = -0.8 cos(2t + 0.5 q + 0.2 qd)`` N m, per joint."""
    full = lambda v: np.full(n_dof, v, np.float64)  # noqa: E731
    return CosineStateDisturbance(full(0.8), full(2.0), full(0.5), full(0.2), full(0.0))


def _uniform(key, shape, lo_hi, dtype):
    lo, hi = lo_hi
    return jax.random.uniform(key, shape, dtype, lo, hi)


def random_cosine_disturbance(
    key,
    n_dof: int = 4,
    *,
    amplitude=(0.4, 1.2),
    omega=(1.0, 4.0),
    phase=(0.0, 2 * np.pi),
    q_gain=(0.0, 1.0),
    qd_gain=(0.0, 0.4),
    dtype=None,
) -> CosineStateDisturbance:
    """A random member of the arm paper's family: each of amplitude [N m], frequency [rad/s], phase [rad] and
    state couplings drawn uniformly per joint from the given ``(low, high)`` ranges. ``bound = amplitude``."""
    dtype = dtype or jnp.zeros(()).dtype
    ks = jax.random.split(key, 5)
    shape = (n_dof,)
    return CosineStateDisturbance(
        _uniform(ks[0], shape, amplitude, dtype),
        _uniform(ks[1], shape, omega, dtype),
        _uniform(ks[2], shape, q_gain, dtype),
        _uniform(ks[3], shape, qd_gain, dtype),
        _uniform(ks[4], shape, phase, dtype),
    )


def random_sum_of_sines(
    key, n_dof: int = 4, n_terms: int = 3, *, max_amplitude=1.0, omega=(0.5, 10.0), dtype=None
) -> SumOfSines:
    """Random sums of sines whose amplitudes sum to at most ``max_amplitude`` per joint (the declared bound)."""
    dtype = dtype or jnp.zeros(()).dtype
    ks = jax.random.split(key, 3)
    w = jax.random.dirichlet(ks[0], jnp.ones(n_terms, dtype), (n_dof,)).astype(dtype)
    scale = jax.random.uniform(ks[1], (n_dof, 1), dtype, 0.5, 1.0)
    om = _uniform(ks[2], (n_dof, n_terms), omega, dtype)
    ph = _uniform(jax.random.fold_in(ks[2], 1), (n_dof, n_terms), (0.0, 2 * np.pi), dtype)
    return SumOfSines(max_amplitude * scale * w, om, ph)


def perturb_arm(key, arm: SerialManipulator, *, mass_rel=0.1, inertia_rel=0.1, com_rel=0.0, friction_rel=0.0):
    """A 'true' arm whose masses, inertias, centres of mass and friction differ from ``arm`` by independent
    uniform relative errors in ``[-rel, +rel]`` (parameter uncertainty against the controller's nominal model)."""
    ks = jax.random.split(key, 4)
    n = arm.n_dof

    def scale(k, rel, shape):
        return 1.0 + rel * jax.random.uniform(k, shape, minval=-1.0, maxval=1.0)

    mass = jnp.asarray(arm.mass) * scale(ks[0], mass_rel, (n,))
    inertia = jnp.asarray(arm.inertia) * scale(ks[1], inertia_rel, (n, 1, 1))
    com = jnp.asarray(arm.com) * scale(ks[2], com_rel, (n, 1))
    friction = jnp.asarray(arm.friction) * scale(ks[3], friction_rel, (n,))
    return eqx.tree_at(lambda a: (a.mass, a.inertia, a.com, a.friction), arm, (mass, inertia, com, friction))


def sample_initial_state(key, x0, *, q_std=0.0, qd_std=0.0, n_dof=None):
    """``x0`` plus Gaussian spread on the first ``n_dof`` (positions) and next ``n_dof`` (velocities) entries."""
    x0 = jnp.asarray(x0)
    n = x0.shape[0] // 2 if n_dof is None else n_dof
    k1, k2 = jax.random.split(key)
    dq = q_std * jax.random.normal(k1, (n,), x0.dtype)
    dqd = qd_std * jax.random.normal(k2, (n,), x0.dtype)
    return x0.at[:n].add(dq).at[n : 2 * n].add(dqd)


def random_phase_disturbance(key, n_dof: int = 4, *, max_amplitude=ARM_F_AMPLITUDE, omega=ARM_F_OMEGA,
                             q_gain=ARM_F_Q_GAIN, qd_gain=ARM_F_QD_GAIN, dtype=None):
    """One member of the random-phase family (:mod:`stjax.tune.family`): ``phi ~ U[0, 2 pi)``,
    ``A ~ U[0, max_amplitude]`` per joint, the paper's frequency 2 rad/s and couplings 0.5, 0.2.

    ``jax.vmap(random_phase_disturbance)(keys)`` is a batch; the result is a :class:`stjax.CosineStateDisturbance`.
    """
    if not np.all(np.asarray(max_amplitude) >= 0):
        raise ValueError(f"random_phase_disturbance: `max_amplitude` must be >= 0, got {max_amplitude}.")
    return random_cosine_disturbance(
        key, n_dof, amplitude=(0.0, max_amplitude), omega=(omega, omega), phase=(0.0, 2 * np.pi),
        q_gain=(q_gain, q_gain), qd_gain=(qd_gain, qd_gain), dtype=dtype,
    )
