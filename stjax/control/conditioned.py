"""The conditioned super-twisting algorithm (CSTA) for the arm (its stability condition: stjax.stability.conditioned).

Source: R. Seeber and M. Reichhartinger, "Conditioned super-twisting algorithm for systems with saturated control
action", Automatica 116 (2020) 108921. The plain super-twisting algorithm integrates ``-k2 sign(sigma)`` whatever the
actuator does; when the control saturates, the integrator winds up. The conditioning technique (Hanus et al. 1987)
feeds the integrator the *realisable* error instead: the error that, put into the unsaturated law, would have
produced the control actually applied. For ``u = -k1 sig(sigma, 1/2) + z`` and an applied (saturated) ``u_r``, the
realisable sliding variable ``sigma_r`` solves ``-k1 sig(sigma_r, 1/2) + z = u_r``, so ``sign(sigma_r) =
sign(z - u_r)`` and the conditioned law is

    u = -k1 sig(sigma, 1/2) + z,    z' = -k2 sign(z - u_r),

which is the plain law wherever ``u`` is not saturated (``u_r = u`` gives ``sign(z - u) = sign(sigma)``), and
otherwise pulls ``z`` onto the admissible control instead of beyond it. NOTE: the text of the paper could not be
retrieved while this was written; the law above is reconstructed from the conditioning technique as the paper's
abstract describes it, and the condition below likewise (see :func:`stjax.conditioned_st_condition`).

On the arm, ``d sigma/dt = u`` is requested through the nominal model, ``tau = M (a - u) + h`` with
``a = q_ref'' + slope e'`` and ``h = C qd + G + B qd``. The torque limit ``|tau_i| <= tau_max_i`` maps to the
sigma-coordinates exactly: the applied torque ``sat(tau)`` realises ``u_r = a - M^-1 (sat(tau) - h)`` on the nominal
model. Per joint the admissible range of ``u_i`` with the other joints' requests held is
``[a_i - (tau_max_i - r_i)/M_ii, a_i + (tau_max_i + r_i)/M_ii]``, ``r_i = h_i + sum_{j != i} M_ij (a_j - u_j)``
(:func:`admissible_u_range`). The integrator starts at ``z = 0`` (as in the papers): the disturbance is unknown at
``t = 0`` and any estimate of it would be a model of the family, which the controller does not have.
"""

from __future__ import annotations

import functools
import operator

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_gain
from .._math import sign, smooth_sign
from ..plants.manipulator import inverse_dynamics, mass_matrix
from .arm import ArmLaw, ArmReach, ArmSlidingSurface, arm_acceleration, st_reach, vector_sample
from .base import ControlOutput, Controller
from ..papers import ARM_ST_K1, ARM_ST_K2, ARM_ST_SLOPE, ARM_TORQUE_LIMIT

__all__ = ["ConditionedArmST", "arm_conditioned_st", "conditioned_st_condition", "admissible_u_range",
           "conditioned_rate", "cst_command", "realised_control"]


def _split(surface, y, refs):
    n = surface.nominal.n_dof
    q, qd = y[:n], y[n:]
    a = refs[2] + surface.slope * (refs[1] - qd)
    M = mass_matrix(surface.nominal, q)
    h = inverse_dynamics(surface.nominal, q, qd, jnp.zeros_like(q))
    return a, M, h


def admissible_u_range(surface: ArmSlidingSurface, u, y, refs, tau_max):
    """Per joint ``(lo, hi)``: the range of ``u_i`` (``d sigma_i/dt``) that keeps ``|tau_i| <= tau_max_i`` on the
    nominal model with the other joints' requests ``u_j`` held (see the module docstring)."""
    a, M, h = _split(surface, y, refs)
    d = jnp.diag(M)
    r = h + M @ (a - u) - d * (a - u)
    return a - (tau_max - r) / d, a + (tau_max + r) / d


def conditioned_rate(g, ref, z, r: ArmReach, tau_cmd, model):
    """The conditioned integrator's ``dz/dt`` per joint (element-wise over per-joint sequences; the engines' and
    :func:`stjax.simulate`'s one definition): ``-k2 sign(sigma)`` where no joint's command exceeds the limit, else
    ``-k2 sign(z - u_r)`` with ``u_r = a - M^-1 (sat(tau) - h)`` the control the saturated torque realises on the
    nominal model (``a`` the acceleration at ``u = 0``; ``model.forward``: one solve with the nominal ``M(q)``).
    Unsaturated it is exactly the plain law (``sign(sigma)``), not ``sign(z - u_r)``, which differs from it by
    rounding."""
    n = len(z)
    k2, width = g["k2"], g.get("width")
    sgn = (lambda x, i: sign(x)) if width is None else (lambda x, i: smooth_sign(x, width[i]))
    saturated, u_r = realised_control(g, ref, r, tau_cmd, model)
    return [-k2[i] * jnp.where(saturated, sgn(z[i] - u_r[i], i), sgn(r.sigma[i], i)) for i in range(n)]


def realised_control(g, ref, r: ArmReach, tau_cmd, model):
    """``(saturated, u_r)``: whether some joint's command exceeds the limit ``g["tau_max"]``, and per joint the
    control ``u_r = a - M^-1 (sat(tau) - h)`` that the saturated torque realises on the nominal model (``a`` the
    acceleration at ``u = 0``; ``model.forward``: one solve with the nominal ``M(q)``). Element-wise over per-joint
    sequences; shared by the explicit (:func:`conditioned_rate`) and the implicit conditioned law
    (:func:`stjax.control.implicit.cist_command`)."""
    n = len(tau_cmd)
    lim = g["tau_max"]
    tau_sat = [jnp.clip(tau_cmd[i], -lim[i], lim[i]) for i in range(n)]
    saturated = functools.reduce(operator.or_, [jnp.abs(tau_cmd[i]) > lim[i] for i in range(n)])
    qdd_r = model.forward(tau_sat)
    return saturated, [arm_acceleration(ref[2][i], r.ed[i], 0.0, g["slope"][i]) - qdd_r[i] for i in range(n)]


def cst_reach(g, ref, q, qd, z, powers) -> ArmReach:
    """The conditioned law's model-free part: the plain law's ``u`` (exponent -1/2); ``dz/dt`` is left to
    :func:`cst_command`."""
    return st_reach(g, ref, q, qd, z, powers)._replace(zdot=None)


def cst_command(g, ref, q, qd, z, r: ArmReach, model):
    """The command (nominal inverse dynamics of ``v``) and the conditioned rate (:func:`conditioned_rate`)."""
    tau = model.rnea(r.v)
    return tau, conditioned_rate(g, ref, z, r, tau, model)


class ConditionedArmST(Controller):
    """The arm's super-twisting controller with the conditioned integrator (module docstring).

    Returns the *unsaturated* command (the plant applies the limit, so the saturation metrics stay meaningful); the
    integrator is driven by the control the saturated torque realises on the nominal model.

    Attributes:
        surface: the arm's sliding surface (nominal model and slope).
        k1, k2: super-twisting gains (scalar or per joint).
        tau_max: the actuator limit the conditioning assumes [N m] (per joint); should be the plant's.
        smooth_width: ``None`` (exact law) or a width for smooth surrogates of sign and the signed square root.
    """

    surface: ArmSlidingSurface
    k1: object = eqx.field(converter=jnp.asarray)
    k2: object = eqx.field(converter=jnp.asarray)
    tau_max: object = eqx.field(converter=jnp.asarray, default=2.5)
    smooth_width: object = None

    def __check_init__(self):
        check_gain("ConditionedArmST", "k1", self.k1)
        check_gain("ConditionedArmST", "k2", self.k2)
        check_gain("ConditionedArmST", "tau_max", self.tau_max)

    def init(self, y0, refs0):
        return jnp.zeros((self.surface.nominal.n_dof,), jnp.result_type(y0))

    def arm_law(self) -> ArmLaw:
        """The batch engines' form of the law (:class:`stjax.control.arm.ArmLaw`): exponent -1/2, the
        conditioned rate decided from the command."""
        gains = dict(k1=self.k1, k2=self.k2, slope=self.surface.slope, tau_max=self.tau_max)
        if self.smooth_width is not None:
            gains["width"] = self.smooth_width
        return ArmLaw(self.surface.nominal, gains, None, cst_reach, cst_command)

    def __call__(self, cstate, t, y, refs) -> ControlOutput:
        return vector_sample(self.arm_law(), cstate, y, refs)


def arm_conditioned_st(nominal, *, k1=ARM_ST_K1, k2=ARM_ST_K2, slope=ARM_ST_SLOPE, tau_max=ARM_TORQUE_LIMIT,
                       smooth_width=None):
    """The conditioned super-twisting controller for the arm (defaults: the arm paper's gains, 2.5 N m)."""
    return ConditionedArmST(ArmSlidingSurface(nominal, slope), k1, k2, tau_max, smooth_width)
