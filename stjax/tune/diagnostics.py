"""Diagnostics of the pathwise gradient of the tuning objective against the horizon.

For one design and one batch of realisations, at each horizon ``T``: the per-realisation pathwise gradient rows of
the smoothed objective (forward mode, :func:`stjax.tune.tuner.pathwise_objective_grad`), their norms (median,
max), the share of *exploding* rows (non-finite, or above ``ratio`` times the median norm: the rows the robust
aggregation drops), the norm and the per-coordinate variance of the batch gradient, plainly averaged and robustly
aggregated, and the agreement of both with central finite differences of the *same* smoothed objective on the
same realisations (cosine similarity and relative error). Differentiating a long rollout of a system that can lose
track is the known failure of pathwise gradients (Metz et al. 2021, "Gradients are not all you need"; Suh et al.
2022, "Do differentiable simulators give better policy gradients?"); these numbers show where it sets in here.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["gradient_diagnostics", "finite_difference_grad", "arm_gradient_diagnostics"]


def finite_difference_grad(prob, raw, keys, *, width, h=1e-4):
    """Central finite differences of the smoothed objective (tracking-loss indicator off, as the pathwise estimator
    sees it) in every raw coordinate, all ``2 P`` designs in one batched rollout on the same realisations."""
    from .objective import objective_from_metrics

    P = raw.shape[0]
    E = jnp.eye(P, dtype=raw.dtype) * h
    pts = jnp.concatenate([raw + E, raw - E])
    m, s = prob.rollouts(pts, keys, smooth_width=width)
    f = objective_from_metrics(m, s, prob.objective.weights, with_lost=False) + prob.objective.offset
    return (f[:P] - f[P:]) / (2 * h)


def _cos(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return float("nan")
    return float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300))


def gradient_diagnostics(prob, raw, keys, horizons, *, width=0.05, ratio=100.0, h=1e-4) -> list:
    """One dict per horizon (module docstring) for the :class:`~stjax.tune.TuningProblem` ``prob``, whose horizon is
    replaced by each ``horizons`` entry. (The tuner is imported here, not at ``import stjax``.)"""
    from .tuner import pathwise_objective_grad

    out = []
    for T in horizons:
        p = prob.replace(horizon=float(T), transient_s=min(5.0, float(T) / 2))  # the arm's training rule
        t0 = time.perf_counter()
        g_rob, var_rob, info = jax.jit(lambda r: pathwise_objective_grad(p, r, keys, jnp.asarray(width), ratio))(raw)
        rows = np.asarray(info["rows"])
        t_path = time.perf_counter() - t0
        t0 = time.perf_counter()
        g_fd = np.asarray(jax.jit(lambda r: finite_difference_grad(p, r, keys, width=width, h=h))(raw))
        t_fd = time.perf_counter() - t0
        norms = np.asarray(info["row_norms"])
        finite = np.all(np.isfinite(rows), 1)
        g_mean = rows.mean(0) if finite.all() else np.full(rows.shape[1], np.nan)
        fin_rows = rows[finite]
        out.append({
            "horizon_s": float(T), "batch": int(keys.shape[0]), "smooth_width": float(width),
            "row_norm_median": float(np.median(norms[finite])) if finite.any() else float("nan"),
            "row_norm_max": float(np.max(norms)) if finite.any() else float("nan"),
            "exploding_fraction": float(info["dropped"]),
            "nonfinite_fraction": float(1 - finite.mean()),
            "grad_norm_mean": float(np.linalg.norm(g_mean)),
            "grad_norm_robust": float(np.linalg.norm(np.asarray(g_rob))),
            "grad_var_mean": float(np.sum(fin_rows.var(0)) / max(len(fin_rows), 1)) if len(fin_rows) else float("nan"),
            "grad_var_robust": float(np.sum(np.asarray(var_rob))),
            "fd_norm": float(np.linalg.norm(g_fd)),
            "cos_fd_mean": _cos(g_mean, g_fd), "cos_fd_robust": _cos(g_rob, g_fd),
            "relerr_fd_mean": float(np.linalg.norm(g_mean - g_fd) / max(np.linalg.norm(g_fd), 1e-300)),
            "relerr_fd_robust": float(np.linalg.norm(np.asarray(g_rob) - g_fd) / max(np.linalg.norm(g_fd), 1e-300)),
            "objective": float(info["objective"]),
            "wall_s_pathwise": t_path, "wall_s_fd": t_fd,
            "dtype": str(np.asarray(raw).dtype),
        })
    return out


def arm_gradient_diagnostics(horizons=(0.25, 0.5, 1.0, 2.0, 4.0, 8.0), *, gains=None, margin=2.0, slope=20.0,
                             batch=32, width=0.05, torque_limit=2.5, seed=0, ratio=100.0, h=None) -> dict:
    """:func:`gradient_diagnostics` for the arm's super-twisting design on the random-phase family at
    ``torque_limit``: the design ``gains`` (``{"k1", "k2", "surface_slope"}`` per joint, inside the Seeber-Horn
    region of the family's worst-case L) or else the hand point ``(margin, slope)``; ``batch`` realisations drawn
    from ``PRNGKey(seed)``. Runs in the dtype JAX is configured for (float64 with ``jax_enable_x64``); the finite
    difference step ``h`` defaults to ``1e-4`` (float64) or ``1e-2`` (float32) in raw coordinates."""
    from .cli import DEFAULTS
    from .params import arm_st_to_raw
    from .run import arm_problem

    prob = arm_problem({**DEFAULTS["arm-st"], "torque_limit": float(torque_limit), "L_samples": 0,
                        "w_chattering": 0.01, "train_horizon_s": 3.0}, "st").replace(backend="auto")
    L = prob.info["L"]
    if gains is None:
        gains = {"k1": 1.5 * np.sqrt(margin * L), "k2": 1.1 * margin * L, "surface_slope": slope}
    raw = jnp.asarray(arm_st_to_raw(gains["k1"], gains["k2"], gains["surface_slope"], L), jnp.zeros(()).dtype)
    keys = jax.random.split(jax.random.PRNGKey(int(seed)), int(batch))
    f64 = raw.dtype == jnp.float64
    rows = gradient_diagnostics(prob, raw, keys, horizons, width=width, ratio=ratio,
                                h=(1e-4 if f64 else 1e-2) if h is None else h)
    return {"rows": rows, "gains": {k: np.broadcast_to(np.asarray(v, np.float64), (4,)).tolist()
                                    for k, v in gains.items()},
            "L": L.tolist(), "torque_limit": float(torque_limit), "seed": int(seed), "dtype": str(raw.dtype),
            "device": str(jax.devices()[0])}
