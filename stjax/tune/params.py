"""Parameterisations that hold the design constraints by construction.

* Seeber region from a (per-joint) bound ``L`` (Seeber & Horn 2017: ``k2 > L`` and ``k1 > sqrt(k2 + L)``), in log
  space of the excess over the boundary: ``k2 = L (1 + f + exp(a))``, ``k1 = sqrt(k2 + L) (1 + f + exp(b))`` with a
  floor ``f = 1e-3`` (so that rounding never lands on the boundary). Every raw ``(a, b)`` is certified for that
  ``L``; a unit step in ``a`` scales the excess margin ``k2 / L - 1`` by ``e`` whatever its size.
* Positive quantities (the arm's surface slope, PD+ gains): ``x = floor + exp(c)`` (log scale: the slopes worth
  trying span two decades, and a fixed step in ``c`` is a fixed *ratio* of the slope).

Raw values are clipped to ``[-RAW_CLIP, RAW_CLIP]`` before ``exp`` (finite in float32 too); the floor keeps the
constraint strict however far a search goes.
* The exoskeleton paper's reaching-law exponent ``lam`` in ``(-1/2, 0)``: a scaled sigmoid.
* Hurwitz surfaces: by their negative real poles, ``p_i = -softplus(r_i)`` (coefficients via
  :func:`stjax.hurwitz_poles_to_coefficients`).

The arm's super-twisting design is one flat raw vector ``[a (n), b (n), c (n)]`` (per joint ``k2``, ``k1``,
``slope``): :func:`arm_st_from_raw` / :func:`arm_st_to_raw`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["softplus_inv", "seeber_region", "seeber_region_inv", "positive", "positive_inv", "exponent_in_range",
           "arm_st_from_raw", "arm_st_to_raw", "SLOPE_FLOOR"]

SLOPE_FLOOR = 0.1  # [1/s] the smallest surface slope the parameterisation can reach
# Relative margin kept from the Seeber-Horn boundary: without it exp underflows (a < -745 in float64, -104 in
# float32; here below -RAW_CLIP by the clip) towards k2 = L, the boundary that the strict inequality excludes.
REGION_FLOOR = 1e-3
RAW_CLIP = 30.0  # exp(30) ~ 1e13: finite in float32, far outside any useful gain


def _exp(x):
    return jnp.exp(jnp.clip(x, -RAW_CLIP, RAW_CLIP))


def _log(y):
    return np.log(np.asarray(y, np.float64))


def softplus_inv(y):
    """Inverse of softplus for ``y > 0`` (stable for large ``y``)."""
    y = jnp.asarray(y)
    return y + jnp.log(-jnp.expm1(-y))


def seeber_region(a, b, L):
    """``(k1, k2)`` strictly inside the Seeber-Horn region for ``L``, from unconstrained ``(a, b)``."""
    k2 = L * (1.0 + REGION_FLOOR + _exp(a))
    k1 = jnp.sqrt(k2 + L) * (1.0 + REGION_FLOOR + _exp(b))
    return k1, k2


def seeber_region_inv(k1, k2, L):
    """Raw ``(a, b)`` of gains inside the region; raises if a gain is on or outside it (no raw value maps there)."""
    k1, k2, L = (np.asarray(v, np.float64) for v in (k1, k2, L))
    ra = k2 / L - 1.0 - REGION_FLOOR
    rb = k1 / np.sqrt(k2 + L) - 1.0 - REGION_FLOOR
    if np.any(ra <= 0) or np.any(rb <= 0):
        raise ValueError(f"seeber_region_inv: gains outside the Seeber-Horn region for L = {L.tolist()}: "
                         f"k2/L - 1 = {np.round(ra, 4).tolist()}, k1/sqrt(k2+L) - 1 = {np.round(rb, 4).tolist()}.")
    return _log(ra), _log(rb)


def positive(c, floor=0.0):
    return floor + _exp(c)


def positive_inv(x, floor=0.0):
    x = np.asarray(x, np.float64)
    if np.any(x <= floor):
        raise ValueError(f"positive_inv: values must exceed {floor}, got {x.tolist()}.")
    return _log(x - floor)


def exponent_in_range(d):
    """``lam = -(f + (1 - 2 f) sigmoid(d)) / 2`` in ``(-1/2, 0)``, ``f = REGION_FLOOR`` (the sigmoid saturates)."""
    return -0.5 * (REGION_FLOOR + (1 - 2 * REGION_FLOOR) * jax.nn.sigmoid(d))


def arm_st_from_raw(raw, L):
    """``{"k1", "k2", "surface_slope"}`` (each ``(n,)``) from the raw vector ``[a, b, c]`` of length ``3 n``."""
    n = jnp.shape(L)[-1]
    a, b, c = raw[:n], raw[n:2 * n], raw[2 * n:]
    k1, k2 = seeber_region(a, b, L)
    return {"k1": k1, "k2": k2, "surface_slope": positive(c, SLOPE_FLOOR)}


def arm_st_to_raw(k1, k2, slope, L):
    """The raw vector of a certified design (inverse of :func:`arm_st_from_raw`)."""
    L = np.asarray(L, np.float64)
    n = L.shape[-1]
    bc = lambda v: np.broadcast_to(np.asarray(v, np.float64), (n,))  # noqa: E731
    a, b = seeber_region_inv(bc(k1), bc(k2), L)
    return jnp.concatenate([a, b, positive_inv(bc(slope), SLOPE_FLOOR)])
