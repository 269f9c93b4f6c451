"""Tuning the arm paper's PD+ controller: the parameterisation, from which the preset
``arm-pdplus`` (:mod:`stjax.tune.pdplus_run`) makes its tuning problem (continuous-time rollouts).

The controller (Ibarra et al. 2022, eq. 5; Paden & Panja 1988; :func:`stjax.arm_pd_plus`): ``tau = kp e + kv e' +
M(q) q_ref'' + C(q, qd) qd_ref + G(q) + B qd_ref``, the paper's gains ``kp = wn^2``, ``kv = 2 zeta wn`` with
``zeta = 0.7``, ``wn = [5.2, 4.8, 4.0, 3.5]``.

Parameterisation (:func:`pdplus_from_raw`, :func:`pdplus_to_raw`): one raw vector of 8 reals ``[a (4), b (4)]``,
every value of which is an admissible design, per joint:

* ``wn = WN_RANGE[0] (WN_RANGE[1] / WN_RANGE[0])^sigmoid(a)``: log-space and bounded, ``wn`` in (0.5, 20) rad/s;
* ``zeta = z_lo (z_hi / z_lo)^sigmoid(b)`` in ``(z_lo, z_hi)``, ``z_lo = 0.2``, ``z_hi = min(2, KV_MAX / (2 wn))``:
  the damping is also capped so that ``kv = 2 zeta wn < KV_MAX`` (see below); ``wn < KV_MAX / (2 z_lo)`` keeps the
  range non-empty;
* ``kp = wn^2 > 0``, ``kv = 2 zeta wn > 0`` (positivity by construction).

Why ``KV_MAX``: PD+ is simulated in continuous time (the controller evaluated at every RK4 stage) with explicit RK4
at ``dt = 2.5e-4 s``, the setting of ``stjax demo``'s arm stage; sampled at 1 ms the paper's PD+ is unstable
(:func:`stjax.sampled_pd_check`: ``kv Ts / m = 13.5`` on joint 1). The loop's fastest mode is ``kv / m`` (``m`` the
smallest eigenvalue of ``M(q)``), and RK4 is stable for ``dt kv / m < 2.785``: ``KV_MAX = 0.8 x 2.785 m0 / dt``
with ``m0`` at the task's start (what :meth:`stjax.control.arm.PDPlus.validate` checks), computed by
:func:`kv_max`. A design the integrator cannot resolve is thus never proposed; a design that still diverges along
the task ends with a non-finite status, which the objective counts as lost.

The objective is the arm's (:mod:`stjax.tune.objective`) on the random-phase family
(:func:`stjax.tune.family.random_phase_disturbance`) at the actuator limit: the log of 0.5 mean + 0.5 CVaR_0.9 of
the per-realisation IAE (clipped, plus the tracking-loss penalty), plus the chattering and saturation weights.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import RK4_REAL_STABILITY
from ..plants.manipulator import mass_matrix
from ..papers import ARM_PD_WN, ARM_PD_ZETA

__all__ = ["WN_RANGE", "ZETA_RANGE", "PAPER_WN", "PAPER_ZETA", "DT_PD", "kv_max", "pdplus_from_raw",
           "pdplus_to_raw"]

WN_RANGE = (0.5, 20.0)  # [rad/s]
ZETA_RANGE = (0.2, 2.0)  # [-]
PAPER_WN = ARM_PD_WN  # stjax.papers
PAPER_ZETA = ARM_PD_ZETA
DT_PD = 2.5e-4  # [s] RK4 step of the continuous PD+ loop (stjax demo's arm stage)
KV_SAFETY = 0.8


@functools.lru_cache(maxsize=8)
def kv_max(dt: float = DT_PD) -> float:
    """``KV_MAX`` [N m s/rad] at the step ``dt`` (module docstring): ``0.8 x 2.785 m0 / dt``, ``m0`` the smallest
    eigenvalue of the arm's ``M(q)`` at the paper task's start."""
    from ..plants.arm import anthropomorphic_arm
    from ..tasks import arm_paper_task, time_derivatives

    arm = anthropomorphic_arm()
    q0 = np.asarray(time_derivatives(arm_paper_task(arm), 0.0, 0)[0])
    m0 = float(np.linalg.eigvalsh(np.asarray(mass_matrix(arm, q0)))[0])
    return KV_SAFETY * RK4_REAL_STABILITY * m0 / float(dt)


def _zeta_hi(wn, kvm):
    return jnp.minimum(ZETA_RANGE[1], kvm / (2.0 * wn))


def pdplus_from_raw(raw, kvm: float) -> dict:
    """``{"wn", "zeta", "kp", "kv"}`` (each ``(4,)``) from the raw vector ``(8,)`` for the cap ``kvm`` on ``kv``
    (:func:`kv_max`). Differentiable, jit/vmap-able."""
    raw = jnp.asarray(raw)
    lo, hi = WN_RANGE
    wn = lo * (hi / lo) ** jax.nn.sigmoid(raw[:4])
    zlo = ZETA_RANGE[0]
    zeta = zlo * (_zeta_hi(wn, kvm) / zlo) ** jax.nn.sigmoid(raw[4:])
    return {"wn": wn, "zeta": zeta, "kp": wn**2, "kv": 2.0 * zeta * wn}


def pdplus_to_raw(wn, zeta, kvm: float):
    """The raw vector ``(8,)`` of a design (inverse of :func:`pdplus_from_raw`): ``wn`` in ``WN_RANGE``, ``zeta``
    in ``(0.2, min(2, kvm / (2 wn)))``, scalars or ``(4,)``. Raises ``ValueError`` naming the value where no raw
    vector maps (NumPy, float64)."""
    wn, zeta = (np.broadcast_to(np.asarray(v, np.float64), (4,)) for v in (wn, zeta))
    lo, hi = WN_RANGE
    if not np.all((wn > lo) & (wn < hi)):
        raise ValueError(f"pdplus_to_raw: `wn` must lie in {WN_RANGE} rad/s, got {wn.tolist()}.")
    zhi = np.minimum(ZETA_RANGE[1], kvm / (2.0 * wn))
    if not np.all((zeta > ZETA_RANGE[0]) & (zeta < zhi)):
        raise ValueError(f"pdplus_to_raw: `zeta` must lie in ({ZETA_RANGE[0]}, min({ZETA_RANGE[1]}, kv_max / "
                         f"(2 wn))) = {[(ZETA_RANGE[0], float(z)) for z in zhi]}, got {zeta.tolist()} (kv_max = "
                         f"{kvm:.4g} N m s/rad: the RK4-stable velocity gain).")
    u = np.concatenate([np.log(wn / lo) / np.log(hi / lo), np.log(zeta / ZETA_RANGE[0]) / np.log(zhi / ZETA_RANGE[0])])
    return jnp.asarray(np.log(u) - np.log1p(-u))
