"""The certificate of the proper implicit super-twisting law (:func:`stjax.implicit_st_step`).

Seeber & Andritsch, Automatica 173 (2025) 112027, eq. 15: for the sampled channel ``x[k+1] = x[k] + T u[k] +
T w[k]`` with ``|w[k+1] - w[k]| <= L T`` (``|w'| <= L``), the implicit law with ``k2 > L`` and ``k1 > sqrt(k2 + L)``
reaches, after finitely many steps, ``x[k] = T (w[k-1] - w[k-2])``: ``|x| <= L T^2``, the best worst case any causal
sampled controller can guarantee. The inequality is Seeber & Horn's (2017) for the continuous-time law; the guarantee
is a different one (discrete time, every ``T``). The conditions of the conditioned (saturated) form (eq. 19) were not
recovered.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["SEEBER_ANDRITSCH_2025", "seeber_andritsch_2025_implicit", "implicit_st_accuracy"]

SEEBER_ANDRITSCH_2025 = (
    "R. Seeber and B. Andritsch, 'Proper implicit discretization of the super-twisting controller -- without and "
    "with actuator saturation', Automatica 173 (2025) 112027 (arXiv 2406.16094), eq. 15"
)


def seeber_andritsch_2025_implicit(k1, k2, L):
    """Eq. 15 (element-wise): ``k2 > L`` and ``k1 > sqrt(k2 + L)``; sufficient for the implicit law's finite-step
    convergence to ``|x| <= L T^2``."""
    k1, k2, L = jnp.asarray(k1), jnp.asarray(k2), jnp.asarray(L)
    return (k2 > L) & (k1 > jnp.sqrt(k2 + L))


def implicit_st_accuracy(L, T):
    """The implicit law's worst-case accuracy ``L T^2`` once converged (element-wise)."""
    return jnp.asarray(L) * jnp.asarray(T) ** 2
