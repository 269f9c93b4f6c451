"""The exoskeleton reproduction's figures, laid out like the paper's Figs. 3-7 (matplotlib, Agg, PNG)."""

from __future__ import annotations

import math

import numpy as np

from ..metrics import frozen_time
from .exo_setting import FAULT_GAIN, K1_PAPER, K2_PAPER, LAM_ISTSMC, LAM_STSMC, LAMS_CASE3, SINE_AMP_DEG, STEP_DEG

def _masked(sol, i, key, fail_time=None):
    tr = sol.trajectory
    t = np.asarray(tr["t"][i])
    y = np.array(tr[key][i], dtype=float)
    ft = float(frozen_time(sol.status[i], sol.fail_time[i])) if fail_time is None else fail_time
    y[t >= ft] = np.nan
    return t, y


def _panels(path, rows, *, title, xlabel="t [s]", vline=None, ncols=1, col_titles=None, legend_ncol=4):
    """``rows``: list over rows (of list over columns) of dicts with ``series`` {label: (t, y, style)}, ``ylabel``,
    ``logy``, ``ylim``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nrows = len(rows)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.4 * ncols if ncols > 1 else 9, 2.3 * nrows + 0.9),
                             sharex=True, squeeze=False)
    for r, row in enumerate(rows):
        cols = row if isinstance(row, list) else [row]
        for c, panel in enumerate(cols):
            ax = axes[r, c]
            for label, (t, y, style) in panel["series"].items():
                yy = np.abs(y) if panel.get("logy") else y
                (ax.semilogy if panel.get("logy") else ax.plot)(t, yy, label=label, **(style or {}))
            ax.set_ylabel(panel["ylabel"], fontsize=8)
            if panel.get("ylim") is not None:
                ax.set_ylim(*panel["ylim"])
            if vline is not None:
                ax.axvline(vline, color="0.5", lw=0.8, ls=":")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, ncol=min(legend_ncol, len(panel["series"])), loc=panel.get("loc", "best"))
            if r == 0 and col_titles:
                ax.set_title(col_titles[c], fontsize=9)
    for c in range(ncols):
        axes[-1, c].set_xlabel(xlabel)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


_COL = {"PID": "tab:green", "STSMC": "tab:blue", "ISTSMC": "tab:red", "ref": "k"}


def _joint_curves(runs, t, qref, j, d):
    """Joint ``j``'s tracking (``q * d``, the reference dashed), error and torque curves for each run
    ``{name: (solution, index)}``; a failed run is labelled with its failure time and its curves stop there."""
    track = {"reference": (t, qref[:, j] * d, {"color": "k", "ls": "--"})}
    err, torque = {}, {}
    for n, (s, i) in runs.items():
        tt, q = _masked(s, i, "q")
        ft = float(frozen_time(s.status[i], s.fail_time[i]))
        lab = n + ("" if not np.isfinite(ft) else f" (fails {ft:.2f} s)")
        track[lab] = (tt, q[:, j] * d, {"color": _COL[n]})
        err[lab] = (tt, (qref - q)[:, j], {"color": _COL[n]})
        torque[lab] = (tt, _masked(s, i, "tau")[1][:, j], {"color": _COL[n], "lw": 0.8})
    return track, err, torque


def write_figures(out, sol_c1, sol_c1_pid, sol_a, sol_pid, sol_b, lam_index, n_l, gain_sets, t_fault, target):
    d = 180.0 / math.pi
    iS, iI = lam_index[LAM_STSMC], lam_index[LAM_ISTSMC]

    # Fig. 4: case 1, joint 2 step.
    t, qref = _masked(sol_c1, iS, "q_ref", np.inf)
    runs = {"PID": (sol_c1_pid, 0), "STSMC": (sol_c1, iS), "ISTSMC": (sol_c1, iI)}
    track = {"reference": (t, qref[:, 1] * d, {"color": "k", "ls": "--"})}
    err, torque = {}, {}
    for n, (s, i) in runs.items():
        tt, q = _masked(s, i, "q")
        e = qref - q
        track[n] = (tt, q[:, 1] * d, {"color": _COL[n]})
        err[n] = (tt, e[:, 1], {"color": _COL[n]})
        torque[n] = (tt, _masked(s, i, "tau")[1][:, 1], {"color": _COL[n]})
    pid_fail = float(frozen_time(sol_c1_pid.status[0], sol_c1_pid.fail_time[0]))
    _panels(out / "fig4_case1_step_joint2.png", [
        {"series": track, "ylabel": "q2 [deg]", "ylim": (-5, 1.4 * STEP_DEG)},
        {"series": err, "ylabel": "|e2| [rad]", "logy": True, "ylim": (1e-9, 10)},
        {"series": torque, "ylabel": "τ2 [N m]", "ylim": (-5, 10)},
    ], title=f"Case 1 (paper Fig. 4): {STEP_DEG:g}° step on joint 2 — PID (paper gains) diverges at "
             f"{pid_fail:.2f} s; curves stop at a failure")

    # Fig. 3: case 2, fault on joint 2 at t_fault, paper gains and Levant gains.
    t, qref = _masked(sol_a, 0, "q_ref", np.inf)
    series = {"paper gains": {"PID": (sol_pid, 1), "STSMC": (sol_a, n_l + iS), "ISTSMC": (sol_a, n_l + iI)},
              "Levant L": {"STSMC": (sol_b, 0), "ISTSMC": (sol_b, 1)},
              "Levant 3L": {"STSMC": (sol_b, 2), "ISTSMC": (sol_b, 3)}}
    cols = []
    for title, runs in series.items():
        track, err, torque = _joint_curves(runs, t, qref, 1, d)
        cols.append([{"series": track, "ylabel": "q2 [deg]", "ylim": (-40, 55), "loc": "upper right"},
                     {"series": err, "ylabel": "|e2| [rad]", "logy": True, "ylim": (1e-8, 1e3), "loc": "upper left"},
                     {"series": torque, "ylabel": "τ2 [N m]", "ylim": (-10, 15), "loc": "upper left"}])
    rows = [[c[r] for c in cols] for r in range(3)]
    kL, k3 = gain_sets["levant_L"], gain_sets["levant_3L"]
    _panels(out / "fig3_case2_fault_joint2.png", rows, ncols=3, vline=t_fault, legend_ncol=2,
            col_titles=[f"(i) paper gains: k1 = {K1_PAPER:g}, k2 = {K2_PAPER:g}",
                        f"(ii) Levant, L = {kL['L']:.3g}: k1 = {kL['k1']:.3g}, k2 = {kL['k2']:.3g}",
                        f"(iii) Levant, 3L = {k3['L']:.3g}: k1 = {k3['k1']:.3g}, k2 = {k3['k2']:.3g}"],
            title=f"Case 2 (paper Fig. 3): joint-2 torque output ×{FAULT_GAIN:g} from {t_fault:g} s (dotted line)")

    # Fig. 5: case 3, lambda sweep, joint 2 (error and torque per lambda), one column per lambda.
    rows_err, rows_tau, rows_trk = [], [], []
    late = t >= 0.5
    taus = np.stack([np.asarray(sol_a.trajectory["tau"][lam_index[lam]])[late, 1] for lam in LAMS_CASE3])
    pad = 0.1 * (taus.max() - taus.min())
    tau_lim = (taus.min() - pad, taus.max() + pad)
    for lam in LAMS_CASE3:
        i = lam_index[lam]
        tt, q = _masked(sol_a, i, "q")
        rows_trk.append({"series": {"reference": (t, qref[:, 1] * d, {"color": "k", "ls": "--"}),
                                    f"λ = {lam:g}": (tt, q[:, 1] * d, {"color": "tab:red"})}, "ylabel": "q2 [deg]"})
        rows_err.append({"series": {f"λ = {lam:g}": (tt, (qref - q)[:, 1], {"color": "tab:red"})},
                         "ylabel": "|e2| [rad]", "logy": True, "ylim": (1e-9, 1e-1)})
        tau = _masked(sol_a, i, "tau")[1][:, 1]
        rows_tau.append({"series": {f"λ = {lam:g}": (tt, tau, {"color": "tab:red", "lw": 0.7})},
                         "ylabel": "τ2 [N m] (t ≥ 0.5 s scale)", "ylim": tau_lim})
    _panels(out / "fig5_case3_lambda_joint2.png", [rows_trk, rows_err, rows_tau], ncols=3,
            col_titles=[f"({'abc'[j]}) λ = {lam:g}" for j, lam in enumerate(LAMS_CASE3)],
            title="Case 3 (paper Fig. 5): ISTSMC with k1 = 40, k2 = 200 on the case-4 sine, joint 2")

    # Figs. 6 and 7: case 4, joint 1 and joint 2.
    runs = {"PID": (sol_pid, 0), "STSMC": (sol_a, iS), "ISTSMC": (sol_a, iI)}
    for j, fig in ((0, "fig6_case4_sine_joint1.png"), (1, "fig7_case4_sine_joint2.png")):
        amp = abs(SINE_AMP_DEG[j])
        track, err, torque = _joint_curves(runs, t, qref, j, d)
        tau_ref = np.asarray(sol_a.trajectory["tau"][iI])[:, j]
        _panels(out / fig, [
            {"series": track, "ylabel": f"q{j + 1} [deg]", "ylim": (-2 * amp, 2 * amp)},
            {"series": err, "ylabel": f"|e{j + 1}| [rad]", "logy": True, "ylim": (1e-9, 10)},
            {"series": torque, "ylabel": f"τ{j + 1} [N m]",
             "ylim": (tau_ref.min() - 3 - 0.3 * abs(tau_ref.min()), tau_ref.max() + 3 + 0.3 * abs(tau_ref.max()))},
        ], title=f"Case 4 (paper Fig. {6 + j}): joint {j + 1} on the sine; (a) tracking, (b) error, (c) control input")
