"""Per-design held-out statistics (the numbers a tuning report carries) and the tracking-loss flag.

Until the simulator flags lost tracking as a status of its own, :func:`lost_tracking` computes it from the metrics
with the same definition: a realisation loses track if its ``max_abs_error_after_transient`` exceeds ``threshold``
(default 0.1 rad) on any joint, or if it failed (non-finite state, state bound). This is the one place to swap.
"""

from __future__ import annotations

import numpy as np

from ..metrics import LOST_TRACKING_BOUND, Status, has_window, quantile_sorted

__all__ = ["lost_tracking", "design_metrics", "check_tuned_json", "arm_st_targets", "arm_cst_targets"]


def lost_tracking(metrics: dict, status, threshold: float = LOST_TRACKING_BOUND) -> np.ndarray:
    """Boolean per realisation: failed, or ``max_abs_error_after_transient > threshold`` on any joint. Under a
    disturbance with an overload window (``window_*`` metrics) the status alone: the engines excuse the window and
    its grace (stjax.metrics; their bound is the simulation's ``lost_tracking_bound``)."""
    if has_window(metrics):
        return np.asarray(status).reshape(-1) != Status.OK
    err = np.asarray(metrics["max_abs_error_after_transient"])
    bad = ~np.isfinite(err) | (err > threshold)
    return np.any(bad.reshape(bad.shape[0], -1), axis=1) | (np.asarray(status).reshape(-1) != Status.OK)


def design_metrics(metrics: dict, status, *, threshold: float = LOST_TRACKING_BOUND, iae_key: str = "iae_integral") -> dict:
    """Held-out statistics of one design over a batch: totals over joints of ``iae_integral`` [rad s] (mean, p50,
    p95, max, CVaR90), the tracking-loss rate, peak applied torque [N m] (max over realisations and joints),
    saturation fraction (mean over realisations and joints), chattering index (mean over realisations of the sum
    over joints) [N m/s]. Failed realisations (``n_failed``) count as lost and as infinite IAE in the quantiles and
    the maximum; the mean is over the realisations that did not fail (as :func:`stjax.summarize`)."""
    status = np.asarray(status).reshape(-1)
    ok = (status == Status.OK) | (status == Status.LOST_TRACKING)  # completed: metrics valid (as stjax.summarize)
    iae = np.asarray(metrics[iae_key]).reshape(status.size, -1).sum(1)
    iae = np.where(ok & np.isfinite(iae), iae, np.inf)
    lost = lost_tracking(metrics, status, threshold)
    srt = np.sort(iae)
    tail = srt[int(np.floor(0.9 * srt.size)):]
    fin = np.isfinite(iae)
    chat = np.asarray(metrics["chattering_index"]).reshape(status.size, -1).sum(1)
    return {
        "n": int(status.size),
        "iae_mean": float(np.mean(iae[np.isfinite(iae)])) if np.isfinite(iae).any() else float("inf"),
        "iae_p50": float(quantile_sorted(srt, 0.5)),
        "iae_p95": float(quantile_sorted(srt, 0.95)),
        "iae_max": float(np.max(iae)),
        "iae_cvar90": float(np.mean(tail)),
        "lost_tracking_rate": float(np.mean(lost)),
        "n_lost": int(np.sum(lost)),
        "n_failed": int(np.sum(~ok)),
        "peak_torque": float(np.max(np.asarray(metrics["peak_torque"])[fin])) if fin.any() else float("nan"),
        "saturation_fraction": float(np.mean(np.asarray(metrics["saturation_fraction"])[fin])) if fin.any()
        else float("nan"),
        "chattering_index": float(np.mean(chat[fin])) if fin.any() else float("nan"),
        **_window_summary(metrics, status.size, fin),
        "max_abs_error_after_transient_p95": np.quantile(
            np.asarray(metrics["max_abs_error_after_transient"]).reshape(status.size, -1)[fin], 0.95, axis=0
        ).tolist() if fin.any() else None,
    }


def _window_summary(metrics, n, fin) -> dict:
    """Under an overload window: the recovery (largest over joints, ``inf`` not recovered) and the peak error after
    the window, as medians and 95 % quantiles (order statistics) over the completed realisations; else nothing."""
    if not has_window(metrics):
        return {}
    rec = np.asarray(metrics["window_recovery_time"]).reshape(n, -1).max(1)[fin]
    peak = np.asarray(metrics["window_peak_error_after"]).reshape(n, -1).max(1)[fin]
    q = lambda v, p: float(np.quantile(v, p, method="inverted_cdf")) if v.size else float("nan")  # noqa: E731
    return {"window_recovery_p50": q(rec, 0.5), "window_recovery_p95": q(rec, 0.95),
            "window_not_recovered": int(np.sum(~np.isfinite(rec))),
            "window_peak_after_p50": q(peak, 0.5), "window_peak_after_p95": q(peak, 0.95)}


_HELD_KEYS = ("iae_mean", "iae_p95", "peak_torque", "lost_tracking_rate", "chattering_index")


def print_heldout(name: str, met: dict) -> None:
    """One progress line per held-out design (``progress`` of the held-out runs of every tuning target)."""
    peak = f" peak {met['peak_torque']:.3g}" if "peak_torque" in met else ""
    print(f"  held-out {name:18s} mean {met['iae_mean']:.4g} p95 {met['iae_p95']:.4g} lost "
          f"{100 * met['lost_tracking_rate']:.2f}% chat {met['chattering_index']:.4g}{peak} ({met['wall_s']:.0f} s)",
          flush=True)


def check_tuned_json(d: dict, target: str = "arm-st") -> None:
    """Raise ``ValueError`` naming the first field where ``d`` departs from the tuned.json schema of the tuning
    issue (gains, certificate, heldout with tuned/paper/baseline/hand, torque_limit, rollouts_used, wall_time_s,
    family) for ``target``: ``arm-st``, ``arm-cst`` (also ``certificate.conditioned_st`` and
    ``heldout.plain_st_tuned``), ``arm-ist`` (also ``certificate.seeber_andritsch_2025_implicit``) or ``arm-cist``
    (that and ``heldout.plain_ist_tuned``)."""
    def need(cond, what):
        if not cond:
            raise ValueError(f"tuned.json ({target}): {what}")

    for k in ("gains", "certificate", "heldout", "torque_limit", "rollouts_used", "wall_time_s", "family"):
        need(k in d, f"missing key {k!r}")
    for k in ("k1", "k2", "surface_slope"):
        v = d["gains"].get(k)
        need(isinstance(v, (int, float)) or (isinstance(v, list) and len(v) == 4), f"gains.{k} must be a scalar or "
             f"a list of 4, got {v!r}")
    c = d["certificate"]
    need(isinstance(c.get("seeber_horn"), bool), "certificate.seeber_horn must be a bool")
    need(isinstance(c.get("L"), (int, float)) or (isinstance(c.get("L"), list) and len(c["L"]) == 4),
         "certificate.L must be a float or a list of 4")
    need(isinstance(c.get("margins"), dict), "certificate.margins must be a dict")
    if target == "arm-cst":
        need(isinstance(c.get("conditioned_st"), bool), "certificate.conditioned_st must be a bool")
    if target in ("arm-ist", "arm-cist"):
        need(isinstance(c.get("seeber_andritsch_2025_implicit"), bool),
             "certificate.seeber_andritsch_2025_implicit must be a bool")
    h = d["heldout"]
    plain = {"arm-cst": ["plain_st_tuned"], "arm-cist": ["plain_ist_tuned"]}.get(target, [])
    names = ["tuned", "paper", "baseline"] + plain
    for name in names:
        need(isinstance(h.get(name), dict), f"heldout.{name} must be a dict")
        for k in _HELD_KEYS:
            need(isinstance(h[name].get(k), (int, float)), f"heldout.{name}.{k} must be a number")
    need(isinstance(h.get("hand"), list) and len(h["hand"]) > 0, "heldout.hand must be a non-empty list")
    for p in h["hand"]:
        for k in ("m", "slope") + _HELD_KEYS:
            need(isinstance(p.get(k), (int, float)), f"heldout.hand[].{k} must be a number")
    need(isinstance(d["torque_limit"], (int, float)), "torque_limit must be a number")
    r = d["rollouts_used"]
    need(isinstance(r.get("gradient"), int) and isinstance(r.get("baseline"), int),
         "rollouts_used.gradient and .baseline must be ints")
    need(isinstance(d["wall_time_s"], (int, float)), "wall_time_s must be a number")
    need(isinstance(d["family"], dict) and "training" in d["family"] and "heldout" in d["family"],
         "family must describe the training and held-out families")


def arm_st_targets(d: dict, name: str = "tuned") -> dict:
    """The tuning issue's arm-st targets evaluated on a tuned.json's held-out statistics for design ``name``:
    tracking loss <= 0.1 %, peak applied torque within the limit, per-joint Seeber-Horn for the family's L, and
    domination of the hand grid at the design's own chattering (for every hand point whose chattering index is at
    least the design's, a mean IAE at least 30 % lower), at or below the chattering of the hand point m = 2,
    slope = 20."""
    h = d["heldout"]
    t = h["full"][name] if name in h.get("full", {}) else h[name]
    cert = h.get("certificates", {}).get(name, d["certificate"])
    above = [p for p in h["hand"] if p["chattering_index"] >= t["chattering_index"]]
    beaten = [p for p in above if t["iae_mean"] <= 0.7 * p["iae_mean"]]
    ref = [p for p in h["hand"] if p["m"] == 2.0 and p["slope"] == 20.0]
    return {
        "n_heldout": int(h["n"]),
        "lost_le_0.1pct": bool(t["lost_tracking_rate"] <= 1e-3),
        "peak_torque_within_limit": bool(t["peak_torque"] <= d["torque_limit"] * (1 + 1e-9)),
        "seeber_horn_per_joint": bool(cert["seeber_horn"]),
        "hand_points_at_or_above_chattering": len(above),
        "hand_points_beaten_by_30pct": len(beaten),
        "dominates_hand_grid": bool(len(above) == len(beaten)),
        "chattering_at_or_below_m2_s20": bool(ref and t["chattering_index"] <= ref[0]["chattering_index"]),
        # the design's mean IAE over the lowest mean IAE among the hand points at or above its chattering
        "iae_ratio_to_best_hand_above": (t["iae_mean"] / min(p["iae_mean"] for p in above) if above else None),
    }


def arm_cst_targets(d: dict, plain: str = "plain_st_tuned") -> dict:
    """The tuning issue's arm-cst targets on an arm-cst (or arm-cist) tuned.json: at its torque limit the tuned
    plain law (held-out row ``plain``: ``plain_st_tuned``; arm-cist: ``plain_ist_tuned``) loses track in >= 5 % of
    the held-out realisations, the tuned conditioned law in <= 1 % with its published condition true (``None`` for
    the conditioned implicit law, whose saturated-case conditions were not recovered), and the limit leaves a
    positive torque margin along the task (the tracking torque plus the disturbance bound inside the limit on every
    joint); with the IAE ratio of the two tuned laws and the conditioned design's gains under the plain law (what
    the conditioning alone changes). The key ``plain_st_lost_ge_5pct`` keeps its name for both."""
    h, c = d["heldout"], d["certificate"]
    t, p = h["tuned"], h[plain]
    same = h.get("tuned_gains_plain_law")
    return {
        "n_heldout": int(h["n"]),
        "torque_limit": d["torque_limit"],
        "torque_margin_positive": bool(min(c["torque_margin_along_task"]) > 0),
        "plain_st_lost_ge_5pct": bool(p["lost_tracking_rate"] >= 0.05),
        "conditioned_lost_le_1pct": bool(t["lost_tracking_rate"] <= 0.01),
        "conditioned_condition_holds": bool(c["conditioned_st"]) if "conditioned_st" in c else None,
        "plain_over_conditioned_iae_mean": p["iae_mean"] / t["iae_mean"] if t["iae_mean"] > 0 else None,
        "tuned_gains_plain_law_lost": None if same is None else same["lost_tracking_rate"],
        "tuned_gains_plain_law_over_conditioned_iae_mean": None if same is None else same["iae_mean"] / t["iae_mean"],
    }
