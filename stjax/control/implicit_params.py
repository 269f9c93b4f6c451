"""The certified parameterisation of the implicit super-twisting law, for tuners.

Seeber & Andritsch, Automatica 173 (2025) 112027, eq. 15: the proper implicit law (:func:`stjax.implicit_st_step`)
reaches ``|sigma| <= L T^2`` in finitely many steps if ``k2 > L`` and ``k1 > sqrt(k2 + L)``. That is the same
region of ``(k1, k2)`` as Seeber & Horn (2017) for the continuous-time law, so the map is the one the tuner uses for
the explicit law (``stjax.tune.params.seeber_region``), with the same floor and clip, restated here so that the
control layer does not import the tuner: ``k2 = L (1 + f + exp(a))``, ``k1 = sqrt(k2 + L) (1 + f + exp(b))``,
``f = 1e-3``, raw values clipped to ``[-30, 30]``. Every raw ``(a, b)`` is strictly inside the region for that ``L``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["implicit_st_region", "implicit_st_region_inv", "IMPLICIT_REGION_FLOOR"]

IMPLICIT_REGION_FLOOR = 1e-3  # relative margin kept from the boundary (rounding never lands on the strict boundary)
_RAW_CLIP = 30.0  # exp(30) ~ 1e13: finite in float32


def _exp(x):
    return jnp.exp(jnp.clip(x, -_RAW_CLIP, _RAW_CLIP))


def implicit_st_region(a, b, L):
    """``(k1, k2)`` strictly inside eq. 15's region (``k2 > L``, ``k1 > sqrt(k2 + L)``) for the bound ``L``, from
    unconstrained raw ``(a, b)`` (element-wise, differentiable)."""
    k2 = L * (1.0 + IMPLICIT_REGION_FLOOR + _exp(a))
    k1 = jnp.sqrt(k2 + L) * (1.0 + IMPLICIT_REGION_FLOOR + _exp(b))
    return k1, k2


def implicit_st_region_inv(k1, k2, L):
    """Raw ``(a, b)`` of gains inside the region (NumPy, float64); a ``ValueError`` if some gain is on or outside it
    or within the floor of its boundary (no raw value maps there)."""
    k1, k2, L = (np.asarray(v, np.float64) for v in (k1, k2, L))
    ra = k2 / L - 1.0 - IMPLICIT_REGION_FLOOR
    rb = k1 / np.sqrt(k2 + L) - 1.0 - IMPLICIT_REGION_FLOOR
    if np.any(ra <= 0) or np.any(rb <= 0):
        raise ValueError(f"implicit_st_region_inv: gains outside eq. 15's region (Seeber & Andritsch 2025) for L = "
                         f"{L.tolist()}: k2/L - 1 - floor = {np.round(ra, 4).tolist()}, k1/sqrt(k2+L) - 1 - floor = "
                         f"{np.round(rb, 4).tolist()} (floor {IMPLICIT_REGION_FLOOR}).")
    return np.log(ra), np.log(rb)
