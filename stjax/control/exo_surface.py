"""The exoskeleton paper's fourth-order sliding surface and its STSMC / ISTSMC controllers.

Zhang, Zhang & Sun (2023), eqs. 6–9. Per joint, with ``e = q_r - q`` (the link-side tracking error)::

    s = c1 e + c2 e' + c3 e'' + e'''

The paper writes ``e3 = qr'' - x3 - d1`` and ``e4 = qr''' - x4 - d1'``; with its lumped ``d1`` these are exactly
``e''`` and ``e'''``, which we compute from the measured state through the *nominal* model
(:func:`~stjax.exo_flat_derivatives`). Since ``q^(4) = a(x) + b(x) tau`` (:func:`~stjax.exo_a_b`), the torque

    tau = b(x)^-1 (c1 e' + c2 e'' + c3 e''' + qr^(4) - a(x) - u)

makes ``ds/dt = u`` on the nominal model; the reaching law (:class:`~stjax.SuperTwisting` with exponent ``lam``)
chooses ``u``. On ``s = 0`` the error obeys ``e''' + c3 e'' + c2 e' + c1 e = 0``, so ``p^3 + c3 p^2 + c2 p + c1``
must be Hurwitz: the constructor refuses anything else (the paper's ``c = (50, 1, 1)`` included, see
:func:`~stjax.hurwitz_check`). For tuning, :func:`hurwitz_coefficients_from_raw` maps any three reals to Hurwitz
coefficients through negative real poles.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._types import Array, Float
from ..plants.exoskeleton import ExoskeletonParams, exo_a_b, exo_flat_derivatives
from .._checks import concrete, hurwitz_check
from .base import SlidingModeController, SlidingSurface
from .reaching import SuperTwisting
from ..papers import EXO_C_USED, EXO_K1, EXO_K2, EXO_LAM_ISTSMC

__all__ = [
    "FourthOrderSurface",
    "exo_super_twisting",
    "hurwitz_coefficients_from_raw",
    "hurwitz_raw_from_poles",
]


def _as_array(x):
    return x if isinstance(x, jax.Array) else np.asarray(x, dtype=np.float64)


def hurwitz_coefficients_from_raw(raw: Float[Array, "3 ..."]) -> Float[Array, "3 ..."]:
    """``(c1, c2, c3)`` of ``prod_i (p - pole_i)`` with ``pole_i = -softplus(raw_i)`` (negative real poles).

    Differentiable, and Hurwitz for every real ``raw`` (up to the floating-point underflow of softplus), so a tuner
    can move ``raw`` freely. ``raw`` has shape ``(3,)`` or ``(3, n_dof)`` (one cubic per joint). The expanded cubic
    is ``p^3 + c3 p^2 + c2 p + c1`` with ``c3 = r1 + r2 + r3``, ``c2 = r1 r2 + r1 r3 + r2 r3``, ``c1 = r1 r2 r3``
    for the pole magnitudes ``r_i = softplus(raw_i)``.
    """
    r = jax.nn.softplus(jnp.asarray(raw))
    r1, r2, r3 = r[0], r[1], r[2]
    return jnp.stack([r1 * r2 * r3, r1 * r2 + r1 * r3 + r2 * r3, r1 + r2 + r3])


def hurwitz_raw_from_poles(poles) -> Float[Array, "3 ..."]:
    """Inverse of :func:`hurwitz_coefficients_from_raw` on the poles: ``raw = softplus^-1(-pole)``.

    ``hurwitz_coefficients_from_raw(hurwitz_raw_from_poles([-5, -5, -5])) == (125, 75, 15)``.
    """
    r = -jnp.asarray(poles, dtype=jnp.result_type(float))
    # softplus^-1(r) = log(expm1(r)) = r + log(-expm1(-r)), the second form does not overflow for large r.
    return r + jnp.log(-jnp.expm1(-r))


class FourthOrderSurface(SlidingSurface):
    """``s = c1 e + c2 e' + c3 e'' + e'''`` per joint, ``e = q_r - q``, on the nominal exoskeleton model.

    ``refs`` are the stacked reference derivatives ``(5, 2)``: ``[q_r, q_r', q_r'', q_r''', q_r'''']`` [rad, rad/s,
    ...]; ``y`` is the measured state ``(q, qd, theta, thetad)`` ``(8,)``.

    Attributes:
        params: the controller's *nominal* model (may differ from the true plant's).
        c: surface coefficients ``(c1, c2, c3)``, shape ``(3,)`` (all joints) or ``(3, 2)`` (per joint)
            [1/s^3, 1/s^2, 1/s]. Concrete values are checked by :func:`~stjax.hurwitz_check` at construction;
            traced ones (inside a tuner) should come from :func:`hurwitz_coefficients_from_raw`.
    """

    params: ExoskeletonParams
    c: Float[Array, "3 ..."] = eqx.field(converter=_as_array)

    def __check_init__(self):
        shape = np.shape(self.c)
        if shape not in ((3,), (3, 2)):
            raise ValueError(
                f"FourthOrderSurface: `c` must be (c1, c2, c3), shape (3,), or one triple per joint, shape (3, 2); "
                f"got shape {shape}."
            )
        if concrete(self.c) is not None:
            c = np.asarray(self.c, dtype=float)
            for col in c.reshape(3, -1).T:
                hurwitz_check(col)

    @property
    def ref_order(self) -> int:
        return 4

    def errors(self, y, refs):
        """``(e, e', e'', e''')`` each ``(2,)`` from the state through the nominal model."""
        refs = jnp.asarray(refs)
        q, qd, qdd, q3 = exo_flat_derivatives(self.params, y)
        return refs[0] - q, refs[1] - qd, refs[2] - qdd, refs[3] - q3

    def value(self, t, y, refs):
        e, e1, e2, e3 = self.errors(y, refs)
        return self.c[0] * e + self.c[1] * e1 + self.c[2] * e2 + e3

    def torque(self, u, t, y, refs):
        _, e1, e2, e3 = self.errors(y, refs)
        a, b = exo_a_b(self.params, y)
        rhs = self.c[0] * e1 + self.c[1] * e2 + self.c[2] * e3 + jnp.asarray(refs)[4] - a - u
        return jnp.linalg.solve(b, rhs)

    def validate(self, plant, *, dt, Ts, y0=None, integrator="rk4") -> None:
        if getattr(plant, "n_dof", None) != 2:
            raise ValueError(
                f"FourthOrderSurface is the 2-DOF flexible-joint exoskeleton's surface; got a plant "
                f"{type(plant).__name__} with n_dof = {getattr(plant, 'n_dof', None)}. Use it with "
                f"stjax.ExoskeletonPlant."
            )
        if y0 is not None and np.shape(y0) != (8,):
            raise ValueError(
                f"FourthOrderSurface needs the exoskeleton state (q, qd, theta, thetad), shape (8,); "
                f"got y0 of shape {np.shape(y0)}."
            )


def exo_super_twisting(
    nominal_params: ExoskeletonParams | None = None,
    c=EXO_C_USED,
    k1=EXO_K1,
    k2=EXO_K2,
    lam=EXO_LAM_ISTSMC,
    smooth_width=0.0,
) -> SlidingModeController:
    """The exoskeleton paper's controller: :class:`FourthOrderSurface` + generalised super-twisting.

    ``lam = -0.5`` is the classic STSMC (paper eq. 8), ``lam`` in ``(-0.5, 0)`` the paper's ISTSMC (eq. 9). The
    paper's ``k1 = 40``, ``k2 = 200``, ``lam = -0.3`` are the defaults; its ``c = (50, 1, 1)`` is not Hurwitz (and
    is refused), so the default is a triple pole at -5, ``c = (125, 75, 15)``.

    Args:
        nominal_params: the controller's model (default: Table 1's nominal values).
        c: ``(c1, c2, c3)`` ``(3,)`` or ``(3, 2)``.
        k1, k2: super-twisting gains, scalars or ``(2,)``.
        lam: reaching-law exponent (the exoskeleton paper's lambda; not the arm paper's surface slope).
        smooth_width: 0 for the exact law, > 0 for the smooth surrogate used while tuning.
    """
    params = ExoskeletonParams() if nominal_params is None else nominal_params
    return SlidingModeController(
        FourthOrderSurface(params=params, c=c),
        # smooth_width 0 means the exact law (None): smooth_sig with width 0 is NaN at s = 0 exactly.
        SuperTwisting(k1=k1, k2=k2, lam=lam,
                      smooth_width=None if isinstance(smooth_width, (int, float)) and smooth_width == 0 else smooth_width),
    )
