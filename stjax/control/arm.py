"""Controllers for rigid manipulators: the arm paper's super-twisting surface and PD+.

Sign conventions (arm paper, Ibarra et al. 2022, with the sign of omega' corrected, see below): the tracking error
is ``e = q_ref - q`` and the surface ``sigma = e' + slope * e`` (eq. 12; the paper calls ``slope`` "λ" = 2.9 — here
it is ``slope`` so that it is not confused with the exoskeleton paper's reaching-law exponent). The control is

    tau = M(q) (q_ref'' + slope e' + k1 sig(sigma, 1/2) + omega) + C(q, qd) qd + G(q) + B qd,   omega' = +k2 sign(sigma)

(eqs. 20–24, 33–34). The paper prints ``omega' = -k2 sign(sigma)``: with its own sigma and tau that sign makes the
loop diverge; with ``+`` the sigma-dynamics are the canonical super-twisting
``sigma' = -k1 sig(sigma, 1/2) + x2``, ``x2' = -k2 sign(sigma) + phi(t)``. In the reaching-law form used by stjax
(``u = sigma'`` requested, ``u = -k1 sig(sigma,1/2) + z``, ``z' = -k2 sign(sigma)``) ``omega = -z``.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..plants.manipulator import (
    SerialManipulator,
    coriolis_product,
    inverse_dynamics,
    mass_matrix,
)
from .._checks import check_gain, rk4_stability_check, sampled_pd_check
from .._math import st_powers, super_twisting
from .._types import JointGain
from .base import ControlOutput, Controller, SlidingModeController, SlidingSurface
from .reaching import SuperTwisting
from ..papers import ARM_PD_KP, ARM_PD_KV, ARM_ST_K1, ARM_ST_K2, ARM_ST_SLOPE

__all__ = ["ArmSlidingSurface", "PDPlus", "arm_super_twisting", "arm_pd_plus", "rk4_stability_check", "arm_sigma",
           "arm_acceleration", "ArmLaw", "ArmReach", "arm_law", "st_reach", "st_command", "vector_sample"]


def _as_array(x):
    return jnp.asarray(x)


def arm_sigma(q_ref, qd_ref, q, qd, slope):
    """The arm's surface per joint (element-wise; vectors, batch-minor arrays or one joint's scalars):
    ``(e, e', sigma)`` with ``e = q_ref - q`` and ``sigma = e' + slope e``."""
    e = q_ref - q
    ed = qd_ref - qd
    return e, ed, ed + slope * e


def arm_acceleration(qdd_ref, ed, u, slope):
    """The joint acceleration whose inverse dynamics is the equivalent control for ``d sigma/dt = u``:
    ``q_ref'' + slope e' - u`` (element-wise)."""
    return qdd_ref + slope * ed - u


# --------------------------------------------------------------------------------------------------------------
# The protocol the batch engines query (stjax.engines): an arm controller that returns an ArmLaw from ``arm_law()``
# (or, for a SlidingModeController, whose surface does from ``arm_law(reaching_law)``) runs on every engine. The
# law is written once, as element-wise operations over per-joint sequences; each engine supplies the layout (a
# realisation's scalars, batch-minor ``(batch,)`` arrays, a GPU block's registers) and the nominal model's
# rigid-body routines (``model.rnea(v)``: the inverse dynamics at the sample's ``(q, qd)``; ``model.forward(tau)``:
# ``M(q)^-1 (tau - C qd - G - B qd)``).


class ArmReach(NamedTuple):
    """The model-free part of a sample, per joint (sequences of ``n`` values): tracking error and its rate, the
    sliding variable, the acceleration ``v`` whose inverse dynamics is the command, and ``dz/dt`` of the integrator
    (``None`` where the law decides it from the command, as the conditioned law does)."""

    e: Any
    ed: Any
    sigma: Any
    v: Any
    zdot: Any


class ArmLaw(NamedTuple):
    """What the batch engines need of an arm sliding-mode controller.

    Attributes:
        nominal: the controller's model of the arm (:class:`~stjax.SerialManipulator`; the engines fold and pack it).
        gains: name -> scalar or per-joint array (a leading batch axis where the controller is batched): every
            traced parameter the law reads, which the engines slice per joint and pass back as ``g`` (name ->
            sequence of ``n`` per-joint values). ``"lam"`` and ``"width"``, where present, are the super-twisting
            powers' exponent and smoothing width.
        lam: the powers' exponent (the entry ``gains["lam"]``), or ``None``: -1/2 by construction (classic).
        reach: ``reach(g, ref, q, qd, z, powers) -> ArmReach``; ``ref = (q_ref, qd_ref, qdd_ref)``, ``powers(sigma,
            lam, width) -> (s1, s2)`` the engine's form of :func:`stjax._math.st_powers` per joint (``lam=None``:
            -1/2).
        command: ``command(g, ref, q, qd, z, r, model) -> (tau_cmd, zdot)``: the unsaturated torque and the
            integrator's rate.
    """

    nominal: Any
    gains: dict
    lam: Any
    reach: Callable
    command: Callable


def st_reach(g, ref, q, qd, z, powers) -> ArmReach:
    """The super-twisting sample's model-free part (arm paper eqs. 12, 20-24): ``sigma = e' + slope e``,
    ``u = -k1 sig(sigma, 1 + lam) + z``, ``dz/dt = -k2 sig(sigma, 1 + 2 lam)``, ``v = q_ref'' + slope e' - u``."""
    n = len(q)
    e, ed, sigma = (list(a) for a in zip(*(arm_sigma(ref[0][i], ref[1][i], q[i], qd[i], g["slope"][i])
                                           for i in range(n))))
    s1, s2 = powers(sigma, g.get("lam"), g.get("width"))
    u, zdot = zip(*(super_twisting(z[i], s1[i], s2[i], g["k1"][i], g["k2"][i]) for i in range(n)))
    v = [arm_acceleration(ref[2][i], ed[i], u[i], g["slope"][i]) for i in range(n)]
    return ArmReach(e, ed, sigma, v, list(zdot))


def st_command(g, ref, q, qd, z, r: ArmReach, model):
    """The equivalent control: the nominal inverse dynamics of ``v`` (one Newton-Euler pass)."""
    return model.rnea(r.v), r.zdot


def _st_law(surface, law) -> ArmLaw:
    gains = dict(k1=law.k1, k2=law.k2, lam=law.lam, slope=surface.slope)
    if law.smooth_width is not None:
        gains["width"] = law.smooth_width
    return ArmLaw(surface.nominal, gains, law.lam, st_reach, st_command)


def arm_law(controller) -> tuple[ArmLaw | None, str]:
    """``(ArmLaw, "")`` if ``controller`` states one (``controller.arm_law()``, or for a sliding-mode controller
    ``controller.surface.arm_law(controller.reaching_law)``), else ``(None, reason)``."""
    own = getattr(controller, "arm_law", None)
    if callable(own):
        return own(), ""
    surface, law = getattr(controller, "surface", None), getattr(controller, "reaching_law", None)
    if surface is None or law is None:
        return None, f"controller is {type(controller).__name__}, which states no arm sliding-mode law (arm_law)"
    compose = getattr(surface, "arm_law", None)
    if not callable(compose):
        return None, f"surface is {type(surface).__name__}, not one the engines compose (no arm_law)"
    out = compose(law)
    if out is None:
        return None, (f"reaching law is {type(law).__name__}, which states no per-joint form on this surface "
                      "(SuperTwisting and ImplicitSuperTwisting do)")
    return out, ""


class _VectorModel:
    """The nominal model at one realisation's ``(q, qd)`` for :func:`vector_sample` (vectors, LU solve)."""

    def __init__(self, arm, q, qd):
        self.arm, self.q, self.qd = arm, q, qd

    def rnea(self, v):
        return list(inverse_dynamics(self.arm, self.q, self.qd, jnp.stack(v)))

    def forward(self, tau):
        h = inverse_dynamics(self.arm, self.q, self.qd, jnp.zeros_like(self.q))
        return list(jnp.linalg.solve(mass_matrix(self.arm, self.q), jnp.stack(tau) - h))


def _vector_powers(sigma, lam, width):
    n = len(sigma)
    pw = [st_powers(sigma[i], -0.5 if lam is None else _joint(lam, i),
                    None if width is None else _joint(width, i)) for i in range(n)]
    return [p[0] for p in pw], [p[1] for p in pw]


def _joint(p, i):
    p = jnp.asarray(p)
    return p if p.ndim == 0 else p[i]


def vector_sample(law: ArmLaw, z, y, refs) -> ControlOutput:
    """One realisation's sample of ``law`` (what :func:`stjax.simulate` calls through the controller): the law's
    ``reach`` and ``command`` over the joints of ``(n_dof,)`` vectors."""
    n = law.nominal.n_dof
    q, qd = y[:n], y[n:]
    g = {k: [_joint(v, i) for i in range(n)] for k, v in law.gains.items()}
    ref = tuple([refs[j][i] for i in range(n)] for j in range(3))
    ql, qdl, zl = [q[i] for i in range(n)], [qd[i] for i in range(n)], [z[i] for i in range(n)]
    r = law.reach(g, ref, ql, qdl, zl, _vector_powers)
    tau, zdot = law.command(g, ref, ql, qdl, zl, r, _VectorModel(law.nominal, q, qd))
    return ControlOutput(jnp.stack(tau), jnp.stack(zdot), jnp.stack(r.sigma))


class ArmSlidingSurface(SlidingSurface):
    """``sigma = (qd_ref - qd) + slope (q_ref - q)``, with the model-based equivalent control.

    ``torque(u)`` returns the torque that makes ``d sigma/dt = u`` for the nominal arm:
    ``M (q_ref'' + slope e' - u) + C qd + G + B qd``, evaluated by one recursive Newton–Euler pass.

    Attributes:
        nominal: the controller's model of the arm.
        slope: surface slope (arm paper's λ = 2.9) [1/s], scalar or per joint, positive.
    """

    nominal: SerialManipulator
    slope: JointGain = eqx.field(converter=_as_array, default=2.9)

    def __check_init__(self):
        check_gain("ArmSlidingSurface", "slope", self.slope, why=" (sigma = e' + slope e is then Hurwitz)")

    def value(self, t, y, refs):
        n = self.nominal.n_dof
        return arm_sigma(refs[0], refs[1], y[:n], y[n:], self.slope)[2]

    def torque(self, u, t, y, refs):
        n = self.nominal.n_dof
        q, qd = y[:n], y[n:]
        ed = refs[1] - qd
        return inverse_dynamics(self.nominal, q, qd, arm_acceleration(refs[2], ed, u, self.slope))

    def arm_law(self, reaching_law) -> ArmLaw | None:
        """The batch engines' form of this surface with ``reaching_law`` (:class:`ArmLaw`): the law's own, where it
        states one (``reaching_law.arm_law(surface)``: the implicit super-twisting law), the super-twisting family's,
        or ``None`` for a law whose per-joint form it does not know."""
        own = getattr(reaching_law, "arm_law", None)
        if callable(own):
            return own(self)
        if type(reaching_law) is not SuperTwisting:
            return None
        return _st_law(self, reaching_law)


def arm_super_twisting(nominal: SerialManipulator, *, k1=ARM_ST_K1, k2=ARM_ST_K2, slope=ARM_ST_SLOPE, smooth_width=None):
    """The arm paper's super-twisting controller (gains: L = 1800, k1 = 1.5 sqrt(L) ≈ 63, k2 = 1.1 L = 1980)."""
    return SlidingModeController(
        ArmSlidingSurface(nominal, slope), SuperTwisting(k1=k1, k2=k2, lam=-0.5, smooth_width=smooth_width)
    )


class PDPlus(Controller):
    """PD+ (arm paper eq. 5; Paden & Panja 1988):
    ``tau = kp e + kv e' + M(q) q_ref'' + C(q, qd) qd_ref + G(q) + B qd_ref``, ``e = q_ref - q``.

    ``kp``, ``kv`` are *torque* gains [N m/rad, N m s/rad] (per joint). The paper chose them as if the closed loop
    were ``e'' + kv e' + kp e = 0`` (ζ = 0.7, ωn = [5.2, 4.8, 4.0, 3.5]), but with the arm's inertia the loop is
    ``M e'' + (C + kv) e' + kp e = 0``: the velocity gain acts through ``M^{-1}``, whose largest eigenvalue is
    ~1/5.4e-4 kg m^2 along the task, so the fastest mode is ~kv / λ_min(M) ≈ 1e4 1/s. That is why the loop is stiff.
    """

    nominal: SerialManipulator
    kp: JointGain = eqx.field(converter=_as_array, default_factory=lambda: np.array(ARM_PD_KP))
    kv: JointGain = eqx.field(converter=_as_array, default_factory=lambda: np.array(ARM_PD_KV))

    def __check_init__(self):
        for name in ("kp", "kv"):
            check_gain("PDPlus", name, getattr(self, name), n_dof=self.nominal.n_dof)

    def init(self, y0, refs0):
        return jnp.zeros((0,), jnp.result_type(y0))

    def __call__(self, cstate, t, y, refs):
        n = self.nominal.n_dof
        q, qd = y[:n], y[n:]
        e, ed = refs[0] - q, refs[1] - qd
        arm = self.nominal
        # M qdd_ref + G by one Newton-Euler pass at zero velocity; C(q, qd) qd_ref by polarisation (no AD).
        feedforward = (
            inverse_dynamics(arm, q, jnp.zeros_like(qd), refs[2])
            + coriolis_product(arm, q, qd, refs[1])
            + arm.friction * refs[1]
        )
        tau = self.kp * e + self.kv * ed + feedforward
        return ControlOutput(tau, cstate, jnp.zeros_like(q))

    def validate(self, plant, *, dt, Ts, y0=None, integrator="rk4"):
        if y0 is None:
            return
        try:
            m = np.linalg.eigvalsh(np.asarray(mass_matrix(self.nominal, np.asarray(y0)[: self.nominal.n_dof])))
        except Exception:  # traced initial state: nothing to check at trace time
            return
        kp, kv = np.broadcast_to(np.asarray(self.kp), (self.nominal.n_dof,)), np.broadcast_to(
            np.asarray(self.kv), (self.nominal.n_dof,)
        )
        if Ts is not None:
            sampled_pd_check(kp, kv, m[0], Ts, raise_on_unstable=True)
        elif integrator == "rk4":
            rk4_stability_check(kv / m[0], dt, "PD+ (continuous)")


def arm_pd_plus(nominal: SerialManipulator, *, kp=None, kv=None) -> PDPlus:
    """The arm paper's PD+ with kp = ωn², kv = 2ζωn (ζ = 0.7, ωn = [5.2, 4.8, 4.0, 3.5])."""
    kw = {}
    if kp is not None:
        kw["kp"] = kp
    if kv is not None:
        kw["kv"] = kv
    return PDPlus(nominal, **kw)
