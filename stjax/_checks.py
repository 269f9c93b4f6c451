"""Low-level checks with no dependency above NumPy: construction-time validation of gains and the linear stability
tests the controllers run when they are built (Routh–Hurwitz, sampled-data PD loops, explicit RK4's real-axis limit).

The controllers import these directly so that the import arrows point down (control -> _checks); the stability
package (:mod:`stjax.stability`) re-exports the public ones. Everything here is NumPy on concrete values; traced
values pass through :func:`concrete` unchecked.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = [
    "concrete",
    "check_gain",
    "hurwitz_poles_to_coefficients",
    "hurwitz_check",
    "discrete_loop_spectral_radius",
    "SampledLoopReport",
    "sampled_pd_check",
    "RK4_REAL_STABILITY",
    "rk4_stability_check",
]


def concrete(x):
    """``x`` as a NumPy array, or ``None`` if it is a tracer (inside jit/vmap/grad nothing can be checked)."""
    try:
        return np.asarray(x)
    except Exception:
        return None


def check_gain(where: str, name: str, value, *, nonnegative: bool = False, n_dof: int | None = None,
               why: str = "") -> None:
    """Raise ``ValueError`` unless ``value`` is finite and positive (or non-negative), and, with ``n_dof``, a scalar
    or a ``(n_dof,)`` vector."""
    v = concrete(value)
    if v is None:
        return
    bad_sign = np.any(v < 0) if nonnegative else np.any(v <= 0)
    if bad_sign or not np.all(np.isfinite(v)):
        raise ValueError(f"{where}: `{name}` must be {'non-negative' if nonnegative else 'positive'} and "
                         f"finite{why}, got {v.tolist()}.")
    if n_dof is not None and (v.ndim > 1 or (v.ndim == 1 and v.shape[0] != n_dof)):
        raise ValueError(f"{where}: `{name}` must be a scalar or have shape ({n_dof},), got shape {v.shape}.")


def hurwitz_poles_to_coefficients(poles):
    """Coefficients ``(c1, c2, c3)`` of ``p^3 + c3 p^2 + c2 p + c1 = prod (p - pole)`` for negative real poles.

    ``hurwitz_poles_to_coefficients([-5, -5, -5]) == (125, 75, 15)`` (a triple pole at -5).
    """
    poles = np.asarray(poles, dtype=float)
    if poles.shape != (3,) or np.any(poles >= 0):
        raise ValueError(f"hurwitz_poles_to_coefficients: need 3 negative real poles, got {poles.tolist()}.")
    c = np.poly(poles)  # [1, c3, c2, c1]
    return float(c[3]), float(c[2]), float(c[1])


def hurwitz_check(c) -> None:
    """Raise ``ValueError`` unless ``p^3 + c3 p^2 + c2 p + c1`` is Hurwitz (all roots in the open left half-plane).

    ``c = (c1, c2, c3)`` are the coefficients of the exoskeleton paper's surface ``s = c1 e + c2 e' + c3 e'' + e'''``
    (Zhang, Zhang & Sun 2023, eq. 6), on which the error obeys ``e''' + c3 e'' + c2 e' + c1 e = 0``. By Routh–Hurwitz
    the cubic is Hurwitz iff ``c1, c2, c3 > 0`` and ``c3 c2 > c1``. The paper's ``c = (50, 1, 1)`` fails
    (``1 * 1 < 50``): its roots include a pair in the right half-plane.
    """
    c = np.asarray(c, dtype=float).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"hurwitz_check: `c` must be three finite numbers (c1, c2, c3), got {c.tolist()}.")
    c1, c2, c3 = c
    if c1 > 0 and c2 > 0 and c3 > 0 and c3 * c2 > c1:
        return
    roots = np.roots([1.0, c3, c2, c1])
    bad = [complex(r) for r in roots if r.real >= 0]
    fmt = ", ".join(f"{r.real:+.4g}{r.imag:+.4g}j" for r in roots)
    fmt_bad = ", ".join(f"{r.real:+.4g}{r.imag:+.4g}j" for r in bad)
    k = max(1.0, float(np.cbrt(abs(c1))))
    suggestion = hurwitz_poles_to_coefficients([-k, -k, -k])
    raise ValueError(
        f"hurwitz_check: the sliding surface c = (c1, c2, c3) = ({c1:g}, {c2:g}, {c3:g}) is not Hurwitz: "
        f"p^3 + {c3:g} p^2 + {c2:g} p + {c1:g} has roots [{fmt}], of which [{fmt_bad}] are not in the open left "
        f"half-plane (Routh–Hurwitz needs c1, c2, c3 > 0 and c3*c2 > c1), so the error diverges on s = 0. "
        f"A Hurwitz alternative with the same c1 scale: a triple pole at -{k:.4g}, "
        f"c = ({suggestion[0]:.4g}, {suggestion[1]:.4g}, {suggestion[2]:.4g})."
    )



# |dt * lambda| below which classic RK4 is stable on the negative real axis (the real root of
# 1 + z + z^2/2 + z^3/6 + z^4/24 = 1 on z < 0 is z = -2.7853).
RK4_REAL_STABILITY = 2.785


def rk4_stability_check(rate, dt, what):
    """Raise ``ValueError`` if ``dt * max(rate)`` exceeds RK4's real-axis stability limit (~2.785).

    ``rate`` [1/s] is the decay rate of the loop's fastest real mode (scalar or array), ``dt`` [s] the step and
    ``what`` names the loop in the message.
    """
    ratio = float(np.max(np.asarray(rate))) * dt
    if ratio > RK4_REAL_STABILITY:
        raise ValueError(
            f"{what}: explicit RK4 at dt = {dt:g} s is unstable for this loop: its fastest mode has rate "
            f"{float(np.max(rate)):.4g} 1/s, and dt * rate = {ratio:.3g} > {RK4_REAL_STABILITY} (RK4's stability "
            f"limit on the real axis). Use dt <= {RK4_REAL_STABILITY / float(np.max(rate)):.3g} s, or the L-stable "
            f"integrator='sdirk2'."
        )


def _zoh_double_integrator_loop(kp, kv, m, Ts, ki=None):
    """Closed-loop matrix of ``m qdd = u`` (ZOH at ``Ts``) under ``u = -kp q - kv qd [- ki z]``,
    ``z_{k+1} = z_k + Ts q_k``.

    ``kp, kv, ki`` are ``(n,)``; ``m`` is ``(n,)`` (decoupled joints) or ``(n, n)`` (an inertia matrix).
    """
    kp, kv = np.atleast_1d(np.asarray(kp, float)), np.atleast_1d(np.asarray(kv, float))
    n = kp.size
    m = np.asarray(m, float)
    minv = np.linalg.inv(m) if m.ndim == 2 else np.diag(1.0 / np.broadcast_to(m, (n,)))
    eye = np.eye(n)
    # exact ZOH of the double integrator: q+ = q + Ts qd + Ts^2/2 M^-1 u, qd+ = qd + Ts M^-1 u
    A = np.block([[eye, Ts * eye], [0 * eye, eye]])
    B = np.vstack([0.5 * Ts**2 * minv, Ts * minv])
    K = np.hstack([np.diag(kp), np.diag(kv)])
    if ki is None:
        return A - B @ K
    ki = np.atleast_1d(np.asarray(ki, float))
    Ki = np.diag(np.broadcast_to(ki, (n,)))
    top = np.hstack([A - B @ K, -B @ Ki])
    bottom = np.hstack([Ts * eye, 0 * eye, eye])
    return np.vstack([top, bottom])


def discrete_loop_spectral_radius(kp, kv, m, Ts, ki=None) -> float:
    """Spectral radius of the linearised sampled loop ``m qdd = u``, ZOH at ``Ts``, ``u = -kp q - kv qd [- ki int q]``.

    The arm paper's PD+ (eq. 5) cancels the nonlinear dynamics, leaving ``M(q) e'' = -(kp e + kv e')`` with the torque
    gains ``kp, kv`` [N m/rad, N m s/rad]; frozen at one ``q`` this is the double integrator with inertia ``m``:
    a scalar or ``(n,)`` per joint (decoupled; use an eigenvalue of ``M(q)``) or the full ``(n, n)`` matrix ``M(q)``.
    The integral state (``ki``) is a forward-Euler sum of ``q``. The loop is stable iff the result is ``< 1``.
    """
    return float(np.max(np.abs(np.linalg.eigvals(_zoh_double_integrator_loop(kp, kv, m, Ts, ki)))))


class SampledLoopReport(NamedTuple):
    """Result of :func:`sampled_pd_check`.

    Attributes:
        stable: spectral radius < 1.
        spectral_radius: of the whole loop (every joint with inertia ``m_min``).
        per_joint_radius: ``(n,)``.
        kv_Ts_over_m: ``kv_i Ts / m_min`` per joint (``< 2`` is necessary and, with ``Ts < 2 kv/kp``, sufficient).
        Ts_max: the largest stable period, ``min_i min(2 m_min / kv_i, 2 kv_i / kp_i)`` [s].
        worst_joint: index of the joint with the largest ratio.
        message: a one-paragraph diagnosis.
    """

    stable: bool
    spectral_radius: float
    per_joint_radius: np.ndarray
    kv_Ts_over_m: np.ndarray
    Ts_max: float
    worst_joint: int
    message: str


def sampled_pd_check(kp, kv, m_min, Ts, *, raise_on_unstable=False) -> SampledLoopReport:
    """Stability of the sampled PD(+) loop per joint: ``m qdd = u``, ZOH at ``Ts``, ``u = -kp q - kv qd``.

    Exact result for the ZOH double integrator (Jury's test on ``z^2 - (2 - b Ts - a Ts^2/2) z + 1 - b Ts + a Ts^2/2``,
    ``a = kp/m``, ``b = kv/m``): stable iff ``kv Ts / m < 2`` and ``Ts < 2 kv / kp``; so
    ``Ts_max = min(2 m/kv, 2 kv/kp)``.
    Every joint is checked with the smallest inertia ``m_min`` (the smallest eigenvalue of ``M(q)`` along the task),
    the stiffest mode the torque-level gains can meet; this is exact when ``M`` is diagonal in the joints it couples
    and a conservative screening otherwise (:func:`discrete_loop_spectral_radius` takes the full ``M(q)``).
    With the arm paper's PD+ gains and ``m_min = 5.4e-4 kg m^2`` the loop needs ``Ts < 1.48e-4 s``: ``Ts = 1e-3`` is
    unstable (``kv Ts / m = 13.5`` on joint 1), ``Ts = 5e-5`` is stable.

    Returns a :class:`SampledLoopReport`; with ``raise_on_unstable`` an unstable loop raises ``ValueError`` with the
    message instead.
    """
    kp, kv = np.atleast_1d(np.asarray(kp, float)), np.atleast_1d(np.asarray(kv, float))
    if kp.shape != kv.shape or np.any(kp <= 0) or np.any(kv <= 0):
        raise ValueError(f"sampled_pd_check: `kp` and `kv` must be positive, of equal shape; got {kp}, {kv}.")
    if not (np.isfinite(m_min) and m_min > 0 and np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"sampled_pd_check: `m_min` and `Ts` must be positive; got m_min={m_min}, Ts={Ts}.")
    rho_j = np.array([discrete_loop_spectral_radius(p, v, m_min, Ts) for p, v in zip(kp, kv)])
    ratio = kv * Ts / m_min
    ts_max = float(np.min(np.minimum(2 * m_min / kv, 2 * kv / kp)))
    worst = int(np.argmax(ratio))
    rho = float(rho_j.max())
    stable = rho < 1.0
    if stable:
        msg = (f"sampled PD loop stable at Ts = {Ts:g} s: spectral radius {rho:.6f} < 1; largest kv*Ts/m_min = "
               f"{ratio[worst]:.4g} (joint {worst + 1}) < 2; stable for Ts < {ts_max:.4g} s.")
    else:
        msg = (f"sampled PD loop UNSTABLE at Ts = {Ts:g} s: spectral radius {rho:.4f} >= 1. Joint {worst + 1}: "
               f"kv*Ts/m_min = {kv[worst]:g}*{Ts:g}/{m_min:.4g} = {ratio[worst]:.4g} (must be < 2; the loop's fast "
               f"mode kv/m = {kv[worst] / m_min:.4g} 1/s is not resolved). Use Ts < {ts_max:.4g} s, lower kv below "
               f"{2 * m_min / Ts:.4g} N m s/rad, or integrate the continuous PD+ with an L-stable implicit step.")
        if raise_on_unstable:
            raise ValueError(msg)
    return SampledLoopReport(stable, rho, rho_j, ratio, ts_max, worst, msg)


def caller_stacklevel() -> int:
    """The ``stacklevel`` of :func:`warnings.warn` that names the first frame outside stjax, equinox and jax (the
    user's call), counted from the function that calls this one."""
    import sys

    prefixes = tuple(str(Path(m.__file__).resolve().parent) + os.sep for m in _library_modules())
    frame, level = sys._getframe(1), 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(prefixes):
        frame, level = frame.f_back, level + 1
    return level


def _library_modules():
    import equinox
    import jax

    import stjax
    return (stjax, equinox, jax)
