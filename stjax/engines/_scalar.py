"""Trace-time scalar algebra for the batch engines, and a vectorisable sincos.

A "scalar" is a Python float (a structural constant, folded at trace time: exact for finite values), a 0-d array
(shared by the batch) or a ``(batch,)`` array (or one joint's registers inside the GPU kernel).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..disturbances.base import CosineForm, PulseForm, ZeroForm

__all__ = ["poly_sincos"]


def _is0(x):
    return isinstance(x, (int, float)) and x == 0


def _is1(x):
    return isinstance(x, (int, float)) and x == 1


def _mul(a, b):
    if _is0(a) or _is0(b):
        return 0.0
    if _is1(a):
        return b
    if _is1(b):
        return a
    return a * b


def _add(a, b):
    if _is0(a):
        return b
    if _is0(b):
        return a
    return a + b


def _sub(a, b):
    if _is0(b):
        return a
    if _is0(a):
        return -b
    return a - b


def _sum(*xs):
    out = 0.0
    for x in xs:
        out = _add(out, x)
    return out


def _vadd(u, v):
    return tuple(_add(a, b) for a, b in zip(u, v))


def _vsub(u, v):
    return tuple(_sub(a, b) for a, b in zip(u, v))


def _vscale(s, v):
    return tuple(_mul(s, a) for a in v)


def _dot(u, v):
    return _sum(*(_mul(a, b) for a, b in zip(u, v)))


def _cross(u, v):
    return (
        _sub(_mul(u[1], v[2]), _mul(u[2], v[1])),
        _sub(_mul(u[2], v[0]), _mul(u[0], v[2])),
        _sub(_mul(u[0], v[1]), _mul(u[1], v[0])),
    )


def _matvec(R, v):
    return tuple(_dot(row, v) for row in R)


def _matmul(A, B):
    cols = tuple(tuple(B[k][j] for k in range(3)) for j in range(3))
    return tuple(tuple(_dot(A[i], cols[j]) for j in range(3)) for i in range(3))



# --------------------------------------------------------------------------------------------------------------
# A vectorisable sincos. XLA:CPU calls a scalar libm routine per element for float64 sin and cos (~6 ns each on
# the 2-core Xeon of the project's CPU runs); this is a Cody-Waite reduction by pi/2 and the fdlibm (float64) or
# Cephes (float32) kernel polynomials on [-pi/4, pi/4], pure element-wise jnp, so XLA fuses and vectorises it, and
# one reduction serves both the sine and the cosine.
#
# Accuracy (tests/test_fast_arm_tricks.py): float64 within ~2 ulp of the exact values for |x| <= 2**20 * pi/2
# (~1.6e6), float32 within ~2 ulp for |x| <= 2**13 * pi/2 (~1.3e4), the ranges where the split of pi/2 below is
# exact (jnp.sin / jnp.cos are within 0.5 ulp). The loop sees joint angles up to the state bound (1e3 by default) plus
# the DH offsets, and disturbance phases omega t + q_gain q + qd_gain qd + phase, i.e. well inside both ranges for
# horizons up to ~1e5 s (float64; ~1e3 s in float32). Beyond the range the error grows with |x| (it is still a smooth 1-periodic-ish
# approximation, not garbage, but no longer ulp-accurate): use ``sincos="lib"`` there.

# pi/2 in four parts (fdlibm's pio2_1, pio2_2, pio2_3, pio2_3t: 33 + 33 + 33 + 53 bits; float32: 11 + 11 + 11 + 24
# bits), so that k * P1, k * P2, k * P3 are exact for |k| < 2**20 (float64) or 2**13 (float32) and, by Sterbenz,
# so are the subtractions near a multiple of pi/2; the tail of pi/2 left out is ~1e-47 (float64) or ~8e-20.
_PIO2_F64 = (1.57079632673412561417e+00, 6.07710050630396597660e-11, 2.02226624871116645580e-21,
             8.47842766036889956997e-32)
_S_F64 = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
          2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C_F64 = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
          -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
_PIO2_F32 = (1.5703125, 4.837512969970703e-4, 7.549533620476723e-08, 2.5633440682570896e-12)
_S_F32 = (-1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4)
_C_F32 = (4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5)


def _horner(z, coefs):
    acc = coefs[-1]
    for c in reversed(coefs[:-1]):
        acc = c + z * acc
    return acc


def poly_sincos(x, nearest=jnp.round):
    """``(sin x, cos x)`` of a float array by one shared argument reduction and two polynomials (see above for the
    accuracy and range). Differentiable (the reduction's integer part has zero derivative). ``nearest``: the
    rounding to an integer of the reduction (``jnp.round``; the GPU kernel passes ``floor(v + 1/2)``, since
    Triton has no round: the two differ only at exact ties, where either is a valid reduction)."""
    x = jnp.asarray(x)
    f32 = x.dtype == jnp.float32
    p1, p2, p3, p4 = _PIO2_F32 if f32 else _PIO2_F64
    k = nearest(x * (2.0 / np.pi))
    r = (((x - k * p1) - k * p2) - k * p3) - k * p4
    z = r * r
    if f32:
        s = r + (r * z) * _horner(z, _S_F32)
        c = (1.0 - 0.5 * z) + (z * z) * _horner(z, _C_F32)
    else:
        s = r + (r * z) * _horner(z, _S_F64)
        pc = z * _horner(z, _C_F64)
        hz = 0.5 * z
        w = 1.0 - hz
        c = w + (((1.0 - w) - hz) + z * pc)  # fdlibm's __kernel_cos: 1 - z/2 without losing its low bits
    q = jax.lax.stop_gradient(k).astype(jnp.int32)
    swap = (q & 1) == 1
    sn = jnp.where(swap, c, s)
    cn = jnp.where(swap, s, c)
    sn = jnp.where((q & 2) == 2, -sn, sn)
    cn = jnp.where(((q + 1) & 2) == 2, -cn, cn)
    return sn, cn


def _floor_half(v):
    return jnp.floor(v + 0.5)


def _sincos(t, mode):
    """``(cos t, sin t)`` (the order _kinematics uses) by ``mode``: "lib" (jnp.cos, jnp.sin), "poly" or "poly-floor"
    (:func:`poly_sincos` rounding by ``floor(v + 1/2)``, for Triton)."""
    if mode in ("poly", "poly-floor") and jnp.ndim(t) > 0:
        sn, cn = poly_sincos(t, jnp.round if mode == "poly" else _floor_half)
        return cn, sn
    return jnp.cos(t), jnp.sin(t)



# The fields of a closed cosine form (stjax.disturbances.base.CosineForm), in the order cosine_disturbance takes them.
COSINE_FIELDS = CosineForm._fields


def _closed_form(disturbance):
    own = getattr(disturbance, "closed_form", None)
    return own() if callable(own) else None


def disturbance_form(disturbance, abstract=False):
    """The closed form a disturbance states (``disturbance.closed_form()``: a :class:`ZeroForm`, a
    :class:`CosineForm` or a :class:`PulseForm` over one of them), or ``None``. ``abstract``: traced abstractly
    (``equinox.filter_eval_shape``: which form, not its values), so that it also answers for a disturbance of shapes
    only (what :func:`stjax.monte_carlo` asks the engines about) whose form computes with its fields."""
    form = eqx.filter_eval_shape(_closed_form, disturbance) if abstract else _closed_form(disturbance)
    if isinstance(form, PulseForm) and not isinstance(form.base, (ZeroForm, CosineForm)):
        return None
    return form if isinstance(form, (ZeroForm, CosineForm, PulseForm)) else None


def cosine_disturbance(p, t, q, qd, sincos):
    """The cosine form's ``F_i = -amplitude_i cos(omega_i t + q_gain_i q_i + qd_gain_i qd_i + phase_i)`` per joint
    over scalar lists (:class:`stjax.CosineStateDisturbance`'s own expression, in the same order, with the engine's
    cosine): ``p`` maps each of :data:`COSINE_FIELDS` to a sequence of per-joint values. Both batch engines call
    this."""
    return [-p["amplitude"][i] * _sincos(p["omega"][i] * t + p["q_gain"][i] * q[i] + p["qd_gain"][i] * qd[i]
                                         + p["phase"][i], sincos)[0] for i in range(len(q))]
