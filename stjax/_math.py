"""Gradient-safe nonsmooth primitives.

Every sliding-mode law is built from ``sign(x)`` and the signed power
``sig(x, p) = |x|^p sign(x)`` (written ``⌈x⌋^p`` in the literature, e.g. Moreno & Osorio 2012).
Their textbook forms have derivatives that are zero almost everywhere (sign) or infinite at 0
(``|x|^p`` for ``p < 1``), and ``jnp.abs(x) ** p`` even yields NaN gradients at ``x = 0``. The functions
here fix one convention per primitive:

* :func:`sign` has derivative 0 everywhere (the derivative of the exact discontinuous law);
* :func:`sig` uses the "double where" trick so that its derivative at 0 is 0 rather than NaN, and is exact
  elsewhere (``p |x|^(p-1)``);
* :func:`smooth_sign` and :func:`smooth_sig` are smooth surrogates with a width ``eps`` used while tuning
  (gradients flow through them), which reduce to the exact laws as ``eps -> 0``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["sign", "sig", "smooth_sign", "smooth_sig", "safe_norm", "st_powers", "super_twisting"]


def sign(x):
    """Element-wise sign with ``sign(0) = 0``; derivative 0 everywhere."""
    return jax.lax.stop_gradient(jnp.sign(x))


def sig(x, p):
    """Signed power ``|x|^p sign(x)`` with finite derivative everywhere.

    At ``x = 0`` the derivative is taken as 0 (for ``p < 1`` the true one is infinite). For ``p >= 1`` this
    is exact. ``p`` may be a traced array (the ISTSMC exponent is tuned).
    """
    x = jnp.asarray(x)
    nonzero = x != 0
    # Double where: the inner where keeps |x| away from 0 so the untaken branch has a finite derivative.
    ax = jnp.where(nonzero, jnp.abs(x), jnp.ones_like(x))
    return jnp.where(nonzero, jnp.sign(x) * ax**p, jnp.zeros_like(x))


def smooth_sign(x, eps):
    """Smooth surrogate of sign: ``x / sqrt(x^2 + eps^2)``; tends to sign(x) as eps -> 0."""
    return x / jnp.sqrt(x * x + eps * eps)


def smooth_sig(x, p, eps):
    """Smooth surrogate of ``|x|^p sign(x)``: ``x (x^2 + eps^2)^((p-1)/2)``; exact as eps -> 0."""
    return x * (x * x + eps * eps) ** ((p - 1.0) / 2.0)


@jax.custom_jvp
def _sqrt_sig(s):
    """``sign(s) sqrt(|s|)``: ``sig(s, 1/2)`` by ``sqrt``, with :func:`sig`'s derivative (0 at ``s = 0``, where
    ``sqrt``'s own gives 0 * inf = NaN: the loops start on the reference, at sigma = 0 exactly)."""
    return sign(s) * jnp.sqrt(jnp.abs(s))


@_sqrt_sig.defjvp
def _sqrt_sig_jvp(primals, tangents):
    (s,), (ds,) = primals, tangents
    nonzero = s != 0
    d = jnp.where(nonzero, 0.5 / jnp.sqrt(jnp.where(nonzero, jnp.abs(s), 1.0)), 0.0)
    return _sqrt_sig(s), d * ds


def st_powers(s, lam, width=None, classic=False):
    """The generalised super-twisting powers ``(sig(s, 1 + lam), sig(s, 1 + 2 lam))`` (Levant 1993; the
    exoskeleton paper's eqs. 6-9), or their smooth surrogates of ``width``. Element-wise: ``s`` may be a vector of
    joints, a batch-minor array or one joint's scalar, with ``lam`` and ``width`` broadcastable to it.

    ``classic=True`` takes the exponent as -1/2, decided before tracing: ``|s|^(1/2) sign(s)`` and ``sign(s)`` by
    ``sqrt`` and ``sign``, no ``pow`` (values only: its derivatives are not those w.r.t. ``lam``; the batch
    engines attach those of the ``pow`` form where they need them)."""
    p1, p2 = (0.5, 0.0) if classic else (1.0 + lam, 1.0 + 2.0 * lam)
    if width is not None:
        return smooth_sig(s, p1, width), smooth_sig(s, p2, width)
    if classic:
        return _sqrt_sig(s), sign(s)
    return sig(s, p1), sig(s, p2)


def super_twisting(z, s1, s2, k1, k2):
    """The super-twisting law from its powers (:func:`st_powers`): ``u = -k1 s1 + z``, ``dz/dt = -k2 s2``."""
    return -k1 * s1 + z, -k2 * s2


def safe_norm(x, axis=-1):
    """Euclidean norm whose gradient at 0 is 0 instead of NaN."""
    x = jnp.asarray(x)
    sq = jnp.sum(x * x, axis=axis)
    nonzero = sq > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0)
