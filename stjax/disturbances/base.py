"""The disturbance protocol shared by every plant, and the zero disturbance.

A disturbance is an :class:`equinox.Module` (a pytree: its array fields are traced parameters, so a batch of
realisations is ``jax.vmap`` over them and new values do not recompile) that the plant's ``dynamics`` calls once per
evaluation of the vector field. Its call signature is the plant's:

* rigid manipulators (:class:`~stjax.ManipulatorPlant`, :class:`~stjax.MJXManipulatorPlant`):
  ``F = d(t, q, qd)``, ``(n_dof,)`` [N m], entering ``M qdd + C qd + G + B qd + F = tau`` (Ibarra et al. 2022,
  eq. 11); ``t`` [s], ``q`` [rad] and ``qd`` [rad/s] are ``(n_dof,)``;
* the flexible-joint exoskeleton (:class:`~stjax.ExoskeletonPlant`): ``d(t, x) -> ExoDisturbanceTerms(w1, w2,
  actuator_gain)``, each ``(2,)``, with ``x = (q, qd, theta, thetad)`` ``(8,)`` (see :mod:`stjax.disturbances.exo`).

Families that bound themselves expose ``bound`` (the sup-norm of what they return). Random families are functions of
a PRNG key returning a disturbance. :class:`NoDisturbance` is the zero disturbance of *every* plant; ``None`` passed
to :func:`stjax.simulate` means it.

What the batch engines ask of a manipulator disturbance is ``closed_form()``: one of the per-joint closed forms they
evaluate element-wise (:class:`ZeroForm`, :class:`CosineForm`, and :class:`PulseForm` on the GPU kernel), or
``None`` (the default): then the CPU fast path
calls the disturbance itself under ``vmap`` and the GPU kernel refuses it with the reason. A disturbance of any
class that returns a form runs on both; a subclass that redefines ``__call__`` states its own form (the defaults of
:class:`NoDisturbance` and :class:`~stjax.CosineStateDisturbance` return ``None`` for such a subclass).

A disturbance may also state an *overload window*, ``overload_window() -> (begin, end)`` [s] (default ``None``): a
time span in which it is allowed to exceed what the actuator can supply (:class:`~stjax.LoadPulse`). The engines then
excuse lost tracking from ``begin`` to ``end + window_grace_s`` and add the window metrics of
:mod:`stjax.metrics` (peak error after the window, recovery time, IAE from the window on).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import equinox as eqx
import jax.numpy as jnp

from .._types import Array, Float

__all__ = ["Disturbance", "ExoDisturbanceTerms", "NoDisturbance", "ZeroForm", "CosineForm", "PulseForm"]


class ZeroForm(NamedTuple):
    """The closed form ``F = 0`` (what :meth:`NoDisturbance.closed_form` returns)."""


class CosineForm(NamedTuple):
    """The closed form ``F_i = -amplitude_i cos(omega_i t + q_gain_i q_i + qd_gain_i qd_i + phase_i)`` [N m] (the
    arm paper's family, :class:`~stjax.CosineStateDisturbance`). Each field is a scalar (shared by a batch) or
    ``(n_dof,)`` (with a leading batch axis where the disturbance is batched): amplitude [N m], omega [rad/s], q_gain
    [1], qd_gain [s], phase [rad]. The batch engines evaluate it per joint in this expression's order."""

    amplitude: Any
    omega: Any
    q_gain: Any
    qd_gain: Any
    phase: Any


class PulseForm(NamedTuple):
    """The closed form ``F_i = base_i + amplitude_i p(t)`` [N m] of a load pulse (:class:`~stjax.LoadPulse`):
    ``base`` a :class:`ZeroForm` or :class:`CosineForm`, ``p`` :func:`stjax.disturbances.pulse.pulse_profile` of
    ``t_start``, ``duration`` and ``ramp`` [s]; ``amplitude`` ``(n_dof,)`` [N m] (a leading batch axis where the
    disturbance is batched, as every field). Its overload window is ``(t_start - ramp, t_start + duration + ramp)``.
    The GPU kernel evaluates it, and computes the window metrics from its fields."""

    base: Any
    amplitude: Any
    t_start: Any
    duration: Any
    ramp: Any


class Disturbance(eqx.Module):
    """Base class of every disturbance: ``__call__`` with the plant's signature (see the module docstring)."""

    def __call__(self, t, *state):
        raise NotImplementedError

    def closed_form(self) -> ZeroForm | CosineForm | PulseForm | None:
        """This disturbance as one of the closed forms the batch engines evaluate per joint, from its fields (also
        on a batched disturbance, outside ``vmap``: return fields or element-wise expressions of them); ``None``:
        none (module docstring)."""
        return None

    def overload_window(self):
        """``(begin, end)`` [s] in which this disturbance may exceed the actuator (scalars, or ``(batch,)`` on a
        batched disturbance); ``None`` (the default): none (module docstring)."""
        return None


class ExoDisturbanceTerms(NamedTuple):
    """What an exoskeleton disturbance returns (a tuple: ``w1, w2, gain = d(t, x)`` unpacks it).

    Attributes:
        w1: link-side torque ``(2,)`` [N m], ``M qdd + C qd + G = K (theta - q) + w1``.
        w2: motor-side torque ``(2,)`` [N m], ``J thetadd + B thetad + K (theta - q) = actuator_gain tau + w2``.
        actuator_gain: multiplies the commanded torque ``(2,)`` [-] (1 when healthy).
    """

    w1: Float[Array, "2"]
    w2: Float[Array, "2"]
    actuator_gain: Float[Array, "2"]


class NoDisturbance(Disturbance):
    """No disturbance, for every plant: ``F = 0`` when called as ``d(t, q, qd)`` (manipulators), and ``w1 = w2 = 0``
    with unit actuator gain when called as ``d(t, x)`` (the exoskeleton)."""

    def __call__(self, t, q, qd=None):
        if qd is None:  # the exoskeleton's d(t, x)
            z = jnp.zeros((2,), jnp.asarray(q).dtype)
            return ExoDisturbanceTerms(z, z, jnp.ones_like(z))
        return jnp.zeros_like(qd)

    def closed_form(self) -> ZeroForm | None:
        return ZeroForm() if type(self).__call__ is NoDisturbance.__call__ else None
