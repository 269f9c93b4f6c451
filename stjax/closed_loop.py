"""The sampled closed loop's element-wise pieces that every engine shares (floor 3, beside the integrators): the
actuator limit, the zero-order-hold update of a controller's integrator and the per-step status test.

Each takes per-component values in the caller's layout: a realisation's vectors (:func:`stjax.simulate`), one
``(batch,)`` row per component (the CPU fast path), a GPU block's registers (the kernel). The controller's sample
itself is the law's (:class:`stjax.control.arm.ArmLaw`), the plant step the integrator's
(:func:`stjax.integrators.rk4_step`), the metrics :mod:`stjax.metrics`.
"""

from __future__ import annotations

import functools
import operator

import jax
import jax.numpy as jnp

__all__ = ["saturate", "hold_update", "state_status"]


def saturate(tau, tau_max):
    """The applied torque ``clip(tau, -tau_max, tau_max)`` (element-wise)."""
    return jnp.clip(tau, -tau_max, tau_max)


def hold_update(z, h, zdot):
    """The controller state after one sample held for ``h``: ``z + h dz/dt`` (explicit Euler, the standard
    discrete super-twisting; leaf by leaf)."""
    return jax.tree_util.tree_map(lambda a, b: a + h * b, z, zdot)


def state_status(xs, zs, bound, reduce=None):
    """``(finite, inside)`` of a new state: every component of the plant state ``xs`` and the controller state
    ``zs`` finite, every component of ``xs`` within ``bound``. ``xs``, ``zs``: sequences of arrays; element-wise
    over them (one value per realisation), or with ``reduce`` (e.g. ``jnp.all``) applied to each component first
    (a realisation's arrays). ``|v| < inf`` rather than ``isfinite``: the same test, in operations every back end
    lowers (Triton)."""
    red = (lambda a: a) if reduce is None else reduce
    ands = lambda parts: functools.reduce(operator.and_, parts)  # noqa: E731
    finite = ands([red(jnp.abs(a) < jnp.asarray(jnp.inf, jnp.result_type(a))) for a in (*xs, *zs)])
    inside = ands([red(jnp.abs(a) <= bound) for a in xs])
    return finite, inside
