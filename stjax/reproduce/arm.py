"""Reproduce the arm paper (Ibarra et al. 2022): PD+ and super-twisting on the 19 s task with F, dt = 1 ms.

    stjax reproduce arm --out DIR        (or: stjax.reproduce_arm(DIR), python -m experiments.reproduce_arm)

Writes DIR/metrics.json, DIR/report.md (Table 2 laid out like the paper's, with the paper's values beside ours, and
every difference with its cause; text in :mod:`stjax.reproduce.arm_report`) and DIR/fig11..fig19 PNGs.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import jax
import numpy as np

from .. import (ArmSlidingSurface, ManipulatorPlant, ReachingLaw, SlidingModeController, STATUS_NAMES,
                anthropomorphic_arm, arm_paper_disturbance, arm_paper_task, arm_pd_plus, arm_super_twisting, sig,
                sign, simulate)
from ..plotting import plot_joint_series, plot_series
from ..render import render_arm_gif
from .arm_report import fmt as _fmt
from .arm_report import write_report
from ..papers import ARM_PD_KP, ARM_PD_KV, ARM_ST_K1, ARM_ST_K2, ARM_ST_L, ARM_ST_SLOPE

DT = 1e-3
HORIZON = 19.0
TRANSIENT = 5.0

class PaperSignSuperTwisting(ReachingLaw):
    """The reaching law with the arm paper's printed sign, ``omega' = -k2 sign(sigma)`` (eq. 24/34).

    In stjax's reaching-law form (``omega = -z``) that is ``z' = +k2 sign(sigma)``; kept here only to show that
    it diverges."""

    k1: float
    k2: float

    def __call__(self, z, s):
        return -self.k1 * sig(s, 0.5) + z, self.k2 * sign(s)


def _metrics_json(sol, *, mode, integrator, dt, horizon):
    m = {k: np.asarray(v).tolist() for k, v in sol.metrics.items()}
    m["max_abs_error_after_5s"] = m.pop("max_abs_error_after_transient")
    m["max_workspace_error_after_5s"] = m.pop("max_workspace_error_after_transient")
    m.update(dt=dt, horizon_s=horizon, controller_mode=mode, integrator=integrator,
             status=STATUS_NAMES[int(sol.status)])
    return m


def _quiet(text):
    pass


def reproduce_arm(out, *, horizon: float = HORIZON, log=_quiet, label=None) -> dict:
    """Run the reproduction and write ``out/metrics.json``, ``out/report.md`` and the figures; returns the metrics.

    ``horizon`` shortens the 19 s task (the demo uses a few seconds); ``log(text)`` receives one line per stage;
    ``label``: the folder named in the report (default ``out``). Compute in float64 (``jax_enable_x64``) for the
    published numbers.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    load = os.getloadavg()[0]
    arm = anthropomorphic_arm()
    plant = ManipulatorPlant(arm)
    task = arm_paper_task(arm)
    F = arm_paper_disturbance()
    # sigma_tol: the discrete super-twisting holds sigma in a band of order k2 Ts^2 ~ 2e-3; 1e-2 marks reaching.
    common = dict(horizon=horizon, dt=DT, transient_s=TRANSIENT, record_every=1, sigma_tol=1e-2)
    timings = {}

    log(f"arm: super-twisting closed loop, {horizon:g} s at dt = {DT:g} s (compile + run)")
    # Super-twisting: sampled (zero-order hold) at 1 ms, RK4 plant.
    t = time.perf_counter()
    st = arm_super_twisting(arm)  # k1 = 63, k2 = 1980, slope = 2.9
    sol_st = jax.block_until_ready(simulate(plant, st, task, F, controller_mode="sampled", **common))
    timings["ST"] = time.perf_counter() - t

    log(f"arm: PD+ closed loop, continuous time, SDIRK2 (compile + run); ST took {timings['ST']:.1f} s")
    # PD+: continuous-time, L-stable SDIRK2 at 1 ms (explicit RK4 would need dt < 4.6e-4 s).
    t = time.perf_counter()
    pd = arm_pd_plus(arm)
    sol_pd = jax.block_until_ready(
        simulate(plant, pd, task, F, controller_mode="continuous", integrator="sdirk2", **common))
    timings["PD+"] = time.perf_counter() - t

    log(f"arm: the diagnosed failures (PD+ sampled, PD+ explicit RK4, the paper's ST sign); PD+ took "
        f"{timings['PD+']:.1f} s")
    # The diagnosed failures: PD+ sampled at 1 ms, PD+ continuous with explicit RK4 at 1 ms, and the paper's sign.
    # They are run (checks off) on a plant without torque limit, so that what diverges is the loop itself; with the
    # 2.5 N m limit the unstable sampled loop does not blow up but chatters between the limits.
    failures = {}
    short = dict(horizon=0.5, dt=DT, transient_s=0.25)  # a window after the transient inside the short horizon
    unlimited = ManipulatorPlant(arm, tau_max=np.full(4, np.inf))
    for name, kwargs in {
        "PD+ sampled at Ts = 1 ms": dict(controller_mode="sampled"),
        "PD+ continuous, explicit RK4 at dt = 1 ms": dict(controller_mode="continuous", integrator="rk4"),
    }.items():
        try:
            simulate(plant, pd, task, F, **short, **kwargs)
            diagnosis = None
        except ValueError as e:
            diagnosis = str(e)
        sol = simulate(unlimited, pd, task, F, **short, **kwargs, check=False)
        failures[name] = {"diagnosis": diagnosis, "status": STATUS_NAMES[int(sol.status)],
                          "fail_time_s": float(sol.fail_time), "run": "checks off, no torque limit"}
    sol = simulate(plant, pd, task, F, **short, check=False)
    failures["PD+ sampled at Ts = 1 ms"]["with_2.5Nm_limit"] = {
        "status": STATUS_NAMES[int(sol.status)],
        "max_abs_error": np.asarray(sol.metrics["max_abs_error"]).tolist(),
        "saturation_fraction": np.asarray(sol.metrics["saturation_fraction"]).tolist()}
    paper_sign = SlidingModeController(ArmSlidingSurface(arm, ARM_ST_SLOPE), PaperSignSuperTwisting(ARM_ST_K1, ARM_ST_K2))
    sol = simulate(plant, paper_sign, task, F, horizon=2.0, dt=DT, transient_s=1.0, state_bound=1e2)
    failures["ST with the paper's sign (omega' = -k2 sign(sigma))"] = {
        "diagnosis": "none at build time (it is a valid ST law with the wrong sign for this sigma)",
        "status": STATUS_NAMES[int(sol.status)], "fail_time_s": float(sol.fail_time),
        "run": "2.5 N m torque limit, state bound 100", "max_abs_error_before_failure": np.asarray(sol.metrics["max_abs_error"]).tolist()}

    metrics = {
        "ST": _metrics_json(sol_st, mode="sampled", integrator="rk4", dt=DT, horizon=horizon),
        "PD+": _metrics_json(sol_pd, mode="continuous", integrator="sdirk2", dt=DT, horizon=horizon),
        "diagnosed_failures": failures,
        "gains": {"ST": {"k1": ARM_ST_K1, "k2": ARM_ST_K2, "slope": ARM_ST_SLOPE, "L": ARM_ST_L},
                  "PD+": {"kp": list(ARM_PD_KP), "kv": list(ARM_PD_KV)}},
        "wall_s": timings,
        "load_average_at_start": load,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    log("arm: figures 11-19, the animation arm_st.gif and report.md")
    _figures(out, sol_st, sol_pd)
    _animation(out, arm, sol_st)
    write_report(out, metrics, time.perf_counter() - t_start, label)
    return metrics


def _animation(out, arm, sol):
    """The arm following the task under super-twisting (grey ghost: the reference), decimated to <= 48 frames."""
    traj = sol.trajectory
    render_arm_gif(arm, np.asarray(traj["q"]), out / "arm_st.gif", t=np.asarray(traj["t"]),
                   q_ref=np.asarray(traj["q_ref"]), title="super-twisting on the arm paper's task (F, 2.5 N m)")


def summary_lines(metrics) -> list[str]:
    """The reproduction's headline numbers, one line per controller."""
    return [f"  {c:4s} max|e| after 5 s {_fmt(metrics[c]['max_abs_error_after_5s'])} rad, IAE integral "
            f"{_fmt(metrics[c]['iae_integral'])} rad s, peak tau {_fmt(metrics[c]['peak_torque'])} N m"
            for c in ("ST", "PD+")]


def _figures(out, sol_st, sol_pd, every=5):
    """Figures 11–19; running sums use every sample, the curves are drawn every ``every`` samples."""
    tr = {n: {k: np.asarray(v) for k, v in s.trajectory.items()} for n, s in (("PD+", sol_pd), ("ST", sol_st))}
    t_all = tr["ST"]["t"]
    d = slice(None, None, every)
    t = t_all[d]
    q_ref = tr["ST"]["q_ref"]
    for name, fig in (("PD+", "fig11_tracking_pd.png"), ("ST", "fig12_tracking_st.png")):
        plot_joint_series(out / fig, t, {"q*": q_ref[d], "q": tr[name]["q"][d]}, ylabel="[rad]",
                          title=f"Joint tracking with {name} (arm paper Fig. {11 if name == 'PD+' else 12})",
                          styles={"q*": {"ls": "--", "color": "k"}})
    plot_joint_series(out / "fig13_torques.png", t, {n: tr[n]["tau"][d] for n in tr}, ylabel="τ [N m]",
                      title="Control torques (arm paper Fig. 13)")
    errs = {n: tr[n]["q_ref"] - tr[n]["q"] for n in tr}
    plot_joint_series(out / "fig14_joint_errors.png", t, {k: e[d] for k, e in errs.items()}, ylabel="|e| [rad]",
                      logy=True, title="Joint position error (arm paper Fig. 14)")
    dt = t_all[1] - t_all[0]
    n = np.arange(1, len(t_all) + 1)[:, None]
    plot_joint_series(out / "fig15_ie.png", t, {k: (np.cumsum(e, 0) * dt)[d] for k, e in errs.items()},
                      ylabel="∫e dt [rad s]", title="IE over time (time-integral form; arm paper Fig. 15)")
    plot_joint_series(out / "fig16_iae.png", t, {k: (np.cumsum(np.abs(e), 0) * dt)[d] for k, e in errs.items()},
                      ylabel="∫|e| dt [rad s]", title="IAE over time (time-integral form; arm paper Fig. 16)")
    plot_joint_series(out / "fig17_mse.png", t, {k: (np.cumsum(e**2, 0) / n)[d] for k, e in errs.items()},
                      ylabel="MSE [rad²]", logy=True, title="Running MSE (arm paper Fig. 17)")
    plot_series(out / "fig18_workspace_error.png", t, {k: tr[k]["workspace_error"][d] for k in tr},
                ylabel="‖p − p*‖ [m]", logy=True, title="Workspace position error (arm paper Fig. 18)")
    plot_joint_series(out / "fig19_sliding_surface.png", t, {"σ (ST)": tr["ST"]["sigma"][d]},
                      ylabel="σ [rad/s]", title="Sliding variable σ = ė + 2.9 e (arm paper Fig. 19)")
