"""The proper implicit discretisation of the super-twisting algorithm and its conditioned (saturated) form.

Source: R. Seeber and B. Andritsch, "Proper implicit discretization of the super-twisting controller -- without
and with actuator saturation", Automatica 173 (2025) 112027 (arXiv 2406.16094); equation numbers are the paper's as
quoted by public re-implementations (docs/control_laws.md says what was and was not recovered).

Scalar channel ``x' = u + w`` with ``|w'| <= L``, sampling time ``T``, zero-order hold; the exact sampled model is
``x[k+1] = x[k] + T u[k] + T w[k]`` with ``w[k]`` the disturbance averaged over the sample. The implicit law (eqs.
11a/12) is: find ``z`` and ``xi in Sgn(z)`` with ``z = x[k] + T (u[k] - v[k+1])``,
``u[k] = -k1 |z|^(1/2) xi + 2 v[k+1] - v[k]``, ``v[k+1] = v[k] - T k2 xi``. Its closed form (eq. 13), which
:func:`implicit_st_step` evaluates, is

* inner branch ``|x| <= k2 T^2``:  ``u = v - 2 x / T``,  ``v[k+1] = v - x / T``  (deadbeat);
* outer branch:  ``u = v - (2 T k2 + k1 r) sign(x)``,  ``v[k+1] = v - T k2 sign(x)``, with ``d = |x| - k2 T^2`` and
  ``r = 2 d / (sqrt(T^2 k1^2 + 4 d) + T k1)`` (the positive root ``|z|^(1/2)`` of ``r^2 + T k1 r = d``, written
  without cancellation; it equals ``-T k1 / 2 + sqrt(|x| - Lam T^2)``, ``Lam = k2 - k1^2 / 4``).

Both branches agree on ``|x| = k2 T^2``: the input is a continuous function of ``x`` (unlike explicit Euler's
relay step ``T k2``). With ``k1 = 2 sqrt(k2)`` the outer branch is exactly explicit Euler. Under eq. 15's conditions
``k2 > L`` and ``k1 > sqrt(k2 + L)`` the loop reaches, after finitely many steps, ``v[k] = -w[k-2]`` and
``x[k] = T (w[k-1] - w[k-2])``, so ``|x| <= L T^2`` (zero for a constant ``w``, ``rho T^2`` for a ramp of slope
``rho``); :func:`stjax.st_stability_report` with ``implicit=True`` reports the condition.

The conditioned form (eqs. 17/18), for an input limited to ``|u| <= U``: ``u = clip(u~, -U, U)`` with ``u~`` the
unconstrained value above, and ``v[k+1] = v + T k2 clip((u - v) / (2 T k2), -1, 1)``: the integrator follows the
input actually applied, so it cannot wind up; without saturation it is the plain law (to rounding). The paper's
conditions for the saturated case (eq. 19) were not recovered; stjax assumes eq. 15 plus a disturbance strictly
inside the limit.

On the arm and the exoskeleton, ``x`` is one joint's sliding variable ``sigma`` at the sample, ``u`` the requested
``d sigma/dt`` (the reaching-law output, turned into torque by the surface's equivalent control), ``v`` the
controller's integrator ``z`` (stjax's ``u = -k1 sig(sigma, 1/2) + z``) and ``T`` the control sampling period
``Ts``. The law is discrete-time: its controllers carry ``Ts`` and refuse (one-line ``ValueError`` from
``validate``) a continuous-mode loop or a loop sampled at another period. The simulator advances the controller state
by ``Ts * cstate_dot``, so the controllers return ``cstate_dot = (v[k+1] - v[k]) / Ts``: the sampled update is then
``v[k+1]`` to rounding. ``simulate(..., check=False)`` skips ``validate`` and with it the period check.
"""

from __future__ import annotations

import functools
import math
import warnings

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._checks import caller_stacklevel, check_gain, concrete
from .._math import sign
from .._types import JointGain
from ..plants.exoskeleton import ExoskeletonParams
from ..plants.manipulator import SerialManipulator
from .arm import ArmLaw, ArmReach, ArmSlidingSurface, arm_acceleration, arm_sigma, st_command, vector_sample
from .base import ControlOutput, Controller, ReachingLaw, SlidingModeController
from .conditioned import realised_control
from .exo_surface import FourthOrderSurface
from ..papers import ARM_DT, ARM_ST_K1, ARM_ST_K2, ARM_ST_SLOPE, ARM_TORQUE_LIMIT, EXO_C_USED, EXO_K1, EXO_K2, EXO_TS

__all__ = ["implicit_st_step", "ImplicitSuperTwisting", "ImplicitSTController", "ConditionedImplicitArmST",
           "arm_implicit_st", "arm_conditioned_implicit_st", "exo_implicit_st", "ist_reach", "cist_command"]


def implicit_st_step(x, v, k1, k2, T, U=None):
    """One sample of the scalar channel's proper implicit super-twisting law (Seeber & Andritsch 2025, eq. 13; with
    ``U`` the conditioned form, eq. 18). Element-wise; every argument broadcasts against the others.

    Args:
        x: the channel variable at the sample (on the arm: the sliding variable sigma) [surface units].
        v: the integrator ``v[k]`` [surface units / s].
        k1, k2: positive gains (``k1`` [units^(1/2)/s], ``k2`` [units/s^2]).
        T: the sampling period [s], positive.
        U: ``None`` (no input limit) or the positive limit ``|u| <= U`` of the conditioned form.

    Returns:
        ``(u, v_next)``: the input held over the sample and ``v[k+1]``.

    Differentiable everywhere (``jit``/``vmap``/``grad``): the outer root's argument is replaced by 0 on the inner
    branch (double where), so no NaN reaches the gradient at ``x = 0``; ``sign`` has derivative 0.
    """
    x, v, k1, k2, T = (jnp.asarray(a) for a in (x, v, k1, k2, T))
    k2T = k2 * T
    band = k2T * T  # the inner (deadbeat) branch is |x| <= k2 T^2
    outer = jnp.abs(x) > band
    d = jnp.where(outer, jnp.abs(x) - band, jnp.zeros_like(x + band))  # >= 0 on both branches
    r = 2.0 * d / (jnp.sqrt(T * T * k1 * k1 + 4.0 * d) + T * k1)
    u = jnp.where(outer, v - (2.0 * k2T + k1 * r) * sign(x), v - 2.0 * x / T)
    if U is None:
        return u, v - k2T * jnp.clip(x / band, -1.0, 1.0)
    u = jnp.clip(u, -U, U)
    return u, _conditioned_v_next(u, v, k2T)


def _conditioned_v_next(u, v, k2T):
    """Eq. 18's integrator update from the input actually applied: ``v + T k2 clip((u - v) / (2 T k2), -1, 1)``."""
    return v + k2T * jnp.clip((u - v) / (2.0 * k2T), -1.0, 1.0)


# --------------------------------------------------------------------------------------------------------------
# The arm's per-joint form (stjax.control.arm.ArmLaw): what stjax.simulate, the CPU fast path and the GPU kernel all
# run. Element-wise over per-joint sequences; ``Ts`` (static) is bound by the controller (functools.partial).


def ist_reach(g, ref, q, qd, z, powers, *, Ts) -> ArmReach:
    """The implicit law's sample on the arm's surface, per joint: ``sigma = e' + slope e``, ``(u, v[k+1]) =``
    :func:`implicit_st_step` ``(sigma, z, k1, k2, Ts)``, ``v = q_ref'' + slope e' - u`` (the acceleration whose
    nominal inverse dynamics is the command) and ``dz/dt = (v[k+1] - z) / Ts`` (the hold update ``z + Ts dz/dt``
    lands on ``v[k+1]``). ``powers`` is not used (the law has no power of sigma to choose)."""
    n = len(q)
    e, ed, sigma = (list(a) for a in zip(*(arm_sigma(ref[0][i], ref[1][i], q[i], qd[i], g["slope"][i])
                                           for i in range(n))))
    u, zdot = [], []
    for i in range(n):
        ui, v_next = implicit_st_step(sigma[i], z[i], g["k1"][i], g["k2"][i], Ts)
        u.append(ui)
        zdot.append((v_next - z[i]) / Ts)
    v = [arm_acceleration(ref[2][i], ed[i], u[i], g["slope"][i]) for i in range(n)]
    return ArmReach(e, ed, sigma, v, zdot)


def cist_reach(g, ref, q, qd, z, powers, *, Ts) -> ArmReach:
    """The conditioned implicit law's model-free part: the plain implicit ``u``; ``dz/dt`` is left to
    :func:`cist_command` (which needs the command)."""
    return ist_reach(g, ref, q, qd, z, powers, Ts=Ts)._replace(zdot=None)


def cist_command(g, ref, q, qd, z, r: ArmReach, model, *, Ts):
    """The command (nominal inverse dynamics of ``v``) and the conditioned implicit integrator's rate: if some
    joint's command exceeds ``tau_max``, eq. 18 with the control the saturated torque realises on the nominal model
    (:func:`stjax.control.conditioned.realised_control`), ``v[k+1] = z + Ts k2 clip((u_r - z) / (2 Ts k2), -1, 1)``;
    otherwise exactly the plain implicit update of :func:`implicit_st_step`. ``dz/dt = (v[k+1] - z) / Ts``."""
    n = len(z)
    tau = model.rnea(r.v)
    saturated, u_r = realised_control(g, ref, r, tau, model)
    zdot = []
    for i in range(n):
        _, v_plain = implicit_st_step(r.sigma[i], z[i], g["k1"][i], g["k2"][i], Ts)
        v_next = jnp.where(saturated, _conditioned_v_next(u_r[i], z[i], g["k2"][i] * Ts), v_plain)
        zdot.append((v_next - z[i]) / Ts)
    return tau, zdot


def _check_period(where: str, Ts_law: float, Ts) -> None:
    if Ts is None:
        raise ValueError(f"{where}: the implicit super-twisting law is discrete-time (built for Ts = {Ts_law!r} s); "
                         f"simulate it with controller_mode='sampled' and Ts={Ts_law!r}.")
    if not math.isclose(float(Ts), Ts_law, rel_tol=1e-9, abs_tol=0.0):
        raise ValueError(f"{where}: the law was built for Ts = {Ts_law!r} s but the loop samples at Ts = {Ts!r} s; "
                         f"build it with Ts={Ts!r} or simulate with Ts={Ts_law!r}.")


def _warn_slope(where: str, slope, Ts) -> None:
    """On the arm the acceleration is held over a sample, so the law's deadbeat branch is a map of ``(e, e', v)``
    with ``det(A + I) = 2 - 4 slope T``: unstable for ``slope Ts > 1/2`` (docs/control_laws.md, "How far the arm
    moves the late |sigma| from L T^2"). A warning where the values are concrete (nothing to check under a trace)."""
    s = concrete(slope)
    if s is None or Ts is None:
        return
    st = np.asarray(s, float) * float(Ts)
    if np.any(st > 0.5):
        j = int(np.argmax(st))
        warnings.warn(f"{where}: slope * Ts = {float(np.ravel(st)[j]):.3g} > 1/2 (entry {j}): with the acceleration "
                      f"held over a sample the implicit law's deadbeat branch is unstable there and the late |sigma| "
                      f"leaves L T^2 (docs/control_laws.md); lower the slope or Ts.", RuntimeWarning,
                      stacklevel=caller_stacklevel())


def _check_Ts(where, Ts):
    if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"{where}: `Ts` (the law's sampling period) must be a positive Python float, got {Ts!r}.")


class ImplicitSuperTwisting(ReachingLaw):
    """The proper implicit super-twisting reaching law (module docstring; :func:`implicit_st_step` per joint).

    The state is the integrator ``z = v``; ``__call__`` returns ``(u, (v[k+1] - v[k]) / Ts)`` so that the
    simulator's sampled update ``z + Ts * z_dot`` lands on ``v[k+1]``. Only meaningful in a loop sampled at ``Ts``
    (checked by :class:`ImplicitSTController`).

    Attributes:
        k1, k2: positive gains, scalars or per joint.
        Ts: the sampling period the law is discretised for [s] (static).
    """

    k1: JointGain = eqx.field(converter=jnp.asarray)
    k2: JointGain = eqx.field(converter=jnp.asarray)
    Ts: float = eqx.field(static=True, default=1e-3)
    lam = -0.5  # the exponent (class constant: the implicit law is the classic super-twisting one)

    def __check_init__(self):
        check_gain("ImplicitSuperTwisting", "k1", self.k1)
        check_gain("ImplicitSuperTwisting", "k2", self.k2)
        _check_Ts("ImplicitSuperTwisting", self.Ts)

    def __call__(self, z, s):
        u, z_next = implicit_st_step(s, z, self.k1, self.k2, self.Ts)
        return u, (z_next - z) / self.Ts

    def arm_law(self, surface: ArmSlidingSurface) -> ArmLaw:
        """The batch engines' form of this law on the arm's surface (:class:`stjax.control.arm.ArmLaw`, queried by
        :meth:`ArmSlidingSurface.arm_law`): :func:`ist_reach` and the equivalent control."""
        return ArmLaw(surface.nominal, dict(k1=self.k1, k2=self.k2, slope=surface.slope), None,
                      functools.partial(ist_reach, Ts=self.Ts), st_command)


class ImplicitSTController(SlidingModeController):
    """A sliding surface with the implicit super-twisting law (:class:`ImplicitSuperTwisting`); ``validate``
    refuses a continuous-mode loop and a sampling period other than the law's ``Ts``."""

    def validate(self, plant, *, dt, Ts, y0=None, integrator="rk4") -> None:
        self.surface.validate(plant, dt=dt, Ts=Ts, y0=y0, integrator=integrator)
        _check_period(type(self).__name__, self.reaching_law.Ts, Ts)
        if isinstance(self.surface, ArmSlidingSurface):
            _warn_slope(type(self).__name__, self.surface.slope, Ts)


class ConditionedImplicitArmST(Controller):
    """The arm's conditioned implicit super-twisting controller (eqs. 17/18 on the arm's surface).

    Per sample: ``u~`` from :func:`implicit_st_step` (unconstrained), the torque ``tau = M (a - u~) + h`` of the
    equivalent control (as :class:`~stjax.ConditionedArmST`, ``a = q_ref'' + slope e'``, ``h = C qd + G + B qd``),
    and, if some joint's torque exceeds ``tau_max``, the integrator update of eq. 18 from the control that the
    saturated torque realises on the nominal model, ``u_r = a - M^-1 (sat(tau) - h)``:
    ``v[k+1] = v + Ts k2 clip((u_r - v) / (2 Ts k2), -1, 1)``; otherwise exactly the plain implicit update. Returns
    the unsaturated command (the plant applies its limit, which should be ``tau_max``).

    Attributes:
        surface: the arm's sliding surface (nominal model and slope).
        k1, k2: gains (scalar or per joint).
        tau_max: the actuator limit the conditioning assumes [N m] (per joint).
        Ts: the sampling period the law is discretised for [s] (static).
    """

    surface: ArmSlidingSurface
    k1: JointGain = eqx.field(converter=jnp.asarray)
    k2: JointGain = eqx.field(converter=jnp.asarray)
    tau_max: JointGain = eqx.field(converter=jnp.asarray, default=2.5)
    Ts: float = eqx.field(static=True, default=1e-3)
    lam = -0.5

    def __check_init__(self):
        for name in ("k1", "k2", "tau_max"):
            check_gain("ConditionedImplicitArmST", name, getattr(self, name))
        _check_Ts("ConditionedImplicitArmST", self.Ts)

    def init(self, y0, refs0):
        return jnp.zeros((self.surface.nominal.n_dof,), jnp.result_type(y0))

    def arm_law(self) -> ArmLaw:
        """The batch engines' form of the law (:class:`stjax.control.arm.ArmLaw`): :func:`cist_reach` and
        :func:`cist_command`, the one definition that :func:`stjax.simulate`, the CPU fast path and the GPU kernel
        run."""
        gains = dict(k1=self.k1, k2=self.k2, slope=self.surface.slope, tau_max=self.tau_max)
        return ArmLaw(self.surface.nominal, gains, None, functools.partial(cist_reach, Ts=self.Ts),
                      functools.partial(cist_command, Ts=self.Ts))

    def __call__(self, cstate, t, y, refs) -> ControlOutput:
        # Unsaturated: exactly the plain law (u_r differs from u by the rounding of the solve).
        return vector_sample(self.arm_law(), cstate, y, refs)

    def validate(self, plant, *, dt, Ts, y0=None, integrator="rk4") -> None:
        self.surface.validate(plant, dt=dt, Ts=Ts, y0=y0, integrator=integrator)
        _check_period("ConditionedImplicitArmST", self.Ts, Ts)
        _warn_slope("ConditionedImplicitArmST", self.surface.slope, Ts)


def arm_implicit_st(nominal: SerialManipulator, *, k1=ARM_ST_K1, k2=ARM_ST_K2, slope=ARM_ST_SLOPE,
                    Ts=ARM_DT) -> ImplicitSTController:
    """The arm's super-twisting controller (surface and equivalent control of :func:`stjax.arm_super_twisting`) with
    the proper implicit law sampled at ``Ts`` (defaults: the arm paper's gains and 1 ms)."""
    return ImplicitSTController(ArmSlidingSurface(nominal, slope), ImplicitSuperTwisting(k1=k1, k2=k2, Ts=Ts))


def arm_conditioned_implicit_st(nominal: SerialManipulator, *, k1=ARM_ST_K1, k2=ARM_ST_K2, slope=ARM_ST_SLOPE,
                                tau_max=ARM_TORQUE_LIMIT,
                                Ts=1e-3) -> ConditionedImplicitArmST:
    """The arm's conditioned implicit super-twisting controller (:class:`ConditionedImplicitArmST`; defaults: the
    arm paper's gains, 2.5 N m, 1 ms)."""
    return ConditionedImplicitArmST(ArmSlidingSurface(nominal, slope), k1, k2, tau_max, Ts)


def exo_implicit_st(nominal_params=None, c=EXO_C_USED, k1=EXO_K1, k2=EXO_K2, Ts=EXO_TS) -> ImplicitSTController:
    """The exoskeleton paper's STSMC (``lam = -1/2``, Zhang, Zhang & Sun 2023, eq. 8) in the proper implicit form:
    the fourth-order surface of :func:`stjax.exo_super_twisting` with :class:`ImplicitSuperTwisting` sampled at
    ``Ts`` (default 10 ms, the paper's controller period). ISTSMC exponents have no implicit form here."""
    params = ExoskeletonParams() if nominal_params is None else nominal_params
    return ImplicitSTController(FourthOrderSurface(params=params, c=c), ImplicitSuperTwisting(k1=k1, k2=k2, Ts=Ts))
