"""float32's resolution of the joint angles against the tracking errors a batch of closed loops reached.

A float32 joint angle of order 1 rad is represented to ``eps32 = 1.19e-7`` rad (the spacing of float32 numbers in
[1, 2); half that in [0.5, 1)). The loop computes ``e = q_ref - q`` from two such numbers and advances ``q`` by RK4
increments of ``dt qd``, so each step's error carries rounding of that order, which the sliding-mode law then acts
on. A loop whose error after the transient is far above ``eps32`` rad does not see it; a tuned design holds its
error at 1e-6 to 1e-5 rad, a few to a few hundred spacings, where float32 moves the late error and the chattering
by tens of percent (docs/precision.md has the measured figures).

The check is made on the results, not a priori: the gains alone do not say how small the error gets (that depends
on the disturbance family, the horizon and the torque limit), while the batch's own late error does. It reads
``max_abs_error_after_transient`` (the max over joints, the median over the realisations whose metrics are valid)
and compares it with ``RESOLUTION_FACTOR * eps32`` rad, the joint angles taken to be of order 1 rad (the arm's task
spans about +-1.5 rad). It runs only where the results are concrete float32 arrays (not inside ``jit``, ``vmap`` or
``grad``, where values are not known), and warns once per process: a float32 Monte Carlo study calls the engines
many times, and one warning says what is needed.
"""

from __future__ import annotations

import warnings

import jax
import numpy as np

__all__ = ["PrecisionWarning", "RESOLUTION_FACTOR", "EPS32", "late_error_level", "warn_if_below_resolution"]

EPS32 = float(np.finfo(np.float32).eps)  # float32's spacing at 1 [rad]
# Warn where the median late error is below this many spacings (docs/precision.md: where float32's figures move by
# more than a few percent on the measured designs).
RESOLUTION_FACTOR = 1000.0
_FAILED = (1, 2)  # stjax.Status.NONFINITE, stjax.Status.BOUND: their metrics cover only the time before the failure
_once = {"warned": False}


class PrecisionWarning(UserWarning):
    """A float32 run whose tracking errors sit near float32's resolution of the joint angles."""


def late_error_level(metrics: dict, status):
    """The median over valid realisations of the max-over-joints error after the transient [rad] (NaN where no
    sample lies after the transient or no realisation is valid)."""
    late = np.asarray(metrics["max_abs_error_after_transient"], np.float64)  # (batch, n_dof): small, on the host
    per = late.max(axis=-1) if late.ndim > 1 else late
    per = per[~np.isin(np.asarray(status), _FAILED)]
    return float(np.median(per)) if per.size and not np.all(np.isnan(per)) else float("nan")


def warn_if_below_resolution(result):
    """``result`` (a :class:`stjax.Solution` of a batch or a :class:`stjax.MonteCarloResult`) unchanged; warns once
    per process (:class:`PrecisionWarning`) if it is a float32 run whose late error is below ``RESOLUTION_FACTOR``
    float32 spacings of a 1 rad angle."""
    if _once["warned"]:
        return result
    metrics = getattr(result, "metrics", None)
    late = metrics.get("max_abs_error_after_transient") if isinstance(metrics, dict) else None
    if late is None or isinstance(late, jax.core.Tracer) or isinstance(result.status, jax.core.Tracer):
        return result
    if np.dtype(late.dtype) != np.float32 or np.ndim(late) == 0 or not getattr(late, "is_fully_addressable", True):
        return result  # float64, one realisation, or an array spread over hosts (not readable here)
    level = late_error_level(metrics, result.status)
    if level < RESOLUTION_FACTOR * EPS32:
        _once["warned"] = True
        warnings.warn(
            f"stjax: a float32 run whose tracking error after the transient (median {level:.2g} rad) is within "
            f"{RESOLUTION_FACTOR:g} x float32's spacing of a 1 rad joint angle ({EPS32:.2g} rad): rounding moves "
            f"such a loop's late error and chattering by tens of percent (docs/precision.md). Use float64 "
            f"(jax.config.update('jax_enable_x64', True) and float64 inputs). Shown once per process.",
            PrecisionWarning, stacklevel=3)
    return result
