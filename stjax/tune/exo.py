"""Tuning the exoskeleton's ISTSMC controller: the certified parameterisation, the training family (the
exoskeleton paper's case 4 with its case-2 actuator fault, randomised) and the problem the tuning loop runs.

The controller (Zhang, Zhang & Sun, Actuators 12(1):32, 2023, eqs. 6-9; :func:`stjax.exo_super_twisting`), per
joint ``j``: the surface ``s = c1 e + c2 e' + c3 e'' + e'''`` and the reaching law ``u = -k1 sig(s, 1 + lam) + z``,
``z' = -k2 sig(s, 1 + 2 lam)`` (``lam`` the paper's reaching-law exponent, not the arm paper's surface slope).

Parameterisation (:func:`exo_istsmc_from_raw`, :func:`exo_istsmc_to_raw`): one raw vector of 12 reals,
``[rho (3 x 2, row-major), a (2), b (2), d (2)]``, every value of which is an admissible design:

* surface poles ``p_ij = -(POLE_FLOOR + exp(rho_ij))`` (three negative real poles per joint, log-space
  magnitudes: a unit step in ``rho`` scales a pole by ``e`` whatever its size), and the coefficients from them by
  :func:`stjax.hurwitz_coefficients_from_raw` at ``softplus^-1(|p|)`` (its poles are ``-softplus(raw)``):
  ``p^3 + c3 p^2 + c2 p + c1 = prod_i (p - p_i)`` is Hurwitz by construction;
* ``k1 = exp(a)``, ``k2 = exp(b)`` (positive; log space: gains worth trying span decades);
* ``lam = -(f + (1 - 2 f) sigmoid(d)) / 2`` in ``(-1/2, 0)`` (:func:`stjax.tune.params.exponent_in_range`,
  ``f = 1e-3``): ISTSMC, never the classic STSMC endpoint ``-1/2`` nor ``0``.

Training family (:class:`ExoFaultFamily`): the case-4 sine task from rest at the static equilibrium, with, per
realisation, the case-2 fault -- the torque output of joint 2 multiplied by a gain ``g ~ U[1, 1.5]`` (case 2:
``g = 1.5``; ``g = 1`` is the healthy case 4) from an onset ``t_f ~ U[onset]`` rounded to the controller period --
and smooth additive torques on the link and motor sides (:meth:`stjax.SumOfSinesExoDisturbance.sample`; the
paper's Assumption 1 names bounded smooth disturbances but no size, so the bounds are our choice: the CLI's
default ``|w1| <= 0.01``, ``|w2| <= 0.1`` N m. The link-side ``w1`` is unmatched and the surface sees only the
nominal model, so it leaves a tracking bias of about ``c3 M^-1 w1 / c1``; docs/tuning.md has the measured
effect of 0.1 N m). The objective is the arm's (:mod:`stjax.tune.objective`): the log of 0.5 mean + 0.5
CVaR_0.9 of the per-realisation IAE (clipped, plus the tracking-loss penalty), plus the chattering weight.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..control.exo_surface import exo_super_twisting, hurwitz_coefficients_from_raw
from ..disturbances import ActuatorGainFault, CombinedExoDisturbance, SumOfSinesExoDisturbance
from .params import REGION_FLOOR, _exp, exponent_in_range, softplus_inv

__all__ = ["POLE_FLOOR", "N_RAW", "exo_istsmc_from_raw", "exo_istsmc_to_raw", "ExoFaultFamily",
           "exo_family_fn", "exo_controller"]

POLE_FLOOR = 0.01  # [1/s] the slowest surface pole magnitude the parameterisation reaches
N_RAW = 12  # 3 x 2 pole magnitudes, k1 (2), k2 (2), lam (2)


def exo_istsmc_from_raw(raw) -> dict:
    """``{"poles" (3, 2), "c" (3, 2), "k1" (2,), "k2" (2,), "lam" (2,)}`` from the raw vector ``(12,)`` (module
    docstring); ``c[:, j] = (c1, c2, c3)`` of joint ``j`` [1/s^3, 1/s^2, 1/s]. Differentiable, jit/vmap-able."""
    raw = jnp.asarray(raw)
    mag = POLE_FLOOR + _exp(raw[:6].reshape(3, 2))
    return {"poles": -mag, "c": hurwitz_coefficients_from_raw(softplus_inv(mag)), "k1": _exp(raw[6:8]),
            "k2": _exp(raw[8:10]), "lam": exponent_in_range(raw[10:12])}


def exo_istsmc_to_raw(poles, k1, k2, lam):
    """The raw vector ``(12,)`` of a design (inverse of :func:`exo_istsmc_from_raw`): ``poles`` ``(3,)`` (every
    joint) or ``(3, 2)``, below ``-POLE_FLOOR``; ``k1, k2 > 0`` and ``lam`` in ``(-1/2, 0)``, scalars or ``(2,)``.
    Raises ``ValueError`` naming the value where no raw vector maps (NumPy, float64)."""
    p = np.asarray(poles, np.float64)
    if p.shape == (3,):
        p = np.repeat(p[:, None], 2, axis=1)
    if p.shape != (3, 2):
        raise ValueError(f"exo_istsmc_to_raw: `poles` must have shape (3,) or (3, 2), got {p.shape}.")
    if np.any(-p <= POLE_FLOOR):
        raise ValueError(f"exo_istsmc_to_raw: every pole must be real and below -{POLE_FLOOR} (1/s), got "
                         f"{p.tolist()}.")
    k1, k2, lam = (np.broadcast_to(np.asarray(v, np.float64), (2,)) for v in (k1, k2, lam))
    for name, v in (("k1", k1), ("k2", k2)):
        if np.any(v <= 0) or not np.all(np.isfinite(v)):
            raise ValueError(f"exo_istsmc_to_raw: `{name}` must be positive and finite, got {v.tolist()}.")
    u = (-2.0 * lam - REGION_FLOOR) / (1.0 - 2.0 * REGION_FLOOR)  # sigmoid(d)
    if np.any(u <= 0) or np.any(u >= 1):
        raise ValueError(f"exo_istsmc_to_raw: `lam` must lie in (-1/2, 0) (ISTSMC; inside by {REGION_FLOOR / 2:g}), "
                         f"got {lam.tolist()}.")
    return jnp.asarray(np.concatenate([np.log(-p - POLE_FLOOR).reshape(-1), np.log(k1), np.log(k2),
                                       np.log(u) - np.log1p(-u)]))


class ExoFaultFamily(NamedTuple):
    """The randomised case 4 + case-2 fault (module docstring). Hashable: one disturbance function per family
    (:func:`exo_family_fn`), so every held-out run in a process reuses one compiled chunk.

    Attributes:
        onset: fault onset range [s] (rounded to ``onset_grid``).
        fault_gain: range of the faulty joint's actuator gain [-] (case 2: 1.5).
        sines_amplitude: bounds on ``|w1|`` (link side) and ``|w2|`` (motor side) [N m].
        sines_terms: sines per channel and joint.
        sines_omega: their frequency range [rad/s].
        onset_grid: [s], the controller period (a fault between samples would switch inside an RK4 step).
        joint: the faulty joint (1: the paper's joint 2).
    """

    onset: tuple = (1.5, 2.5)
    fault_gain: tuple = (1.0, 1.5)
    sines_amplitude: tuple = (0.01, 0.1)
    sines_terms: int = 3
    sines_omega: tuple = (0.5, 5.0)
    onset_grid: float = 0.01
    joint: int = 1

    def sample(self, key) -> CombinedExoDisturbance:
        kg, kt, ks = jax.random.split(key, 3)
        dtype = jnp.result_type(float)
        g = jax.random.uniform(kg, (), dtype, self.fault_gain[0], self.fault_gain[1])
        t = jax.random.uniform(kt, (), dtype, self.onset[0], self.onset[1])
        t = jnp.round(t / self.onset_grid) * self.onset_grid
        sines = SumOfSinesExoDisturbance.sample(ks, self.sines_terms, self.sines_amplitude, self.sines_omega)
        return CombinedExoDisturbance((ActuatorGainFault(joint=self.joint, gain=g, t_start=t), sines))

    def describe(self) -> dict:
        return {"name": "randomised exoskeleton case 4 + case-2 actuator fault",
                "task": "qr1 = -15 sin(0.5 t) deg, qr2 = 20 sin(0.5 t) deg (case 4), from rest at the static "
                        "equilibrium at q = 0",
                "fault": f"actuator gain of joint {self.joint + 1} x g from t_f (case 2: g = 1.5, t_f = 5.9 s)",
                "fault_gain": list(self.fault_gain), "onset_s": list(self.onset), "onset_grid_s": self.onset_grid,
                "sines": "w1 (link side), w2 (motor side): sums of sines, per term amplitude U(0, bound / terms), "
                         "frequency U(omega), phase U(0, 2 pi)",
                "sines_bound_Nm": list(self.sines_amplitude), "sines_terms": self.sines_terms,
                "sines_omega": list(self.sines_omega)}


@functools.lru_cache(maxsize=32)
def exo_family_fn(family: ExoFaultFamily):
    """``key -> disturbance`` of ``family``, one function object per family (the Monte Carlo compile cache is keyed
    by the function)."""
    return lambda k: family.sample(k)


def exo_controller(params, design, smooth_width=0.0):
    """:func:`stjax.exo_super_twisting` of a design dict (``c``, ``k1``, ``k2``, ``lam``; ``poles`` ignored): the
    Hurwitz check runs on concrete coefficients, traced ones come from the parameterisation."""
    return exo_super_twisting(params, c=design["c"], k1=design["k1"], k2=design["k2"], lam=design["lam"],
                              smooth_width=smooth_width)
