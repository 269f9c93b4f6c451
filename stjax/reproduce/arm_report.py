"""The text of the arm reproduction's ``report.md``: Table 2 beside the paper's, the other measures, the diagnosed
failures and every difference from the paper with its cause (numbers from ``metrics.json``)."""

from __future__ import annotations

import os

DT = 1e-3

# The arm paper's Table 2 (sums over samples, per joint).
PAPER_TABLE2 = {
    "PD+": {"IE": [-7e-3, -7.61e-2, 0.528, -0.609], "IAE": [0.317, 0.434, 0.984, 1.181],
            "MSE": [3.4e-7, 1.1e-6, 2e-5, 2.6e-5]},
    "ST": {"IE": [1.1e-2, -9.4e-2, 0.508, -0.598], "IAE": [0.011, 0.095, 0.509, 0.599],
           "MSE": [9e-9, 6.8e-7, 1.9e-5, 2.2e-5]},
}
PAPER_CLAIMS = {"PD+ max |e|": "bounded by 0.05 rad", "ST max |e|": "bounded by 1e-4 rad",
                "PD+ workspace": "bounded by 0.02 m", "ST workspace": "4e-5 m"}


def fmt(v):
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def write_report(out, m, wall, label=None):
    """Write ``out/report.md``; ``label`` is the folder named in the text (default ``out``)."""
    label = out if label is None else label
    st, pd = m["ST"], m["PD+"]
    rows = []
    for metric, ours_sum, ours_int in (("IE", "ie_sum", "ie_integral"), ("IAE", "iae_sum", "iae_integral"),
                                       ("MSE", "mse", None)):
        rows.append(
            f"| {metric} | {fmt(PAPER_TABLE2['PD+'][metric])} | {fmt(pd[ours_sum])}"
            f"{'' if ours_int is None else ' / ' + fmt(pd[ours_int])} | {fmt(PAPER_TABLE2['ST'][metric])} | "
            f"{fmt(st[ours_sum])}{'' if ours_int is None else ' / ' + fmt(st[ours_int])} |")
    fail_lines = []
    for name, f in m["diagnosed_failures"].items():
        fail_lines.append(f"- **{name}**: status `{f['status']}` at t = {f['fail_time_s']:.3g} s ({f['run']}).  "
                          f"Diagnosis before running: {f['diagnosis']}")
        if "with_2.5Nm_limit" in f:
            w = f["with_2.5Nm_limit"]
            fail_lines.append(f"  With the 2.5 N·m limit it does not blow up (status `{w['status']}`) but chatters between the limits: "
                              f"max |e| {fmt(w['max_abs_error'])} rad, saturated "
                              f"{fmt(w['saturation_fraction'])} of the samples.")
    text = f"""# Arm paper reproduction (Ibarra et al. 2022)

Command: `stjax reproduce arm --out {label}` — wall time {wall:.1f} s including compilation, on {os.cpu_count()} CPU
cores with a load average of {m['load_average_at_start']:.1f} at the start (other jobs were sharing the cores when
this figure exceeds 2).

Plant: the Table 1 arm (RK4, dt = {DT:g} s), F(t, q, q̇) = −0.8 cos(2t + 0.5q + 0.2q̇) N·m per joint, the 19 s task
through exact inverse kinematics (pitch −0.3 rad), start on the reference. Torque limit 2.5 N·m per joint
(assumed; the paper gives none) — never reached (saturation fraction ST {fmt(st['saturation_fraction'])},
PD+ {fmt(pd['saturation_fraction'])}).

## Table 2, laid out like the paper's — per joint [J1, J2, J3, J4]

Ours: the paper's definition (sum over the 19 000 samples) / the time-integral form (sum × dt).

| EM | PD+ (paper) | PD+ (ours: sum / integral) | ST (paper) | ST (ours: sum / integral) |
|---|---|---|---|---|
{chr(10).join(rows)}

## Other measures

| | PD+ | ST | paper |
|---|---|---|---|
| max \\|e\\| over 19 s [rad] | {fmt(pd['max_abs_error'])} | {fmt(st['max_abs_error'])} | PD+ "bounded by 0.05", ST "bounded by 1e−4" |
| max \\|e\\| for t ≥ 5 s [rad] | {fmt(pd['max_abs_error_after_5s'])} | {fmt(st['max_abs_error_after_5s'])} | |
| max workspace error [m] | {pd['max_workspace_error']:.3g} | {st['max_workspace_error']:.3g} | PD+ 0.02, ST 4e−5 |
| max workspace error for t ≥ 5 s [m] | {pd['max_workspace_error_after_5s']:.3g} | {st['max_workspace_error_after_5s']:.3g} | |
| peak torque [N·m] | {fmt(pd['peak_torque'])} | {fmt(st['peak_torque'])} | "within commercial actuator values" |
| RMS torque [N·m] | {fmt(pd['rms_torque'])} | {fmt(st['rms_torque'])} | |
| chattering index (TV of τ per s) [N·m/s] | {fmt(pd['chattering_index'])} | {fmt(st['chattering_index'])} | |
| reaching time of σ (last \\|σ\\| > 1e−2) [s] | – | {fmt(st['reaching_time'])} | "finite time" (Fig. 19) |

## Diagnosed failures

{chr(10).join(fail_lines)}

## Differences from the paper, and their causes

1. **The sign of the super-twisting integrator.** The paper prints ω̇ = −k2 sign(σ) (eqs. 24, 34). With its own σ and τ
   that sign destabilises the loop (above: it fails within the first two seconds). We use ω̇ = +k2 sign(σ), which
   gives the canonical super-twisting σ-dynamics that Theorem 1 is about.
2. **Inverse kinematics.** The paper's wrist-centre construction with a fixed R_Ψ is exact only for y = 0 and puts
   the tool up to ~7 mm off the path along this task; we use the consistent IK (FK(IK(p)) = p to 1e−16 m). Our
   workspace errors are therefore errors of the controller alone.
3. **Initial conditions** are not stated in the paper. We start exactly on the reference, moving with it. The large
   reaching transient on joint 4 in the first second (max |e4| = {st['max_abs_error'][3]:.3g} rad for ST) comes from
   the disturbance being unknown at t = 0: the ST integrator starts at ω = 0 while M⁻¹F on joint 4 is of order
   0.8 N·m / 3e−3 kg·m² ≈ 260 rad/s². The paper's ST bound "1e−4 rad" holds for us only after the transient
   (t ≥ 5 s: {fmt(st['max_abs_error_after_5s'])} rad — joints 2–4 are a few 1e−4, not below 1e−4), and the
   workspace error of 4e−5 m only after it ({st['max_workspace_error_after_5s']:.2g} m for t ≥ 5 s, but
   {st['max_workspace_error']:.2g} m during the first second).
4. **Sampling.** ST is simulated as the paper's 1 ms fixed step with a zero-order-hold controller. The paper's PD+
   torque gains make the loop stiff: the fastest closed-loop mode is ≈ kv/λ_min(M) ≈ 6e3 1/s, so a PD+ sampled at
   1 ms, or integrated by explicit RK4 at 1 ms, diverges (diagnosed above). We simulate PD+ in continuous time with
   the L-stable SDIRK2 at 1 ms; on the first second it agrees with explicit RK4 at dt = 2.5e−5 s to 6.6e−5 rad in
   max |e| (RK4 [0.01975, 0.02406, 0.02195, 0.04919], SDIRK2 [0.01975, 0.02406, 0.02188, 0.04919] rad) at a
   quarter of the cost of the largest stable RK4 step (`results/pd_integrator_choice/`).
5. **Metric magnitudes.** The paper calls IE, IAE, MSE sums over samples (eqs. 61–63), but its values cannot be sums
   over 19 000 samples at 1 ms: a PD+ error of ~0.02 rad (its own Fig. 14) summed over 19 000 samples is ~10²,
   not 0.3–1.2. The paper's numbers are of the size of the time-integral form (sum × dt), which we report beside the
   sums; for PD+ on joint 1, where the initial transient plays no part, the integral is {pd['iae_integral'][0]:.3f}
   against the paper's 0.317. Likewise its MSE values (≤ 2.6e−5 rad²) are below what its own error plots imply for
   PD+ (an error of ~0.02 rad gives an MSE of ~4e−4 rad²).
6. **Where we agree.** PD+'s error stays between 0.01 and 0.05 rad (max over 19 s {fmt(pd['max_abs_error'])} rad,
   the paper: "bounded by 0.05 rad"); ST's IAE is below PD+'s on every joint; ST's control is continuous and peaks at
   {max(st['peak_torque']):.2f} N·m.
7. **Friction** B = 0.1668e−9 N·m·s/rad as printed (negligible; probably a unit slip in the paper).

## The arm moving

`arm_st.gif`: the arm under super-twisting on the paper's task (the reference as a grey ghost), 48 frames over the
whole horizon, drawn by `stjax.render_arm_gif` (MuJoCo's offscreen renderer when `MUJOCO_GL` is `egl` or
`osmesa`, matplotlib's 3-D renderer otherwise).

![the arm under super-twisting](arm_st.gif)
"""
    (out / "report.md").write_text(text)
