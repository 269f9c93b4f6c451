"""The stages of ``stjax demo``. Each is ``stage(cfg, out, say, progress) -> StageResult`` over the public API
(``say(text)``: one progress line; ``progress``: ``"bar"``, ``"lines"`` or ``"none"``, for progress inside the stage,
stjax._progress); the demo runs them in the order of ``STAGES`` and the report lays out their tables and figures (PNG and GIF files of the output
folder). A stage is added as one function and one line of ``STAGES``; ``NOT_YET`` names, for the report, stages this
version lacks (none now)."""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Table:
    caption: str
    columns: list  # names
    rows: list  # lists of cells (numbers, strings, lists of numbers)
    meaning: dict  # column -> one sentence


@dataclass
class StageResult:
    title: str
    summary: str
    tables: dict = field(default_factory=dict)  # name -> Table
    figures: dict = field(default_factory=dict)  # file name -> caption
    data: dict = field(default_factory=dict)  # JSON-able numbers of the stage


def _r(v, p=4):
    """Round numbers (and lists of them) to ``p`` significant digits for tables; non-finite -> None."""
    a = np.asarray(v, dtype=float)
    if a.ndim:
        return [_r(x, p) for x in a]
    return float(f"{float(a):.{p}g}") if np.isfinite(a) else None


def _arm_setup(a):
    from .. import anthropomorphic_arm, arm_paper_task

    arm = anthropomorphic_arm()
    return arm, arm_paper_task(arm, z_ctrl=np.full(4, a["z"]), pitch=a["pitch"])


_ARM_METRICS = [
    ("max_abs_error_after_transient", "max |e| after transient [rad]",
     "the largest joint error |q* - q| from transient_s to the end of the run"),
    ("iae_integral", "IAE [rad s]", "the time integral of |e| over the run (sum of |e| times dt)"),
    ("max_abs_error", "max |e| [rad]", "the largest joint error over the whole run, the initial transient included"),
    ("peak_torque", "peak |tau| [N m]", "the largest applied torque magnitude (the limit is 2.5 N m)"),
    ("chattering_index", "chattering [N m/s]", "the total variation of the torque per second of run"),
]


_DT_PD_MAX = 2.5e-4  # RK4 step for the continuous PD+ loop [s] (stable below 4.6e-4 s)


def stage_arm(cfg, out, say, progress="lines") -> StageResult:
    """PD+ (continuous time, SDIRK2) against the sampled ST on the paper's disturbance, and the ST certificate."""
    import jax

    from .. import (ManipulatorPlant, STATUS_NAMES, arm_paper_disturbance, arm_pd_plus, arm_perturbation_derivative,
                    arm_super_twisting, estimate_L, plot_joint_series, simulate, st_stability_report,
                    time_derivatives)

    a = cfg["arm"]
    arm, task = _arm_setup(a)
    plant, F = ManipulatorPlant(arm), arm_paper_disturbance()
    common = dict(horizon=a["horizon_s"], dt=a["dt"], transient_s=a["transient_s"], record_every=10, sigma_tol=1e-2)
    say(f"arm: super-twisting, {a['horizon_s']:g} s (compile + run)")
    st = arm_super_twisting(arm, k1=a["k1"], k2=a["k2"], slope=a["slope"])
    sol_st = simulate(plant, st, task, F, controller_mode="sampled", Ts=a["Ts"], **common)
    # PD+ in continuous time: explicit RK4 is stable below dt = 4.6e-4 s for the paper's PD+ gains (the full
    # reproduction uses the L-stable SDIRK2 at 1 ms instead, whose compilation costs twice as much).
    dt_pd = a["dt"] / math.ceil(a["dt"] / _DT_PD_MAX)
    say(f"arm: PD+, continuous time, RK4 at dt = {dt_pd:.3g} s (compile + run)")
    sol_pd = simulate(plant, arm_pd_plus(arm), task, F, controller_mode="continuous", integrator="rk4",
                      **{**common, "dt": dt_pd, "record_every": round(10 * a["dt"] / dt_pd)})
    say("arm: L of the disturbance along the 19 s reference, and the certificate")
    ts = np.linspace(0.0, 19.0, 1901)
    refs = jax.jit(jax.vmap(lambda t: time_derivatives(task, t, 2)))(ts)
    rates = jax.jit(jax.vmap(lambda t, r: arm_perturbation_derivative(arm, F, t, r[0], r[1], r[2])))(ts, refs)
    L = float(estimate_L(rates))
    cert = st_stability_report(a["k1"], a["k2"], L)
    cert_paper = st_stability_report(a["k1"], a["k2"], 1800.0)

    sols = {"PD+": sol_pd, "ST": sol_st}
    rows = []
    for key, label, _ in _ARM_METRICS:
        for name, s in sols.items():
            rows.append([label, name] + _r(s.metrics[key]))
    status = {n: STATUS_NAMES[int(s.status)] for n, s in sols.items()}
    tab = Table(f"PD+ (continuous, RK4 at {dt_pd:.3g} s) and ST (sampled at Ts = {a['Ts']:g} s, RK4 at dt = "
                f"{a['dt']:g} s) on the first {a['horizon_s']:g} s of the arm paper's task, "
                f"F = -0.8 cos(2t + 0.5q + 0.2qd) N m; 'after transient' = t >= {a['transient_s']:g} s. "
                f"Status: PD+ {status['PD+']}, ST {status['ST']}.",
                ["metric", "controller", "joint 1", "joint 2", "joint 3", "joint 4"], rows,
                {label: doc for _, label, doc in _ARM_METRICS})
    cert_rows = [[c.name, c.kind, c.holds, c.margin] for c in cert.conditions]
    ctab = Table(f"The analytical conditions for (k1, k2) = ({a['k1']:g}, {a['k2']:g}) with L = {L:.1f}, the "
                 f"largest |d/dt| of the disturbance's matched part along the 19 s reference (the paper assumes "
                 f"L = 1800; certified there too: {cert_paper.certified}).",
                 ["condition", "kind", "holds", "margin"], cert_rows,
                 {"kind": "sufficient / necessary / a setting rule: what the condition's truth implies",
                  "holds": "whether the gains satisfy the condition",
                  "margin": "how far the gains are from the condition's threshold (ratios)"})
    tr = {n: {k: np.asarray(v) for k, v in s.trajectory.items()} for n, s in sols.items()}
    plot_joint_series(out / "arm_errors.png", tr["ST"]["t"], {n: tr[n]["q_ref"] - tr[n]["q"] for n in tr},
                      ylabel="|e| [rad]", logy=True, title="Arm: joint error, PD+ vs super-twisting")
    plot_joint_series(out / "arm_torques.png", tr["ST"]["t"], {n: tr[n]["tau"] for n in tr}, ylabel="tau [N m]",
                      title="Arm: control torques, PD+ vs super-twisting")
    say("arm: pictures of the arm following the task (super-twisting; the reference as a grey ghost)")
    pic = _render_pair(arm, out, "arm_st", [tr["ST"]["q"]], [tr["ST"]["q_ref"]], tr["ST"]["t"], None,
                       f"super-twisting on the arm paper's task, first {a['horizon_s']:g} s")
    e_st = np.asarray(sol_st.metrics["max_abs_error_after_transient"])
    e_pd = np.asarray(sol_pd.metrics["max_abs_error_after_transient"])
    summary = (f"Largest joint error after the {a['transient_s']:g} s transient, per joint: ST {_r(e_st, 3)} rad, "
               f"PD+ {_r(e_pd, 3)} rad (PD+ / ST = {_r(e_pd / e_st, 3)}). The ST gains are "
               f"{'certified' if cert.certified else 'NOT certified'} for the measured L = {L:.1f}.")
    data = {"status": status, "L_along_reference": L, "certified": bool(cert.certified),
            "certified_at_L_1800": bool(cert_paper.certified),
            "metrics": {n: {k: _r(s.metrics[k], 17) for k, _, _ in _ARM_METRICS} for n, s in sols.items()}}
    data["render"] = pic
    figures = {"arm_st.gif": f"The arm under super-twisting following the task ({pic['n_frames']} frames over "
                             f"{a['horizon_s']:g} s; grey: the reference pose, dashed: the tool's reference path, red: "
                             f"the tool's path; {pic['backend']} renderer; a still frame is arm_st.png).",
               "arm_errors.png": "Joint errors |q* - q| (log scale).", "arm_torques.png": "Applied torques."}
    if _WINDUP_PNG.exists():  # a saved figure of the repository's study (not computed by this run)
        shutil.copyfile(_WINDUP_PNG, out / "arm_windup_pulse.png")
        figures["arm_windup_pulse.png"] = (
            "Saved from the windup study (python -m experiments.windup, results/windup_full/pulse.png, docs/windup.md), "
            "not computed by this run: one realisation of a load pulse beyond the actuator limit on one joint "
            "(grey band), plain against conditioned super-twisting at the same tuned gains; the plain integrator "
            "winds up while the actuator saturates, the conditioned one follows the torque actually applied.")
    return StageResult("Arm paper: PD+ against super-twisting", summary, {"arm_metrics": tab,
                       "arm_certificate": ctab}, figures, data)


_WINDUP_PNG = Path(__file__).resolve().parents[2] / "results" / "windup_full" / "pulse.png"


_FRAMES = 12  # frames per GIF: pictures cost about 0.1-0.3 s per panel and frame on the matplotlib renderer


def _render_pair(arm, out, stem, qs, q_refs, t, labels, title) -> dict:
    """``stem``.gif of the trajectories side by side, and its last frame as ``stem``.png (the still)."""
    import tempfile

    from .. import render_arm_gif

    with tempfile.TemporaryDirectory() as frames:
        r = render_arm_gif(arm, [np.asarray(q) for q in qs], out / f"{stem}.gif", t=np.asarray(t),
                           q_ref=[np.asarray(q) for q in q_refs], labels=labels, title=title, max_frames=_FRAMES,
                           png_dir=frames)
        shutil.copyfile(r["pngs"][-1], out / f"{stem}.png")
    return {"gif": f"{stem}.gif", "png": f"{stem}.png", "backend": r["backend"], "n_frames": r["n_frames"]}


def _cosine_family(amplitude_max):
    from .. import random_cosine_disturbance

    def dist(key):  # the paper's frequency and state couplings; random phase and amplitude per joint
        return random_cosine_disturbance(key, 4, amplitude=(0.0, amplitude_max), omega=(2.0, 2.0),
                                         q_gain=(0.5, 0.5), qd_gain=(0.2, 0.2), phase=(0.0, 2 * math.pi))

    return dist


def stage_monte_carlo(cfg, out, say, progress="lines") -> StageResult:
    """``monte_carlo`` over the random-phase family; an error envelope from the first realisations' trajectories."""
    import jax

    from .. import (ManipulatorPlant, Status, arm_super_twisting, monte_carlo, plot_distributions, plot_envelope,
                    simulate_batch)

    a, mc = cfg["arm"], cfg["monte_carlo"]
    arm, task = _arm_setup(a)
    plant = ManipulatorPlant(arm)
    ctrl = arm_super_twisting(arm, k1=a["k1"], k2=a["k2"], slope=a["slope"])
    dist = _cosine_family(mc["amplitude_max"])
    key = jax.random.PRNGKey(mc["seed"])
    opts = dict(horizon=mc["horizon_s"], dt=a["dt"], Ts=a["Ts"], transient_s=mc["transient_s"],
                lost_tracking_bound=mc["tracking_loss_rad"])
    n = mc["realisations"]
    say(f"monte carlo: {n} realisations x {mc['horizon_s']:g} s (compile + run)")
    res = monte_carlo(plant, ctrl, task, dist, n, key, progress=progress, **opts)
    err = np.asarray(res.metrics["max_abs_error_after_transient"])
    iae = np.asarray(res.metrics["iae_integral"])
    # The status says it (stjax.Status): a simulation failure is frozen and excluded from the statistics; a loss of
    # tracking keeps its metrics, is counted and is never reported as ok.
    status = np.asarray(res.status)
    failed = (status == Status.NONFINITE) | (status == Status.BOUND)
    lost_any = failed | (status == Status.LOST_TRACKING)
    lost_joint = failed[:, None] | (err > mc["tracking_loss_rad"])

    n_env = mc["envelope_realisations"]
    # The pictures' pair: the first realisation that lost tracking beside the one that tracks best, re-simulated
    # with the envelope's realisations in the same call.
    i_lost = int(np.argmax(lost_any)) if lost_any.any() else None
    i_track = int(np.argmin(np.where(lost_any, np.inf, err.max(1)))) if (~lost_any).any() else None
    extra = [i_lost, i_track] if i_lost is not None and i_track is not None else []
    say(f"monte carlo: trajectories of the first {n_env} realisations for the envelope"
        f"{' and of a lost and a tracking one for the pictures' if extra else ''} (compile + run)")
    idx = np.concatenate([np.arange(n_env), np.asarray(extra, dtype=int)])
    keys = jax.vmap(lambda i: jax.random.split(jax.random.fold_in(key, i), 3)[0])(idx)
    env = simulate_batch(plant, ctrl, task, jax.vmap(dist)(keys), record_every=10, backend="generic", **opts)
    q_all, qr_all = np.asarray(env.trajectory["q"]), np.asarray(env.trajectory["q_ref"])
    e_env = np.abs(qr_all[:n_env] - q_all[:n_env])
    t_env = np.asarray(env.trajectory["t"])[0]
    env_err = np.asarray(env.metrics["max_abs_error_after_transient"])
    same = env_err[:n_env] - err[:n_env]
    agree = float(np.max(np.abs(same)) / max(np.max(np.abs(err[:n_env])), 1e-300))

    plot_distributions(out / "mc_iae.png", iae, xlabel="IAE [rad s]",
                       title=f"IAE over {n} realisations of the random-phase family")
    plot_distributions(out / "mc_error_after_transient.png", err, xlabel="max |e| after transient [rad]",
                       threshold=mc["tracking_loss_rad"], title="max |e| after the transient (dashed: tracking loss)")
    plot_envelope(out / "mc_envelope.png", t_env, e_env, threshold=mc["tracking_loss_rad"],
                  title=f"Error envelope over the first {n_env} realisations")
    figures = {"mc_iae.png": "IAE per joint over all realisations.",
               "mc_error_after_transient.png": "max |e| after the transient per joint; dashed: the tracking-loss "
                                               "threshold.",
               "mc_envelope.png": "The 5-95 % band, median and worst |e(t)| of the first realisations."}
    pair = None
    if extra:
        say(f"monte carlo: pictures of realisation {i_lost} (lost tracking) beside {i_track} (tracks)")
        e_l, e_t = env_err[n_env].max(), env_err[n_env + 1].max()
        pair = _render_pair(arm, out, "mc_lost_vs_tracking", [q_all[n_env], q_all[n_env + 1]],
                            [qr_all[n_env], qr_all[n_env + 1]], t_env,
                            [f"#{i_lost}: loses track (max|e| {e_l:.2g} rad)", f"#{i_track}: tracks (max|e| "
                             f"{e_t:.1e} rad)"], "random-phase disturbance, the paper's gains, 2.5 N m limit")
        pair.update(lost_index=i_lost, tracking_index=i_track, lost_max_error_rad=float(e_l),
                    tracking_max_error_rad=float(e_t))
        figures["mc_lost_vs_tracking.gif"] = (
            f"Realisation {i_lost}, the first that lost tracking (left), beside realisation {i_track}, the one that "
            f"tracks best (right), same gains, same task ({pair['n_frames']} frames over {mc['horizon_s']:g} s; "
            f"grey: the reference pose; still: mc_lost_vs_tracking.png).")
    s = res.summary["metrics"]
    qs = ("q05", "q50", "q95", "max")
    rows = [[lab, q] + _r(s[k][q]) for k, lab in (("iae_integral", "IAE [rad s]"),
                                                    ("max_abs_error_after_transient", "max |e| after transient [rad]"),
                                                    ("peak_torque", "peak |tau| [N m]")) for q in qs]
    tab = Table(f"{n} realisations of F = -A cos(2t + 0.5q + 0.2qd + phi), phi ~ U[0, 2 pi), A ~ U[0, "
                f"{mc['amplitude_max']:g}] N m per joint, {mc['horizon_s']:g} s, 'after transient' = t >= "
                f"{mc['transient_s']:g} s; statistics over the {int((~failed).sum())} realisations that did not fail.",
                ["metric", "statistic", "joint 1", "joint 2", "joint 3", "joint 4"], rows,
                {"q05": "the 5 % quantile over the realisations", "q50": "the median",
                 "q95": "the 95 % quantile", "max": "the worst realisation"})
    ltab = Table(f"Tracking loss: max |e| after the transient above {mc['tracking_loss_rad']:g} rad (a failed "
                 f"realisation counts as lost).", ["", "any joint", "joint 1", "joint 2", "joint 3", "joint 4"],
                 [["rate", _r(lost_any.mean())] + _r(lost_joint.mean(0)),
                  ["count", int(lost_any.sum())] + [int(v) for v in lost_joint.sum(0)]],
                 {"rate": "the fraction of the realisations that lost tracking",
                  "count": "the number of realisations that lost tracking"})
    rt = res.timings or {}
    summary = (f"{n} realisations ran on the '{res.backend}' engine in {res.seconds:.1f} s ({res.compile_seconds:.1f} s "
               f"of it compiling); {int(failed.sum())} failed. The tracking-loss rate is {lost_any.mean():.2%} "
               f"({int(lost_any.sum())} of {n}). The envelope's {n_env} realisations, re-simulated with the general "
               f"engine, agree with the batch's metrics to {agree:.1e} relative.")
    data = {"n": n, "backend": res.backend, "seconds": res.seconds, "compile_seconds": res.compile_seconds,
            "timings": rt, "n_failed": int(failed.sum()), "failures": res.summary["failures"],
            "tracking_loss_rate": float(lost_any.mean()), "tracking_loss_rate_per_joint": lost_joint.mean(0).tolist(),
            "envelope_realisations": n_env, "envelope_vs_batch_max_rel_diff": agree, "summary": res.summary,
            "render_lost_vs_tracking": pair}
    return StageResult("Monte Carlo: the random-phase disturbance family", summary,
                       {"mc_statistics": tab, "mc_tracking_loss": ltab}, figures, data)


def stage_exo(cfg, out, say, progress="lines") -> StageResult:
    """The exoskeleton paper's case 4 with ISTSMC (and STSMC beside it), one batched call."""
    import jax

    from .. import (STATUS_NAMES, ActuatorGainFault, ExoskeletonPlant, SineJointTask, exo_super_twisting,
                    plot_joint_series, simulate)
    from ..reproduce import exo_setting as es

    x = cfg["exo"]
    plant = ExoskeletonPlant()
    x0 = plant.initial_state(np.zeros(2))
    deg = math.pi / 180.0
    task = SineJointTask(amplitude=np.array(es.SINE_AMP_DEG) * deg, omega=np.full(2, es.SINE_OMEGA),
                         phase=np.zeros(2), offset=np.zeros(2))
    laws = {"STSMC": -0.5, "ISTSMC": x["lam"]}
    ctrls = [exo_super_twisting(c=es.C_USED, k1=x["k1"], k2=x["k2"], lam=lam) for lam in laws.values()]
    none = ActuatorGainFault(joint=1, gain=1.0, t_start=0.0)  # gain 1: no disturbance
    say(f"exo: case 4, STSMC and ISTSMC, {x['horizon_s']:g} s at Ts = {es.TS:g} s (compile + run)")

    def one(c, d):
        return simulate(plant, c, task, d, horizon=x["horizon_s"], dt=es.DT, Ts=es.TS, x0=x0,
                        transient_s=x["transient_s"], record_every=1)

    stack = lambda items: jax.tree_util.tree_map(lambda *v: np.stack([np.asarray(u) for u in v]), *items)  # noqa
    sol = jax.jit(jax.vmap(one))(stack(ctrls), stack([none, none]))
    keys = [("max_abs_error_after_transient", "max |e| after transient [rad]",
             "the largest joint error from transient_s on"),
            ("iae_integral", "IAE [rad s]", "the time integral of |e| over the run"),
            ("peak_torque", "peak |tau| [N m]", "the largest motor torque magnitude"),
            ("chattering_index", "chattering [N m/s]", "the total variation of the torque per second")]
    rows = [[lab, n] + _r(np.asarray(sol.metrics[k])[i]) for k, lab, _ in keys for i, n in enumerate(laws)]
    status = {n: STATUS_NAMES[int(np.asarray(sol.status)[i])] for i, n in enumerate(laws)}
    tab = Table(f"Case 4: qr = (-15, 20) sin(0.5 t) deg from rest, {x['horizon_s']:g} s, k1 = {x['k1']:g}, "
                f"k2 = {x['k2']:g}, ISTSMC lambda = {x['lam']:g} (STSMC: -0.5), surface c = {es.C_USED} (the "
                f"paper's (50, 1, 1) is not Hurwitz); status STSMC {status['STSMC']}, ISTSMC {status['ISTSMC']}.",
                ["metric", "controller", "joint 1", "joint 2"], rows, {lab: doc for _, lab, doc in keys})
    t = np.asarray(sol.trajectory["t"])[0]
    e = np.asarray(sol.trajectory["q_ref"]) - np.asarray(sol.trajectory["q"])
    plot_joint_series(out / "exo_errors.png", t, {n: e[i] for i, n in enumerate(laws)}, ylabel="|e| [rad]",
                      logy=True, title="Exoskeleton case 4: joint error, STSMC vs ISTSMC")
    m = np.asarray(sol.metrics["max_abs_error_after_transient"])
    summary = (f"ISTSMC's error after the {x['transient_s']:g} s transient is {_r(m[1], 3)} rad against STSMC's "
               f"{_r(m[0], 3)} rad (joints 1, 2).")
    data = {"status": status, "metrics": {n: {k: _r(np.asarray(sol.metrics[k])[i], 17) for k, _, _ in keys}
                                          for i, n in enumerate(laws)}}
    return StageResult("Exoskeleton paper: case 4 (ISTSMC)", summary, {"exo_case4": tab},
                       {"exo_errors.png": "Joint errors |qr - q| of both laws (log scale)."}, data)


def stage_tuning(cfg, out, say, progress="lines") -> StageResult:
    """A short ``stjax tune arm-st`` run, its certificate and the paper's vs the tuned gains on held-out draws."""
    from .demo_tuning import stage_tuning as run

    return run(cfg, out, say, progress)


# name -> (stage function, whether the config enables it).
STAGES = {
    "arm": (stage_arm, lambda cfg: True),
    "monte_carlo": (stage_monte_carlo, lambda cfg: True),
    "tuning": (stage_tuning, lambda cfg: cfg["tuning"]["enabled"]),
    "exo": (stage_exo, lambda cfg: cfg["exo"]["enabled"]),
}
NOT_YET: dict = {}  # name -> a sentence, for a stage this version lacks
