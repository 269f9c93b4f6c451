"""Reproduce the exoskeleton paper (Zhang, Zhang & Sun 2023): cases 1-4 with PID, STSMC and ISTSMC.

    stjax reproduce exo --out DIR        (or: stjax.reproduce_exo(DIR), python -m experiments.reproduce_exo)

Writes DIR/metrics.json, DIR/report.md (the paper's claims beside our numbers, every difference with its cause) and
DIR/fig3..fig7 PNGs laid out like the paper's figures 3-7. The pieces: :mod:`.exo_setting` (constants, batching),
:mod:`.exo_metrics` (per-run metrics), :mod:`.exo_analysis` (the surface refusal, the PID linearisation, L from the
fault), :mod:`.exo_cases` (``metrics.json``'s cases), :mod:`.exo_figures`, :mod:`.exo_report`.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

from .. import ActuatorGainFault, ExoskeletonPlant, SineJointTask, StepJointTask, exo_gravity, levant_1998_gains
from .exo_analysis import levant_from_fault, paper_surface_refusal, pid_linear_analysis
from .exo_cases import case_metrics
from .exo_figures import write_figures
from .exo_report import _fmt, write_report
from ..render import render_exo_gif
from .exo_setting import (C_USED, DT, FAULT_GAIN, H_SINE, H_STEP, K1_PAPER, K2_PAPER, LAM_ISTSMC, LAM_STSMC,
                          LAMS_CASE3, PAPER_CLAIMS, PID_GAINS, SIMULATION_COUNT, SINE_AMP_DEG, SINE_OMEGA, STEP_DEG,
                          T_FAULT, TRANSIENT, TS, HoldingPID, run_batch, st_law, unbatch)


def _quiet(text):
    pass


def simulate_cases(horizon_step, horizon_sine, t_fault, timings, log=_quiet):
    """Every closed-loop run of the reproduction, in 6 batched calls of 4 compiled programs."""
    plant = ExoskeletonPlant()
    deg = math.pi / 180.0
    q0 = jnp.zeros(2)
    x0 = plant.initial_state(q0)  # rest at the static equilibrium: theta0 = q0 + K^-1 G(q0)
    G0 = np.asarray(exo_gravity(plant.params, q0))
    healthy = ActuatorGainFault(joint=1, gain=1.0, t_start=t_fault)  # gain 1: identical to no disturbance
    fault = ActuatorGainFault(joint=1, gain=FAULT_GAIN, t_start=t_fault)
    step_task = StepJointTask(target=np.array([0.0, STEP_DEG * deg]))
    sine_task = SineJointTask(amplitude=np.array(SINE_AMP_DEG) * deg, omega=np.full(2, SINE_OMEGA),
                              phase=np.zeros(2), offset=np.zeros(2))
    pid_kw = {k: np.asarray(v) for k, v in PID_GAINS.items()}
    pid_hold = HoldingPID(**pid_kw, i0=G0 / pid_kw["ki"])
    pid_zero = HoldingPID(**pid_kw, i0=np.zeros(2))
    lam_all = (LAM_STSMC, LAM_ISTSMC) + tuple(l for l in LAMS_CASE3 if l != LAM_ISTSMC)  # -0.5, -0.3, -0.45, -0.1

    log(f"exo: case 1, step on joint 2, {horizon_step:g} s (super-twisting x4, PID x2; compile + run)")
    # Case 1: step on joint 2 (super-twisting family in one batch, PID in another).
    sol_c1 = run_batch(plant, [st_law(K1_PAPER, K2_PAPER, l) for l in lam_all], step_task, [healthy] * len(lam_all),
                        x0, horizon_step, timings, "case1 super-twisting x4 (compile + run)")
    sol_c1_pid = run_batch(plant, [pid_hold, pid_zero], step_task, [healthy] * 2, x0, horizon_step, timings,
                            "case1 PID x2 (compile + run)")
    log(f"exo: cases 2-4, sine, {horizon_sine:g} s (super-twisting x8, PID x2; compile + run)")
    # Cases 2-4 with the paper's gains: healthy (cases 3, 4) and faulty (case 2) in one batch of 8.
    sol_a = run_batch(plant, [st_law(K1_PAPER, K2_PAPER, l) for l in lam_all] * 2, sine_task,
                       [healthy] * len(lam_all) + [fault] * len(lam_all), x0, horizon_sine, timings,
                       "cases 2-4 super-twisting, paper gains x8 (compile + run)")
    sol_pid = run_batch(plant, [pid_hold, pid_hold], sine_task, [healthy, fault], x0, horizon_sine, timings,
                         "cases 2/4 PID x2 (compile + run)")
    log("exo: case 2 with Levant's gains from the fault's jump (x8, same compiled program)")
    # Case 2 with gains that can absorb the fault: Levant's rule for L from the healthy ISTSMC run.
    lev = levant_from_fault(plant.params, unbatch(sol_a, 1), t_fault)
    gain_sets = {}
    for tag, L in (("levant_L", lev["L"]), ("levant_3L", 3.0 * lev["L"])):
        k1, k2 = (float(v) for v in levant_1998_gains(L))
        gain_sets[tag] = {"L": L, "k1": k1, "k2": k2}
    b_ctrls = [st_law(gain_sets[g]["k1"], gain_sets[g]["k2"], l) for g in gain_sets for l in (LAM_STSMC, LAM_ISTSMC)]
    sol_b = run_batch(plant, b_ctrls * 2, sine_task, [fault] * 4 + [healthy] * 4, x0, horizon_sine, timings,
                       "case 2 super-twisting, Levant gains x8 (same compiled program, run only)")
    return SimpleNamespace(plant=plant, x0=x0, lam_all=lam_all, lev=lev, gain_sets=gain_sets, sol_c1=sol_c1,
                           sol_c1_pid=sol_c1_pid, sol_a=sol_a, sol_pid=sol_pid, sol_b=sol_b)


def reproduce_exo(out, *, horizon_step: float = H_STEP, horizon_sine: float = H_SINE, t_fault: float = T_FAULT,
                  figures: bool = True, pid_search_restarts: int = 6, log=_quiet, label=None) -> dict:
    """Run all four cases and write ``out/metrics.json``, ``out/report.md`` and the figures; returns the metrics.

    The keyword arguments exist for a quick smoke test (short horizons, no figures, no PID gain search); the
    defaults are the reproduction. ``log(text)``: one line per stage; ``label``: the folder named in the report.
    Needs float64 (``jax_enable_x64``): the flat-output inversion (b ~ 1e4) loses the error in float32.
    """
    if not jax.config.jax_enable_x64:
        raise ValueError("reproduce_exo needs float64: call jax.config.update('jax_enable_x64', True) first "
                         "(the flat-output inversion, b ~ 1e4, loses the tracking error in float32)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    timings = {}
    SIMULATION_COUNT[0] = 0

    # The paper's surface first: it must be refused before anything runs.
    refusal = paper_surface_refusal()

    r = simulate_cases(horizon_step, horizon_sine, t_fault, timings, log)
    plant, x0, P = r.plant, r.x0, r.plant.params
    t_sims = time.perf_counter() - t_start

    log(f"exo: PID linearisation and gain search ({pid_search_restarts} restarts)")
    t_lin = time.perf_counter()
    pid_lin = pid_linear_analysis(plant, pid_search_restarts)
    timings["PID linearisation + gain search"] = round(time.perf_counter() - t_lin, 2)

    case1, case2, case3, case4 = case_metrics(r, horizon_step, horizon_sine, t_fault)
    metrics = {
        "case4": case4, "case2": case2, "case1": case1, "case3": case3,
        "surface_coefficients": list(C_USED),
        "surface_poles": [-5.0, -5.0, -5.0],
        "paper_surface_refusal": refusal,
        "Ts": TS, "dt": DT, "integrator": "rk4", "controller_mode": "sampled (zero-order hold)",
        "x0": np.asarray(x0).tolist(),
        "transient_s": TRANSIENT,
        "plant": {"k": P.k.tolist(), "J": P.J.tolist(), "B (assumed)": P.B.tolist(), "m": P.m.tolist(),
                  "l": P.l.tolist(), "use_link_inertia": P.use_link_inertia, "tau_max": "inf (none)"},
        "pid_linear_analysis": pid_lin,
        "paper_claims": PAPER_CLAIMS,
        "n_closed_loop_runs": SIMULATION_COUNT[0],
        "wall_s": {"simulations_incl_compilation": round(t_sims, 2), **timings},
        "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()],
    }
    if figures:
        log("exo: figures 3-7 and the animation exo_case4_istsmc.gif")
        t_fig = time.perf_counter()
        lam_index = {l: i for i, l in enumerate(r.lam_all)}
        write_figures(out, r.sol_c1, r.sol_c1_pid, r.sol_a, r.sol_pid, r.sol_b, lam_index, len(r.lam_all),
                      r.gain_sets, t_fault, STEP_DEG * math.pi / 180.0)
        _animation(out, r.plant.params, r.sol_a, lam_index[LAM_ISTSMC])
        timings["figures"] = round(time.perf_counter() - t_fig, 2)
    wall = time.perf_counter() - t_start
    metrics["wall_s"]["total"] = round(wall, 2)
    metrics["wall_s"].update({k: v for k, v in timings.items() if k not in metrics["wall_s"]})
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    write_report(out, metrics, wall, horizon_step, horizon_sine, t_fault, label)
    return metrics


def _animation(out, params, sol_sine, i):
    """Case 4 (the healthy sine task) under ISTSMC at the paper's gains, the reference as a grey ghost, <= 48
    frames: ``exo_case4_istsmc.gif``."""
    traj = {k: np.asarray(sol_sine.trajectory[k][i]) for k in ("t", "q", "q_ref", "x")}
    render_exo_gif(traj["q"], out / "exo_case4_istsmc.gif", params=params, theta_traj=traj["x"][:, 4:6],
                   t=traj["t"], q_ref=traj["q_ref"], title="exoskeleton case 4: ISTSMC on the sine task")


def summary_lines(metrics) -> list[str]:
    """Case 4's headline numbers, one line per controller."""
    c4 = metrics["case4"]
    return [f"  case 4 {n:6s} status {c4[n]['status']:>22s}  max|e| after 4 s {_fmt(c4[n]['max_abs_error_after_4s'])}"
            f" rad" for n in ("PID", "STSMC", "ISTSMC")]

