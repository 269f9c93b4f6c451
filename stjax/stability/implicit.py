"""The certificate of the proper implicit super-twisting law (:func:`stjax.implicit_st_step`).

Seeber & Andritsch, Automatica 173 (2025) 112027, eq. 15: for the sampled channel ``x[k+1] = x[k] + T u[k] +
T w[k]`` with ``|w[k+1] - w[k]| <= L T`` (``|w'| <= L``), the implicit law with ``k2 > L`` and ``k1 > sqrt(k2 + L)``
reaches, after finitely many steps, ``x[k] = T (w[k-1] - w[k-2])``: ``|x| <= L T^2``, the best worst case any causal
sampled controller can guarantee. The inequality is Seeber & Horn's (2017) for the continuous-time law; the guarantee
is a different one (discrete time, every ``T``). The conditions of the conditioned (saturated) form (eq. 19) were not
recovered.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..control.implicit import implicit_st_step

__all__ = ["SEEBER_ANDRITSCH_2025", "seeber_andritsch_2025_implicit", "implicit_st_accuracy",
           "implicit_st_perturbation"]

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


@jax.jit
def implicit_st_perturbation(x, k1, k2, T, v0=0.0):
    """The lumped perturbation that a recorded run of the implicit law implies, through the sampled channel
    ``x[k+1] = x[k] + T (u[k] + w[k])``.

    The law is replayed on ``x`` from ``v[0] = v0``: ``(u[k], v[k+1]) = implicit_st_step(x[k], v[k], k1, k2, T)``;
    then ``w[k] = (x[k+1] - x[k]) / T - u[k]``. On a plant (the arm: ``x`` the recorded sigma at the samples) this
    ``w[k]`` is the sample average of everything that moves sigma besides the law's input -- the disturbance, the
    model mismatch and the plant's motion between samples under the held torque -- so eq. 15's guarantee applies to
    it with ``L_hat = max |w[k+1] - w[k]| / T``.

    Args:
        x: ``(N, ...)`` the channel variable at the samples (time on the leading axis).
        k1, k2: the law's gains (broadcast against ``x[0]``).
        T: the sampling period [s].
        v0: the integrator at the first sample (the controllers start at 0).

    Returns:
        ``(w, u, v)``: ``w`` ``(N - 1, ...)``, ``u`` and ``v`` ``(N, ...)`` (``v[k]`` the integrator at sample ``k``).
    """
    x = jnp.asarray(x)

    def step(v, xk):
        u, v_next = implicit_st_step(xk, v, k1, k2, T)
        return v_next, (u, v)

    v0 = jnp.broadcast_to(jnp.asarray(v0, x.dtype), x.shape[1:])
    _, (u, v) = jax.lax.scan(step, v0, x)
    w = (x[1:] - x[:-1]) / T - u[:-1]
    return w, u, v
