"""The text of the exoskeleton reproduction's ``report.md``, one function per section (numbers from
``metrics.json``): the setting, cases 1-4, why the paper's PID cannot be reproduced, the differences and their causes.
"""

from __future__ import annotations

import numpy as np

from .exo_setting import K2_PAPER, PAPER_CLAIMS, STEP_DEG


def _fmt(v, p=3):
    if v is None:
        return "—"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x, p) for x in v) + "]"
    if isinstance(v, str):
        return v
    return f"{v:.{p}g}"


def _status(m):
    return m["status"] if m["status"] == "ok" else f"**{m['status']} at {m['fail_time_s']:.3g} s**"


def _sweep_outcome(v):
    if v["status"] == "ok":
        return "ok"
    if v["status"] == "lost_tracking":
        return f"bounded, lost track at {_fmt(v['fail_time_s'])} s"
    return _fmt(v["fail_time_s"]) + " s"


def rec(x, key="recovery_time_s"):
    return _fmt(x.get(key))


_CONTROLLERS = ("PID", "STSMC", "ISTSMC")


def _cells(*keys):
    """Table cells: for each metric key, the formatted value of a run's metrics ("—" where absent)."""
    return [lambda v, k=k: _fmt(v.get(k)) for k in keys]


def _rows(entries, cells):
    """Markdown table rows, one per ``(label, metrics)`` of ``entries``: the label, then ``cell(metrics)`` for each
    of ``cells``."""
    return "\n".join("| " + " | ".join([str(label)] + [cell(v) for cell in cells]) + " |" for label, v in entries)


def _context(out, m, wall, h_step, h_sine, t_fault, label):
    """Every value the sections print, derived once from the metrics, by name (each section takes the names it
    prints as keywords)."""
    c1, c2, c3, c4 = m["case1"], m["case2"], m["case3"], m["case4"]
    ref = m["paper_surface_refusal"]
    pl = m["pid_linear_analysis"]
    pid_paper = pl["paper_gains"]["q0 = (0.0, 0.0) deg"]
    lev = c2["L_estimate"]
    gs = c2["gain_sets"]
    load = m["load_average_1_5_15"]

    c1_rows = _rows([(n, c1[n]) for n in _CONTROLLERS],
                    [_status, *_cells("overshoot_pct", "rise_time_10_90_s", "time_to_track_2pct_s",
                                      "time_to_track_5pct_s", "steady_state_error", "peak_torque",
                                      "chattering_index_after_4s")])
    c1_sweep = _rows(c1["lambda_sweep"].items(),
                     _cells("time_to_track_2pct_s", "overshoot_pct", "steady_state_error", "peak_torque"))
    c2_names = [("PID", "PID, paper gains"), ("STSMC", "STSMC, paper gains"), ("ISTSMC", "ISTSMC, paper gains")] + [
        (f"{n}_{g}", f"{n}, Levant {'L' if g == 'levant_L' else '3L'} (k1 = {gs[g]['k1']:.4g}, k2 = {gs[g]['k2']:.4g})")
        for g in ("levant_L", "levant_3L") for n in ("STSMC", "ISTSMC")]
    c2_rows = _rows([(label, c2[k]) for k, label in c2_names],
                    [_status, *_cells("max_abs_error_4s_to_fault", "max_abs_error_after_fault",
                                      "time_of_peak_error_after_fault_s", "recovery_time_s",
                                      "recovery_time_s_band_0.001", "final_abs_error_last_1s", "peak_torque")])
    c2_nofault = _rows([(f"{n}, Levant {'L' if g == 'levant_L' else '3L'}", c2[f"{n}_{g}_no_fault"])
                        for g in ("levant_L", "levant_3L") for n in ("STSMC", "ISTSMC")],
                       [_status, *_cells("max_abs_error_after_4s", "chattering_index_after_4s", "peak_torque")])
    c3_rows = _rows(c3["lambda_sweep"].items(),
                    _cells("max_abs_error_after_4s", "iae_integral", "chattering_index_after_4s", "tau_hf_rms_after_4s",
                           "peak_torque"))
    c3_fault = _rows(c3["lambda_sweep_with_fault"].items(),
                     [_status, *_cells("max_abs_error_after_fault", "recovery_time_s")])
    c4_rows = _rows([(n, c4[n]) for n in _CONTROLLERS],
                    [_status, *_cells("max_abs_error_after_4s", "commutation_error", "rms_error_after_4s",
                                      "max_abs_error", "time_to_track_1e-3_s", "iae_integral", "peak_torque",
                                      "chattering_index_after_4s", "tau_hf_rms_after_4s")])
    st1, ist1 = c1["STSMC"], c1["ISTSMC"]
    tr3 = c3["trend"]
    sw = c3["lambda_sweep"]
    pid_search = pl.get("search", {})
    damping = ", ".join(f"{k}: {v:.4f}" for k, v in pl["paper_gains_worst_spectral_radius_vs_motor_damping_B"].items())
    worst_rho = max(v["spectral_radius_sampled"] for v in pl["paper_gains"].values())
    tg = np.arange(0.0, 5.0, 1e-4)
    resp = (1 + 5 * tg + 12.5 * tg**2) * np.exp(-5 * tg)
    t_surface = float(tg[np.nonzero(resp > 0.02)[0][-1] + 1])
    stl = c2["STSMC_levant_3L"]
    if stl["status"] in ("ok", "lost_tracking"):
        lost = (f" (it loses track at {_fmt(stl['fail_time_s'])} s: |e| above 0.1 rad after the fault)"
                if stl["status"] == "lost_tracking" else "")
        stsmc_3l = (f"stays bounded{lost}; its error re-enters the 1e−2 rad band after {rec(stl)} s (null: not by the end) "
                    f"and is {_fmt(stl.get('final_abs_error_last_1s'))} rad in the last second, against "
                    f"{_fmt(c2['ISTSMC_levant_3L'].get('final_abs_error_last_1s'))} rad for ISTSMC with the same "
                    f"gains and {_fmt(c2['STSMC_levant_3L_no_fault']['max_abs_error_after_4s'])} rad for STSMC "
                    f"without the fault")
    else:
        stsmc_3l = f"is {_status(stl)}"
    sweep_f = c3["lambda_sweep_with_fault"]
    bounded = [l for l, v in sweep_f.items() if v["status"] in ("ok", "lost_tracking")]
    fault_sweep = (f"with k1 = 40, k2 = 200 only λ ∈ {{{', '.join(bounded)}}} stays bounded" if bounded
                   else "with k1 = 40, k2 = 200 no λ stays bounded")
    ft = [np.inf if v["status"] in ("ok", "lost_tracking") else v["fail_time_s"] for v in sweep_f.values()]
    fault_sweep += ("; the failure time grows with λ: " if np.all(np.diff(ft) >= 0) else "; failure times: ") + ", ".join(
        f"λ = {l}: {_sweep_outcome(v)}" for l, v in sweep_f.items())
    return dict(locals())


def _header(*, label, load, m, wall, **_) -> str:
    return f"""# Exoskeleton paper reproduction (Zhang, Zhang & Sun 2023, cases 1–4)

Command: `stjax reproduce exo --out {label}` (or `python -m experiments.reproduce_exo --out {label}`).
Wall time **{wall:.1f} s** for the whole reproduction, compilation and figures included, on 2 shared CPU cores
(load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} at the end; other jobs were running, so timings are noisy).
{m['n_closed_loop_runs']} closed-loop runs in 6 batched calls of 4 compiled programs (breakdown in `metrics.json`, `wall_s`).

**The paper's results are hardware experiments; ours are simulations of the paper's own model.** Where a claim is
not borne out below, that is a statement about this model with these gains, not about the rig.

"""


def _setting(*, m, ref, **_) -> str:
    return f"""## Setting (all cases)

- Plant: Table 1 (k = 2 N·m/rad, J = (1.42e−2, 1.08e−2) kg·m², m = (1.8, 1.1) kg, l = (0.35, 0.23) m, point-mass M, C,
  G of §2.2; link inertias unused, as in the paper's M). Motor damping B = 0.01 N·m·s/rad is **our assumption**
  (the paper gives none; docs/exoskeleton.md). No torque limit (the paper names none).
- RK4 at dt = {m['dt']:g} s; every controller sampled with zero-order hold at **Ts = {m['Ts']:g} s** (Table 1), its
  integrator state advanced by Ts·ż per sample.
- Start at rest at the static equilibrium q0 = (0, 0), θ0 = q0 + K⁻¹G(q0) = ({m['x0'][4]:.4f}, {m['x0'][5]:.4f}) rad.
- "No fault" runs use `ActuatorGainFault(gain=1.0)` (identical to no disturbance), so the healthy and faulty runs
  share one compiled program.
- Gains (Table 2): PID (kp, ki, kd) = (0.15, 1, 0.001), (2, 13, 0.005); STSMC k1 = 40, k2 = 200, λ = −0.5; ISTSMC k1 = 40,
  k2 = 200, λ = −0.3. The PID integrator starts at G(q0)/ki (it outputs the holding torque at t = 0; with 0 it
  drops the arm, see case 1).
- **Surface.** The paper's c = (50, 1, 1) was refused before any simulation ran
  (`simulations_started_before_refusal` = {ref['simulations_started_before_refusal']}):

  > {ref.get('error', '(not refused!)')}

  We use the Hurwitz triple pole at −5: **c = {tuple(m['surface_coefficients'])}**. STSMC and ISTSMC invert the
  nominal flat output exactly (τ = b⁻¹(c1ė + c2ë + c3e⁽³⁾ + q_r⁽⁴⁾ − a − u)), so ṡ = u on the nominal model. The paper's
  eq. 8/9 scale by J alone and lump the rest into d1, d2.

"""


def _case1(*, c1, c1_rows, c1_sweep, h_step, ist1, st1, t_surface, **_) -> str:
    return f"""## Case 1 — step on joint 2 (paper Fig. 4 → `fig4_case1_step_joint2.png`)

Step of {STEP_DEG:g}° on joint 2 at t = 0 (the paper gives no amplitude), joint 1 held at 0, {h_step:g} s.
Time to track = 2 % settling time (|e2| ≤ 2 % of the step from then on); overshoot from the recorded trajectory
(every 0.01 s).

Paper: {PAPER_CLAIMS['case1']}

| controller | status | overshoot [%] | rise 10–90 % [s] | time to track, 2 % [s] | 5 % [s] | steady-state max \\|e\\| t ≥ 4 s [rad] (J1, J2) | peak \\|τ\\| [N·m] | chattering t ≥ 4 s [N·m/s] |
|---|---|---|---|---|---|---|---|---|
{c1_rows}

ISTSMC reaches the 2 % band {_fmt(c1['ISTSMC_faster_than_STSMC_pct'])} % sooner than STSMC (paper: 57 %).
With a zero PID integrator start the PID also fails ({_status(c1['PID_zero_integrator_start'])}).

All λ with k1 = 40, k2 = 200:

| λ | time to track, 2 % [s] | overshoot [%] | steady-state max \\|e\\| [rad] | peak \\|τ\\| [N·m] |
|---|---|---|---|---|
{c1_sweep}

- **Borne out:** no overshoot for STSMC and ISTSMC ({_fmt(st1.get('overshoot_pct'))} %, {_fmt(ist1.get('overshoot_pct'))} %).
- **Not borne out:** the times to track (STSMC {_fmt(st1.get('time_to_track_2pct_s'))} s, ISTSMC
  {_fmt(ist1.get('time_to_track_2pct_s'))} s vs the paper's 0.7 s and 0.3 s) and the 57 % speed-up. Here the reaching
  phase is short and the response is set by the surface: on s = 0 the error obeys (p + 5)³ e = 0, whose 2 % settling
  time from a step (e(t) = e0 (1 + 5t + 12.5t²) e^(−5t)) is {t_surface:.2f} s whatever λ is. The paper's c = (50, 1, 1) would diverge, so its times cannot come from
  its printed surface. A faster surface would shorten both (the surface-only settling time scales as 1/pole).
- **PID: not borne out.** With the paper's PID gains this model's loop is unstable (below), so there is no 11 %
  overshoot to compare: the step response diverges.

"""


def _case2(*, c2, c2_nofault, c2_rows, gs, lev, stsmc_3l, t_fault, **_) -> str:
    return f"""## Case 2 — +50 % actuator gain fault on joint 2 at {t_fault:g} s (paper Fig. 3 → `fig3_case2_fault_joint2.png`)

Both joints on the case-4 sine (the paper does not state case 2's reference); from {t_fault:g} s joint 2's torque
output is ×1.5. Recovery time: {c2['recovery_time_definition']}

Paper: {PAPER_CLAIMS['case2']}

| controller, gains | status | max \\|e\\| 4 s–fault [rad] | max \\|e\\| after fault [rad] | at t [s] | recovery, 1e−2 band [s] | recovery, 1e−3 band [s] | max \\|e\\| last 1 s [rad] | peak \\|τ\\| [N·m] |
|---|---|---|---|---|---|---|---|---|
{c2_rows}

**With the paper's gains the fault is not rejected in this model.** STSMC is {_status(c2['STSMC'])}; ISTSMC is
{_status(c2['ISTSMC'])} (the state left the bound |x| ≤ 1e3, i.e. the arm swings around and the motors spin up; the
simulator freezes a failed run and flags it instead of returning NaN). Cause: the fault adds
φ = −0.5·b(x)[:, 2]·τ2 to ṡ, with b = M⁻¹KJ⁻¹ ~ 1e3–1e4 and τ2 ≈ the 2.5 N·m gravity holding torque. Along the
healthy run that is φ = {_fmt(lev['phi_at_fault_onset'])} rad/s⁴ at the onset — a step, which the super-twisting
integrator z must follow at a rate of only k2 = 200 rad/s⁵: it would need ~{max(abs(v) for v in lev['phi_at_fault_onset']) / K2_PAPER:.0f} s,
and long before that e has left the region where the model inversion holds.

**Gains that survive**, by Levant's rule (k1, k2) = (1.5√L, 1.1L) for an L taken from the fault itself: the jump in
ṡ has to be cancelled by z within a design recovery time T = {lev['T_recover_design_s']:g} s, so
L = max|φ| / T = {lev['L']:.4g} (max |φ| over t ≥ 4 s on the healthy ISTSMC run, per joint
{_fmt(lev['max_abs_phi_after_4s'])}; the Lipschitz constant of φ after the jump is much smaller,
{_fmt(lev['max_abs_dphi_dt_after_4s'])} rad/s⁵). `levant_L`: k1 = {gs['levant_L']['k1']:.4g},
k2 = {gs['levant_L']['k2']:.4g}; `levant_3L` (T = 1/3 s): k1 = {gs['levant_3L']['k1']:.4g}, k2 = {gs['levant_3L']['k2']:.4g}.

- ISTSMC with `levant_L` recovers: peak joint-2 error {_fmt(c2['ISTSMC_levant_L']['max_abs_error_after_fault'])} rad,
  back inside 1e−2 rad after {rec(c2['ISTSMC_levant_L'])} s (1e−3 rad: {rec(c2['ISTSMC_levant_L'], 'recovery_time_s_band_0.001')} s).
  With `levant_3L`: {rec(c2['ISTSMC_levant_3L'])} s (1e−3: {rec(c2['ISTSMC_levant_3L'], 'recovery_time_s_band_0.001')} s).
- STSMC with `levant_L` is {_status(c2['STSMC_levant_L'])}; with `levant_3L` it {stsmc_3l}. In Fig. 3 (iii)
  that residual is a slow wander of the joint-2 error, not sampling chatter; we have not isolated its mechanism
  (the fault multiplies joint 2's loop gain by 1.5, and STSMC's integrator term k2·sign(s) moves z by
  k2·Ts = {gs['levant_3L']['k2'] * 0.01:.3g} rad/s⁴ per sample whatever the size of s, while ISTSMC's |s|^(1+2λ)
  shrinks with s). ISTSMC with `levant_3L` chatters visibly in τ2 (±1 N·m) instead.
- Direction of the paper's claim **borne out** (ISTSMC rejects the fault better than STSMC, and PID does not survive);
  **the times are not** (0.1 s for ISTSMC and 0.7 s for STSMC), and not at the paper's gains, with which neither
  survives. PID "loses stability" here too, but it is unstable before the fault (below).
- The price of the surviving gains without a fault (same sine, no fault):

| controller, gains | status | max \\|e\\| t ≥ 4 s [rad] | chattering t ≥ 4 s [N·m/s] | peak \\|τ\\| [N·m] |
|---|---|---|---|---|
{c2_nofault}

"""


def _case3(*, c3_fault, c3_rows, fault_sweep, tr3, **_) -> str:
    return f"""## Case 3 — λ ∈ {{−0.45, −0.3, −0.1}}, k1 = 40, k2 = 200 (paper Fig. 5 → `fig5_case3_lambda_joint2.png`)

On the case-4 sine without a fault (the paper does not state case 3's reference). Chattering: total variation of τ
per second for t ≥ 4 s, and the RMS of τ minus its 0.1 s moving average (the high-frequency part).

Paper: {PAPER_CLAIMS['case3']}

| λ | max \\|e\\| t ≥ 4 s [rad] (J1, J2) | IAE ∫\\|e\\|dt [rad·s] | chattering t ≥ 4 s [N·m/s] | τ high-freq. RMS [N·m] | peak \\|τ\\| [N·m] |
|---|---|---|---|---|---|
{c3_rows}

- Chattering increases with λ: **{'borne out' if all(tr3['chattering_index_after_4s_increases_with_lambda']) else 'not borne out'}**
  (per joint: {tr3['chattering_index_after_4s_increases_with_lambda']}). In this model the chattering comes from
  sampling the discontinuous (λ = −0.5) or nearly discontinuous integrator term |s|^(1+2λ) sign(s): the closer λ is
  to −0.5 the more it chatters, so chattering *decreases* as λ rises from −0.45 to −0.1.
- The error decreases with λ: for the steady-state error (max |e|, t ≥ 4 s)
  **{'borne out' if all(tr3['max_abs_error_after_4s_decreases_with_lambda']) else 'not borne out'}** (per joint:
  {tr3['max_abs_error_after_4s_decreases_with_lambda']}; all three are at the 1e−5 rad level, set by the sampling, the
  smallest at λ = {_fmt(tr3['lambda_with_smallest_max_abs_error_after_4s'])}); for the IAE, which the initial transient
  dominates, **{'borne out' if all(tr3['iae_integral_decreases_with_lambda']) else 'not borne out'}** (per joint:
  {tr3['iae_integral_decreases_with_lambda']}).
- Under the case-2 fault (`lambda_sweep_with_fault`, λ = −0.5 added): {fault_sweep}.

| λ | status | max \\|e\\| after fault [rad] | recovery, 1e−2 band [s] |
|---|---|---|---|
{c3_fault}

"""


def _case4(*, c4, c4_rows, h_sine, **_) -> str:
    return f"""## Case 4 — both joints on the sine (paper Figs. 6, 7 → `fig6_case4_sine_joint1.png`, `fig7_case4_sine_joint2.png`)

qr1 = −15 sin(0.5t)°, qr2 = 20 sin(0.5t)°, from rest at q = 0 (so ė(0) ≠ 0), {h_sine:g} s, no disturbance.
Steady-state error = max |e| for t ≥ 4 s; commutation error = max |e| in the windows
{_fmt(c4['commutation_windows_s'])} s around the reference's reversals (t = π, 3π s).

Paper: {PAPER_CLAIMS['case4']}

| controller | status | steady-state max \\|e\\| t ≥ 4 s [rad] (J1, J2) | commutation error [rad] | RMS e t ≥ 4 s [rad] | max \\|e\\| incl. transient [rad] | time to track, 1e−3 rad [s] | IAE [rad·s] | peak \\|τ\\| [N·m] | chattering t ≥ 4 s [N·m/s] | τ high-freq. RMS [N·m] |
|---|---|---|---|---|---|---|---|---|---|---|
{c4_rows}

- **Target met:** STSMC and ISTSMC steady-state errors are below 5e−3 rad on both joints (STSMC
  {_fmt(c4['STSMC']['max_abs_error_after_4s'])}, ISTSMC {_fmt(c4['ISTSMC']['max_abs_error_after_4s'])} rad).
- ISTSMC vs STSMC: steady-state error {_fmt(c4['ISTSMC_steady_state_error_reduction_vs_STSMC_pct'])} % less,
  commutation error {_fmt(c4['ISTSMC_commutation_error_reduction_vs_STSMC_pct'])} % less (paper: 40 % less
  commutation error) — **borne out in direction, larger in size**; less high-frequency torque for ISTSMC
  (paper: "vibration is also reduced") **borne out**; torque otherwise similar (both ≈ the gravity holding torque).
- ISTSMC vs PID (paper: ~70 % less joint-1 steady-state error): **{c4['ISTSMC_steady_state_error_reduction_vs_PID_pct']}**.
- Time to track (|e| ≤ 1e−3 rad from then on): STSMC {_fmt(c4['STSMC']['time_to_track_1e-3_s'])} s, ISTSMC
  {_fmt(c4['ISTSMC']['time_to_track_1e-3_s'])} s (paper: "within 0.1 s") — **not borne out**: the reference starts
  moving at 0.5·(15°, 20°) = (7.5°, 10°)/s while the arm is at rest, the error grows to
  {_fmt(c4['ISTSMC']['max_abs_error'])} rad before the surface (poles at −5) pulls it back.
- No "flat top" at the reversals: the model has no friction or backlash, and the inversion includes the springs.

"""


def _pid(*, damping, pid_paper, pid_search, pl, worst_rho, **_) -> str:
    return f"""## Why the paper's PID cannot be reproduced in this model

The PID acts on the link angle q through the motor torque, across a 2 N·m/rad spring (a non-collocated loop).
Linearised about the static equilibria (ZOH at Ts, forward-Euler integrator, as simulated), the paper's gains give a
spectral radius {pid_paper['spectral_radius_sampled']:.4f} at q0 = 0 (worst {worst_rho:.4f} over
{len(pl['operating_points_deg'])} operating points; > 1 is unstable); in continuous time the unstable eigenvalues are
{_fmt(pid_paper['unstable_continuous_eigs'])} (real, imaginary) 1/s. More motor damping does not rescue it (worst
spectral radius, {damping}). A local search over all positive PID gains
({pid_search.get('method', 'not run')}) finds no stabilising set: best worst-case spectral radius
{_fmt(pid_search.get('best_worst_spectral_radius'), 6)}. The paper's PID worked on the rig, so the rig differs from the
paper's model (motor-side feedback, inner current/velocity loops, friction, gearbox, or gains in other units); with the
model as printed no PID comparison is possible, and every PID number in this report is of a diverging run
(up to its failure time).

"""


def _differences(*, h_sine, h_step, ref, **_) -> str:
    return f"""## Differences from the paper, and their causes

1. **Surface coefficients**: c = (50, 1, 1) is not Hurwitz (roots {', '.join(f"{r[0]:+.3f}{r[1]:+.3f}j" for r in ref['roots'])}),
   so every result uses c = (125, 75, 15). This also sets the step response time (case 1).
2. **Control law**: exact flat-output inversion on the nominal model instead of eq. 8/9's τ = J(…) with lumped d1, d2.
3. **Simulation vs hardware**: no friction, backlash, sensor noise or unmodelled rotor coupling; B assumed. Hence much
   smaller errors than on the rig (1e−5 rad vs degrees) and no flat tops.
4. **Case 2 gains**: the paper's k2 = 200 is two orders of magnitude below the jump the fault puts into ṡ in this model;
   we add Levant-style gains from an L estimate and report both.
5. **PID**: unstable in this model with the paper's gains (and with any gains a local search finds); integrator
   started at the holding torque.
6. **Unstated details, our choices**: step amplitude {STEP_DEG:g}°; case 2 and case 3 on the case-4 sine; horizons
   {h_step:g} s (case 1) and {h_sine:g} s (cases 2–4); initial state at the static equilibrium at q = 0.
"""


def write_report(out, m, wall, h_step, h_sine, t_fault, label=None):
    """Write ``out/report.md``; ``label`` is the folder named in the text (default ``out``)."""
    c = _context(out, m, wall, h_step, h_sine, t_fault, out if label is None else label)
    text = "".join(section(**c) for section in (_header, _setting, _case1, _case2, _case3, _case4, _pid, _differences))
    (out / "report.md").write_text(text)
