"""Temporary overloads of a manipulator: a load pulse on one joint, larger than the actuator can hold, on top of a
base disturbance, and the keyed family of them.

A :class:`LoadPulse` is called as ``F(t, q, qd) -> (n_dof,)`` [N m] like every manipulator disturbance (it enters
``M qdd + C qd + G + B qd + F = tau``, so ``F`` is torque the actuator has to supply):

    F(t, q, qd) = base(t, q, qd) + amplitude * p(t),

``amplitude`` ``(n_dof,)`` is zero except on the pulsed joint, and ``p`` is a plateau of height 1 on
``[t_start, t_start + duration]`` whose edges rise and fall over ``ramp`` seconds outside it as half cosines::

    p(t) = r((t - t_start + ramp) / ramp) * r((t_start + duration + ramp - t) / ramp),
    r(x) = 0 (x <= 0), (1 - cos(pi x)) / 2 (0 < x < 1), 1 (x >= 1).

Why ramped edges, not a step: the super-twisting certificates need a bound ``L`` on the rate of the matched
perturbation. A step has an unbounded rate (a Dirac impulse in ``dF/dt``); the half-cosine edge is C^1 and its rate
is at most ``pi |amplitude| / (2 ramp)`` (:attr:`LoadPulse.rate_bound`), so ``L`` stays finite. The edges lie inside
the window :attr:`LoadPulse.window` where the actuator is overloaded anyway, and no law tracks there; the
certificates speak of the convergence after the window, which is governed by the base family's ``L`` (the
super-twisting convergence is global: from whatever state the window leaves, it restarts with the base rate).

The keyed family :func:`random_overload_disturbance` draws the joint, the sign, the excess, the start and the
duration from the key, on top of the arm paper's random-phase disturbance (phase and amplitude per joint, the
paper's frequency and state coupling). The pulse alone exceeds the actuator limit on its plateau,
``|amplitude_j| = tau_max + excess``: the actuator cannot cover it unless the base disturbance (up to 0.8 N m) and
the torque the task itself needs (gravity on the arm's joints 2-4) push back by more than ``excess`` on that joint.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .._types import Float, JointVector, PRNGKeyArray, Scalar
from .arm import random_phase_disturbance
from .base import CosineForm, Disturbance, PulseForm, ZeroForm

__all__ = ["LoadPulse", "random_overload_disturbance", "pulse_profile", "pulse_window", "OVERLOAD_FAMILY"]

# The family's defaults, in words and numbers (written into study reports).
OVERLOAD_FAMILY = {
    "name": "random-phase arm-paper disturbance plus one load pulse beyond the actuator limit",
    "formula": "F = F_base(t, q, qd) + a e_j p(t); |a| = tau_max + excess, sign random, joint uniform",
    "base": "F_base,i = -A_i cos(2 t + 0.5 q_i + 0.2 qd_i + phi_i), A_i ~ U[0, 0.8] N m, phi_i ~ U[0, 2 pi)",
    "joint": "uniform over the joints",
    "excess": [0.05, 0.25],
    "start": [1.0, 2.0],
    "duration": [0.3, 1.0],
    "ramp": 0.02,
}


def _edge(x, cos=jnp.cos):
    """``r(x)``: 0 below 0, half cosine on (0, 1), 1 above (C^1; gradient-safe, the clip keeps cos finite)."""
    return 0.5 * (1.0 - cos(jnp.pi * jnp.clip(x, 0.0, 1.0)))


def pulse_profile(t, t_start, duration, ramp, cos=jnp.cos):
    """``p(t)`` in [0, 1] (module docstring): 1 on the plateau ``[t_start, t_start + duration]``, half-cosine edges
    ``ramp`` long outside it, 0 elsewhere. The one definition: :class:`LoadPulse` and the GPU kernel (with its own
    ``cos``) evaluate it."""
    t_end = t_start + duration
    return _edge((t - t_start + ramp) / ramp, cos) * _edge((t_end + ramp - t) / ramp, cos)


def pulse_window(t_start, duration, ramp):
    """``(begin, end)`` [s] where :func:`pulse_profile` is non-zero: ``(t_start - ramp, t_start + duration + ramp)``.
    The one definition: :attr:`LoadPulse.window` and the GPU kernel (from a :class:`PulseForm`'s fields) use it."""
    return t_start - ramp, t_start + duration + ramp


class LoadPulse(Disturbance):
    """``F = base(t, q, qd) + amplitude * p(t)`` [N m] (module docstring).

    Attributes:
        base: the disturbance underneath (a manipulator :class:`~stjax.Disturbance` with ``bound``).
        amplitude: ``(n_dof,)`` [N m], zero except on the pulsed joint.
        t_start: start of the plateau [s].
        duration: length of the plateau [s] (the pulse is at full height for this long).
        ramp: width of each edge [s], outside the plateau (> 0).
    """

    base: Disturbance
    amplitude: JointVector
    t_start: Scalar
    duration: Scalar
    ramp: Scalar

    def profile(self, t):
        """``p(t)`` in [0, 1]: 1 on the plateau, 0 outside the window."""
        return pulse_profile(t, self.t_start, self.duration, self.ramp)

    def pulse(self, t):
        """The pulse alone, ``amplitude * p(t)`` ``(n_dof,)`` [N m]."""
        return self.amplitude * self.profile(t)

    def __call__(self, t, q, qd):
        return self.base(t, q, qd) + self.pulse(t)

    @property
    def t_end(self):
        """End of the plateau [s] (the falling edge follows, ``ramp`` long)."""
        return self.t_start + self.duration

    @property
    def window(self):
        """``(begin, end)`` [s] where the pulse is non-zero: ``(t_start - ramp, t_start + duration + ramp)``."""
        return pulse_window(self.t_start, self.duration, self.ramp)

    def closed_form(self):
        """A :class:`~stjax.disturbances.base.PulseForm` over the base's closed form, or ``None`` if the base has none
        (or is itself a pulse)."""
        b = self.base.closed_form() if isinstance(self.base, Disturbance) else None
        if not isinstance(b, (ZeroForm, CosineForm)):
            return None
        return PulseForm(b, self.amplitude, self.t_start, self.duration, self.ramp)

    def overload_window(self):
        """The window (:attr:`window`): the engines excuse lost tracking inside it and measure the recovery after
        it (:mod:`stjax.metrics`, ``window_*``)."""
        return self.window

    @property
    def bound(self):
        """``|F_i| <= base.bound_i + |amplitude_i|`` ``(n_dof,)`` [N m]."""
        return self.base.bound + jnp.abs(self.amplitude)

    @property
    def rate_bound(self):
        """The pulse's own ``max_t |d/dt (amplitude p(t))| = pi |amplitude| / (2 ramp)`` ``(n_dof,)`` [N m/s], at
        the middle of each edge (the base disturbance's rate comes on top)."""
        return jnp.pi * jnp.abs(self.amplitude) / (2.0 * self.ramp)


def random_overload_disturbance(
    key: PRNGKeyArray,
    n_dof: int = 4,
    *,
    tau_max: Float = 2.5,
    excess=tuple(OVERLOAD_FAMILY["excess"]),
    start=tuple(OVERLOAD_FAMILY["start"]),
    duration=tuple(OVERLOAD_FAMILY["duration"]),
    ramp: float = OVERLOAD_FAMILY["ramp"],
    base: Callable | None = None,
    dtype=None,
) -> LoadPulse:
    """One member of the overload family (module docstring): a :class:`LoadPulse` on a joint drawn uniformly, with
    a random sign, ``|amplitude| = tau_max + U[excess]`` [N m], the plateau starting at
    ``U[start]`` [s] and lasting ``U[duration]`` [s], edges ``ramp`` [s] wide, on top of ``base(key')`` (default:
    the arm paper's random-phase family, ``A ~ U[0, 0.8]`` N m and ``phi ~ U[0, 2 pi)`` per joint).

    ``jax.vmap(lambda k: random_overload_disturbance(k, tau_max=1.6))(keys)`` is a batch; every draw is a function
    of ``key`` only. ``tau_max``: the actuator limit the pulse must exceed (scalar or ``(n_dof,)`` [N m]).
    """
    for name, (lo, hi) in (("excess", excess), ("start", start), ("duration", duration)):
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
            raise ValueError(f"random_overload_disturbance: `{name}` must be a range (low, high) with "
                             f"0 <= low <= high, got {(lo, hi)!r}.")
    if not ramp > 0:
        raise ValueError(f"random_overload_disturbance: `ramp` must be > 0 s (a step has no rate bound), got "
                         f"{ramp!r}.")
    if float(start[0]) < ramp:
        raise ValueError(f"random_overload_disturbance: the earliest start ({start[0]} s) must leave the rising "
                         f"edge ({ramp} s) after t = 0.")
    dtype = dtype or jnp.zeros(()).dtype
    kb, kj, ks, ke, kt, kd = jax.random.split(key, 6)
    base_d = random_phase_disturbance(kb, n_dof, dtype=dtype) if base is None else base(kb)
    joint = jax.random.randint(kj, (), 0, n_dof)
    sign = jnp.where(jax.random.bernoulli(ks), 1.0, -1.0).astype(dtype)
    lim = jnp.broadcast_to(jnp.asarray(tau_max, dtype), (n_dof,))
    height = lim + jax.random.uniform(ke, (), dtype, excess[0], excess[1])
    amplitude = jnp.where(jnp.arange(n_dof) == joint, sign * height, 0.0).astype(dtype)
    return LoadPulse(base_d, amplitude,
                     jax.random.uniform(kt, (), dtype, start[0], start[1]),
                     jax.random.uniform(kd, (), dtype, duration[0], duration[1]),
                     jnp.asarray(ramp, dtype))
