"""Gradient estimators for a design objective evaluated over a batch of realisations.

* :func:`zeroth_order_grad` — antithetic Gaussian randomised smoothing (Nesterov & Spokoiny 2017; the
  antithetic pairs cancel the even part of the objective's expansion): with ``eps_p ~ N(0, I)``,
  ``g = mean_p (J(theta + s eps_p) - J(theta - s eps_p)) / (2 s) eps_p`` is an unbiased estimate of the gradient of
  the smoothed objective ``E J(theta + s eps)`` (for a quadratic ``J``: of ``J`` itself). All ``2 P`` perturbed
  designs are evaluated in one vmapped batch on the same realisations (common random numbers), and only forward
  rollouts are needed, so it runs on the fast forward engine and sees the tracking-loss indicator and the nonsmooth
  law itself. The directions are i.i.d. Gaussian or orthogonal (:func:`directions`).
* :func:`pathwise_grad` — the per-realisation Jacobian of the (smoothed-law) losses by ``jax.jacfwd`` (memory flat
  in the horizon for a handful of parameters), aggregated robustly by :func:`robust_rows`. Why robust: on
  realisations that lose track, differentiating the long chaotic rollout gives per-realisation gradients many
  orders of magnitude above the typical ones (measured on this arm: median ~1e-2, worst 1e24-1e33, while finite
  differences of the same objective are O(1e2); Metz et al. 2021, "Gradients are not all you need"). Those rows
  carry no information about the objective's slope and would set the step alone; rows that are non-finite or whose
  norm exceeds ``ratio`` times the median row norm are dropped and the rest averaged with the objective's weights
  (renormalised). The dropped share is reported.
* :func:`mixed_grad` — per coordinate, the inverse-variance combination of the two (in the spirit of Suh et al.
  2022's alpha-order estimator): ``g = (v_z g_p + v_p g_z) / (v_z + v_p)``, each variance estimated from its own
  per-pair / per-row spread.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["directions", "zeroth_order_grad", "pathwise_grad", "robust_rows", "mixed_grad"]


def directions(key, n_pairs, dim, dtype, kind="gaussian"):
    """``(n_pairs, dim)`` perturbation directions with ``E[eps eps^T] = I`` per row: ``"gaussian"`` i.i.d.
    ``N(0, I)``; ``"orthogonal"`` blocks of mutually orthogonal rows of norm ``sqrt(dim)`` (the orthogonal-ES
    estimator of Choromanski et al., ICML 2018, "Structured evolution with compact architectures for scalable
    policy optimization"): each row is uniform on that sphere, so the estimate stays unbiased, and no two rows of a
    block probe the same direction, which lowers its variance when ``n_pairs`` is comparable to ``dim``."""
    if kind == "gaussian":
        return jax.random.normal(key, (n_pairs, dim), dtype)
    if kind != "orthogonal":
        raise ValueError(f"zeroth_order_grad: `directions` must be 'gaussian' or 'orthogonal', got {kind!r}.")
    blocks = []
    for b in range(-(-n_pairs // dim)):
        g = jax.random.normal(jax.random.fold_in(key, b), (dim, dim), dtype)
        q, r = jnp.linalg.qr(g)
        q = q * jnp.sign(jnp.diagonal(r))[None, :]  # Haar-distributed (Mezzadri 2007)
        blocks.append(q.T * jnp.sqrt(jnp.asarray(dim, dtype)))
    return jnp.concatenate(blocks)[:n_pairs]


def zeroth_order_grad(f_batch, theta, key, *, sigma=0.1, n_pairs=8, center=True, kind="gaussian"):
    """``(g, var, info)``: antithetic smoothing estimate of the gradient of ``f_batch`` at ``theta``.

    ``f_batch(thetas (m, P)) -> (m,)`` (or ``((m,), aux)``) evaluates designs on shared realisations. ``var`` is the
    per-coordinate variance of the estimate (spread over pairs / n_pairs). ``info["f_center"]`` is ``f(theta)`` when
    ``center`` (evaluated in the same batch), and ``info["f_pairs"]`` the ``(n_pairs, 2)`` values. ``kind``: the
    directions (:func:`directions`)."""
    eps = directions(key, n_pairs, theta.shape[0], theta.dtype, kind)
    pts = jnp.concatenate([theta + sigma * eps, theta - sigma * eps] + ([theta[None]] if center else []))
    f = f_batch(pts)
    aux = None
    if isinstance(f, tuple):
        f, aux = f
    fp, fm = f[:n_pairs], f[n_pairs:2 * n_pairs]
    terms = ((fp - fm) / (2 * sigma))[:, None] * eps
    g = terms.mean(0)
    var = terms.var(0) / n_pairs
    info = {"f_pairs": jnp.stack([fp, fm], 1), "f_center": f[-1] if center else jnp.nan,
            "aux_center": None if (aux is None or not center) else jax.tree_util.tree_map(lambda a: a[-1], aux)}
    return g, var, info


def robust_rows(jac, weights, *, ratio=100.0):
    """``(g, var, dropped_fraction)``: ``sum_i w_i J_i`` over the rows kept (finite, norm <= ratio x median norm),
    weights renormalised to the original total."""
    norms = jnp.sqrt(jnp.sum(jnp.where(jnp.isfinite(jac), jac, 0.0) ** 2, axis=1))
    finite = jnp.all(jnp.isfinite(jac), axis=1)
    med = jnp.nanmedian(jnp.where(finite, norms, jnp.nan))
    keep = finite & (norms <= ratio * med)
    wk = jnp.where(keep, weights, 0.0)
    scale = jnp.sum(weights) / jnp.maximum(jnp.sum(wk), 1e-300)
    jk = jnp.where(keep[:, None], jac, 0.0)
    g = scale * jnp.sum(wk[:, None] * jk, 0)
    # variance of the weighted mean from the kept rows' spread
    nk = jnp.maximum(jnp.sum(keep), 1)
    mean_row = jnp.sum(jk, 0) / nk
    var = jnp.sum(jnp.where(keep[:, None], (jk - mean_row) ** 2, 0.0), 0) / nk * jnp.sum(weights) ** 2 / nk
    return g, var, 1.0 - jnp.mean(keep)


def pathwise_grad(value_fn, theta, combine, *, ratio=100.0):
    """``(g, var, info)``: ``value_fn(theta) -> (K,)`` values (differentiable: the smoothed law), and
    ``combine(values, jac (K, P)) -> (rows (B, P), weights (B,), info)`` the per-realisation gradient rows and the
    objective's weight of each (mean: ``1/B``; CVaR: the tail rows'). The Jacobian is taken in forward mode
    (``jax.jvp`` per parameter, vmapped: memory flat in the horizon); the rows are aggregated by
    :func:`robust_rows`."""
    values, jac = _value_and_jacfwd(value_fn, theta)
    rows, weights, info = combine(values, jac)
    g, var, dropped = robust_rows(rows, weights, ratio=ratio)
    norms = jnp.sqrt(jnp.sum(jnp.where(jnp.isfinite(rows), rows, 0.0) ** 2, 1))
    return g, var, {**info, "dropped": dropped, "row_norms": norms, "rows": rows}


def _value_and_jacfwd(f, x):
    def pushfwd(v):
        return jax.jvp(f, (x,), (v,))

    basis = jnp.eye(x.shape[0], dtype=x.dtype)
    y, jt = jax.vmap(pushfwd, out_axes=(None, 1))(basis)
    return y, jt


def mixed_grad(g_zo, var_zo, g_path, var_path):
    """Per-coordinate inverse-variance combination; falls back to the zeroth-order estimate where the pathwise one
    is not finite."""
    ok = jnp.isfinite(g_path) & jnp.isfinite(var_path)
    vz, vp = jnp.maximum(var_zo, 1e-30), jnp.where(ok, jnp.maximum(var_path, 1e-30), jnp.inf)
    w_path = jnp.where(ok, vz / (vz + vp), 0.0)
    return w_path * jnp.where(ok, g_path, 0.0) + (1 - w_path) * g_zo
