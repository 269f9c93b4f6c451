"""Per-run metrics of the exoskeleton reproduction, computed on the host (NumPy) from recorded trajectories:
overshoot and settling for the step, steady-state / commutation error and recovery after the fault for the sine,
chattering as total variation per second and as high-frequency RMS."""

from __future__ import annotations

import math

import numpy as np

from .. import STATUS_NAMES
from ..metrics import LOST_TRACKING_BOUND, frozen_time
from .exo_setting import COMMUTATION_HALF_WINDOW, RECOVERY_BANDS, SINE_OMEGA, TRANSIENT

def json_float(x):
    """JSON-safe float / list (non-finite -> None)."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(a) if np.isfinite(a) else None
    return [json_float(v) for v in a]


def _valid_mask(t, fail_time):
    return t < fail_time  # samples before the failure (the simulator freezes a failed run)


def _recovery_time(t, e, fail_time, t_fault, band):
    """Per joint: time after ``t_fault`` until |e| stays below ``band`` to the end of the run [s].

    0 if |e| never leaves the band after the fault; None if the run failed or is still outside the band at the end.
    Resolution: one controller period (0.01 s).
    """
    if np.isfinite(fail_time):
        return [None, None]
    after = t >= t_fault - 1e-9
    out = []
    for j in range(e.shape[1]):
        bad = np.abs(e[after, j]) > band
        if not bad.any():
            out.append(0.0)
        elif bad[-1]:
            out.append(None)
        else:
            last = np.nonzero(bad)[0][-1]
            out.append(round(float(t[after][last + 1] - t_fault), 4))
    return out


def _tv_rate(t, tau, mask):
    """Total variation of tau per second over the masked samples [N m/s] (a chattering index)."""
    tt, y = t[mask], tau[mask]
    if len(tt) < 2:
        return [None] * tau.shape[1]
    return json_float(np.sum(np.abs(np.diff(y, axis=0)), axis=0) / (tt[-1] - tt[0]))


def _hf_rms(tau, mask, width=11):
    """RMS of tau minus its centred moving average over ``width`` samples (0.1 s): the high-frequency part."""
    y = tau[mask]
    if len(y) < 3 * width:
        return [None] * tau.shape[1]
    k = np.ones(width) / width
    smooth = np.stack([np.convolve(y[:, j], k, mode="same") for j in range(y.shape[1])], axis=1)
    h = width // 2
    return json_float(np.sqrt(np.mean((y - smooth)[h:-h] ** 2, axis=0)))


def _base_metrics(sol, *, controller, gains):
    m, tr = sol.metrics, sol.trajectory
    t = np.asarray(tr["t"])
    e = np.asarray(tr["q_ref"]) - np.asarray(tr["q"])
    tau = np.asarray(tr["tau"])
    fail_time = float(sol.fail_time)  # a failure's time, or when it lost track (the run then goes on)
    frozen = float(frozen_time(sol.status, sol.fail_time))
    status = STATUS_NAMES[int(sol.status)]
    valid = _valid_mask(t, frozen)
    after = valid & (t >= TRANSIENT)
    failed_before_transient = frozen <= TRANSIENT
    out = {
        "controller": controller,
        "gains": gains,
        "status": status,
        "fail_time_s": json_float(fail_time),
        "max_abs_error_after_4s": None if failed_before_transient else json_float(m["max_abs_error_after_transient"]),
        "iae_integral": json_float(m["iae_integral"]),
        "peak_torque": json_float(m["peak_torque"]),
        "chattering_index": json_float(m["chattering_index"]),
        "chattering_index_after_4s": _tv_rate(t, tau, after),
        "tau_hf_rms_after_4s": _hf_rms(tau, after),
        "max_abs_error": json_float(m["max_abs_error"]),
        "rms_torque": json_float(m["rms_torque"]),
        "reaching_time_s": json_float(m["reaching_time"]),
        "rms_error_after_4s": json_float(np.sqrt(np.mean(e[after] ** 2, axis=0))) if after.any() else [None, None],
    }
    if status == "lost_tracking":
        out["note"] = (f"lost track at t = {fail_time:.3g} s (|e| above {LOST_TRACKING_BOUND:g} rad after the "
                       f"transient); the run went on to the end and the metrics cover all of it")
    elif status != "ok":
        out["note"] = (f"run failed ({status}) at t = {fail_time:.3g} s; metrics cover only t < {fail_time:.3g} s"
                       + ("; no samples after 4 s, so max_abs_error_after_4s is null" if failed_before_transient
                          else ""))
    return out, t, e, tau, valid


def step_metrics(sol, *, controller, gains, target, joint=1):
    out, t, e, tau, valid = _base_metrics(sol, controller=controller, gains=gains)
    q = np.asarray(sol.trajectory["q"])[:, joint]
    amp = target
    if not np.isfinite(float(frozen_time(sol.status, sol.fail_time))):
        y = q / amp  # normalised response, 0 -> 1

        def settle(band):
            bad = np.abs(1.0 - y) > band
            return 0.0 if not bad.any() else (None if bad[-1] else float(t[np.nonzero(bad)[0][-1] + 1]))

        i10, i90 = np.argmax(y >= 0.1), np.argmax(y >= 0.9)
        out.update(
            overshoot_pct=json_float(max(0.0, (y.max() - 1.0) * 100.0)),
            peak_normalised=json_float(y.max()),
            rise_time_10_90_s=json_float(t[i90] - t[i10]) if y.max() >= 0.9 else None,
            time_to_track_2pct_s=settle(0.02),
            time_to_track_5pct_s=settle(0.05),
            steady_state_error=json_float(np.max(np.abs(e[t >= TRANSIENT]), axis=0)),
            max_abs_deviation_other_joint=json_float(np.max(np.abs(e[:, 1 - joint]))),
        )
    else:
        out.update(overshoot_pct=None, time_to_track_2pct_s=None, time_to_track_5pct_s=None,
                   steady_state_error=None,
                   max_excursion_before_failure_deg=json_float(np.degrees(np.max(np.abs(e[valid]), axis=0))))
    return out


def reversal_times(horizon):
    # q_r ~ sin(0.5 t) reverses direction where 0.5 t = pi/2 + n pi.
    return [float((math.pi / 2 + n * math.pi) / SINE_OMEGA) for n in range(10)
            if (math.pi / 2 + n * math.pi) / SINE_OMEGA < horizon]


def sine_metrics(sol, *, controller, gains, horizon, t_fault=None):
    out, t, e, tau, valid = _base_metrics(sol, controller=controller, gains=gains)
    after = valid & (t >= TRANSIENT)
    win = np.zeros_like(t, dtype=bool)
    for tr in reversal_times(horizon):
        win |= (t >= tr - COMMUTATION_HALF_WINDOW[0]) & (t <= tr + COMMUTATION_HALF_WINDOW[1])
    healthy_window = after if t_fault is None else after & (t < t_fault)
    out.update(
        steady_state_error=json_float(np.max(np.abs(e[healthy_window]), axis=0)) if healthy_window.any() else None,
        commutation_error=json_float(np.max(np.abs(e[win & valid]), axis=0)) if (win & valid).any() else None,
    )
    out["time_to_track_1e-3_s"] = json_float(_first_time_inside(t, e, valid, 1e-3, t_end=t_fault))
    if t_fault is not None:
        frozen = float(frozen_time(sol.status, sol.fail_time))
        pre = valid & (t >= TRANSIENT) & (t < t_fault)
        post = valid & (t >= t_fault)
        out["max_abs_error_4s_to_fault"] = json_float(np.max(np.abs(e[pre]), axis=0)) if pre.any() else None
        out["max_abs_error_after_fault"] = json_float(np.max(np.abs(e[post]), axis=0)) if post.any() else None
        out["time_of_peak_error_after_fault_s"] = (
            json_float(t[post][np.argmax(np.abs(e[post]), axis=0)]) if post.any() else None)
        out["recovery_time_s"] = _recovery_time(t, e, frozen, t_fault, RECOVERY_BANDS[0])
        for band in RECOVERY_BANDS[1:]:
            out[f"recovery_time_s_band_{band:g}"] = _recovery_time(t, e, frozen, t_fault, band)
        out["final_abs_error_last_1s"] = (json_float(np.max(np.abs(e[valid & (t >= t[-1] - 1.0)]), axis=0))
                                          if np.isinf(frozen) else None)
    return out


def _first_time_inside(t, e, valid, band, t_end=None):
    """Per joint: the time from which |e| stays below ``band`` up to ``t_end`` (default: the end of the run), or
    NaN (-> null) if it is outside the band at ``t_end`` or the run failed."""
    out = []
    w = valid & (t < (np.inf if t_end is None else t_end))
    if not valid.all():
        return np.full(e.shape[1], np.nan)
    for j in range(e.shape[1]):
        bad = np.abs(e[w, j]) > band
        if not w.any() or bad[-1]:
            out.append(np.nan)
        else:
            idx = np.nonzero(bad)[0]
            out.append(0.0 if len(idx) == 0 else float(t[w][idx[-1] + 1]))
    return np.asarray(out)
