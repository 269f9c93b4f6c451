"""How far the arm moves the proper implicit super-twisting law's late |sigma| from its ``L T^2`` bound:
``python -m experiments.implicit_bound --out results/implicit_bound``.

The law guarantees ``|sigma| <= L T^2`` after finitely many steps for the sampled channel
``sigma[k+1] = sigma[k] + T (u[k] + w[k])`` whose lumped perturbation has ``|w[k+1] - w[k]| <= L T``. On the arm
``w[k]`` is not given: it is reconstructed from each run's recorded sigma and the law's input, replaying the law
(:func:`stjax.implicit_st_perturbation`), which makes the channel exact by definition. Its realised rate is
``L_hat = max |w[k+1] - w[k]| / T`` over the late window. It is split into

* the disturbance's part ``w_F = M(q)^-1 F(t, q, qd)`` along the simulated trajectory (trapezoid over the sample,
  from the recorded states), and
* the rest ``w - w_F``: the plant's motion between samples under the held torque (``M(q)``, the bias terms, the
  reference's and the surface's own motion inside the sample).

Runs (float64, RK4, the paper's task, 2.5 N m, the general engine, ``record_every = 1``; 10 s, the late window from
5 s on):

* designs: the paper's gains (63, 1980, slope 2.9) and the tuned arm-ist design of
  ``results/tuning/implicit_vs_explicit`` (w_chattering = 0.02);
* disturbances: the paper's ``F = -0.8 cos(2t + 0.5 q + 0.2 qd)`` and the first 3 held-out realisations of the
  random-phase family (key 1000, ``fold_in(key, i)``), each state-dependent and frozen along the reference
  ``F(t, q*(t), qd*(t))``;
* (a) state-dependent against frozen; (b) Ts = dt = 1 ms against dt = Ts / 4 (four RK4 steps inside each held
  sample) and a run without disturbance (the plant's motion alone); (c) a constant set point with a constant and a
  ramp torque disturbance, where the channel's late sigma is known (0 and ``T^2 (M^-1 rho)_j``);
* Ts = dt in 0.5, 1, 2, 5 ms: late max |sigma| against T, with the family's ``L T^2``; the explicit law at the
  paper's gains beside it;
* the inner (deadbeat) branch's spectral radius per joint on the arm's sampled surface (:func:`inner_branch_matrix`:
  unstable for ``slope T > 1/2``), for each design and period.

Writes ``OUT/implicit_bound.json`` and ``OUT/implicit_bound.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import stjax

TRANSIENT = 5.0
TAU_MAX = 2.5
N_RANDOM = 3  # realisations of the random-phase family beside the paper's F


class AlongReference(stjax.Disturbance):
    """``F(t, q*(t), qd*(t))``: a manipulator disturbance evaluated along the task's reference instead of the state
    (the same torque signal with its state dependence removed)."""

    base: stjax.Disturbance
    task: eqx.Module

    def __call__(self, t, q, qd):
        r = stjax.time_derivatives(self.task, t, 1)
        return self.base(t, r[0], r[1])


class RampTorque(stjax.Disturbance):
    """``F = offset + rate t`` [N m], per joint (a constant for ``rate = 0``)."""

    offset: jax.Array
    rate: jax.Array

    def __call__(self, t, q, qd):
        return self.offset + self.rate * t


def _disturbances(n_dof):
    """The paper's F and the first N_RANDOM held-out realisations of the random-phase family, stacked."""
    key = jax.random.PRNGKey(1000)
    ds = [stjax.arm_paper_disturbance(n_dof)] + [stjax.random_phase_disturbance(jax.random.fold_in(key, i), n_dof)
                                                 for i in range(N_RANDOM)]
    return jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(x, jnp.float64) for x in a]), *ds)


def _designs():
    f = Path("results/tuning/implicit_vs_explicit/implicit_vs_explicit.json")
    paper = {"k1": np.full(4, 63.0), "k2": np.full(4, 1980.0), "slope": np.full(4, 2.9)}
    out = {"paper": paper}
    if f.exists():
        pt = [p for p in json.loads(f.read_text())["front"]["implicit"] if p["w_chattering"] == 0.02][0]["gains"]
        out["tuned_arm_ist"] = {"k1": np.asarray(pt["k1"]), "k2": np.asarray(pt["k2"]),
                                "slope": np.asarray(pt["surface_slope"])}
    return out


def _simulate(arm, task, gains, dists, *, Ts, dt, horizon, law="implicit", frozen=False):
    """Trajectories (NumPy, leading axes design x disturbance) of the law for each design and disturbance."""
    plant = stjax.ManipulatorPlant(arm, tau_max=jnp.full(arm.n_dof, TAU_MAX))
    G = {k: jnp.stack([jnp.asarray(g[k]) for g in gains]) for k in ("k1", "k2", "slope")}

    def one(g, d):
        if law == "implicit":
            ctrl = stjax.arm_implicit_st(arm, k1=g["k1"], k2=g["k2"], slope=g["slope"], Ts=Ts)
        else:
            ctrl = stjax.arm_super_twisting(arm, k1=g["k1"], k2=g["k2"], slope=g["slope"])
        dist = AlongReference(d, task) if frozen else d
        sol = stjax.simulate(plant, ctrl, task, dist, horizon=horizon, dt=dt, Ts=Ts, transient_s=TRANSIENT,
                             record_every=1)
        tr = sol.trajectory
        return {"t": tr["t"], "q": tr["q"], "qd": tr["qd"], "sigma": tr["sigma"], "tau": tr["tau"],
                "status": sol.status}

    f = jax.jit(jax.vmap(lambda g: jax.vmap(lambda d: one(g, d))(dists)))
    t0 = time.perf_counter()
    out = jax.tree_util.tree_map(np.asarray, f(G))
    return out, time.perf_counter() - t0


@eqx.filter_jit
def _own_rate(arm, F, ts, q, qd, qdd):
    """The realisation's own ``max |d/dt (M^-1 F)|`` along the reference (:func:`stjax.arm_perturbation_derivative`)."""
    return jnp.abs(jax.vmap(lambda s, a, b, c: stjax.arm_perturbation_derivative(arm, F, s, a, b, c))(
        ts, q, qd, qdd)).max(0)


def _analyse(arm, task, tr, gains, dists, Ts, frozen=False):
    """Per design, disturbance and joint: late max |sigma|, the realised L_hat of the reconstructed lumped w and of
    its two parts, the identity sigma[k] = T (w[k-1] - w[k-2]), and the realisation's own along-reference L."""
    minv = jax.jit(jax.vmap(jax.vmap(jax.vmap(lambda q: jnp.linalg.inv(stjax.mass_matrix(arm, q))))))
    t = tr["t"][0, 0]
    late = t >= TRANSIENT
    Minv = np.asarray(minv(jnp.asarray(tr["q"])))
    nd, nr = tr["sigma"].shape[:2]
    refs = jax.jit(jax.vmap(lambda s: stjax.time_derivatives(task, s, 2)))(jnp.asarray(t))
    out = []
    for i in range(nd):
        g = gains[i]
        rows = []
        for r in range(nr):
            d = jax.tree_util.tree_map(lambda a: a[r], dists)
            sig = tr["sigma"][i, r]
            w, u, v = (np.asarray(a) for a in stjax.implicit_st_perturbation(sig, g["k1"], g["k2"], Ts))
            if frozen:
                F = np.asarray(jax.vmap(d)(jnp.asarray(t), refs[:, 0], refs[:, 1]))
            else:
                F = np.asarray(jax.vmap(d)(jnp.asarray(t), jnp.asarray(tr["q"][i, r]), jnp.asarray(tr["qd"][i, r])))
            wF_pt = np.einsum("kij,kj->ki", Minv[i, r], F)
            wF = 0.5 * (wF_pt[1:] + wF_pt[:-1])  # the sample average, by the trapezoid rule
            rest = w - wF
            lw = late[:-1]
            rate = lambda a: np.abs(np.diff(a[lw], axis=0)).max(0) / Ts  # noqa: E731
            ident = sig[2:] - Ts * (w[1:] - w[:-1])  # eq. 15's steady state: sigma[k] = T (w[k-1] - w[k-2])
            own = np.asarray(_own_rate(arm, d, jnp.asarray(t[late]), refs[late, 0], refs[late, 1], refs[late, 2]))
            inner = np.abs(sig[late]) <= g["k2"] * Ts * Ts
            rows.append({
                "status": stjax.STATUS_NAMES[int(tr["status"][i, r])],
                "late_max_abs_sigma": np.abs(sig[late]).max(0).tolist(),
                "L_hat": rate(w).tolist(), "L_hat_disturbance_part": rate(wF).tolist(),
                "L_hat_rest": rate(rest).tolist(),
                "L_own_along_reference": own.tolist(),
                "identity_residual_max": float(np.abs(ident[late[2:]]).max()),
                "inner_branch_fraction": inner.mean(0).tolist(),
                "peak_torque": np.abs(tr["tau"][i, r][late]).max(0).tolist(),
            })
        out.append(rows)
    return out


def _summary(rows, L_family, Ts):
    """Ratios per run: late max |sigma| over L T^2 for the family's L and for L_hat."""
    for row in rows:
        s = np.asarray(row["late_max_abs_sigma"])
        row["ratio_to_family_L_T2"] = (s / (L_family * Ts * Ts)).tolist()
        row["ratio_to_L_hat_T2"] = (s / (np.asarray(row["L_hat"]) * Ts * Ts)).tolist()
        row["L_hat_over_L_family"] = (np.asarray(row["L_hat"]) / L_family).tolist()
        row["L_hat_over_L_own"] = (np.asarray(row["L_hat"]) / np.asarray(row["L_own_along_reference"])).tolist()
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/implicit_bound")
    p.add_argument("--horizon", type=float, default=10.0)
    p.add_argument("--periods", type=float, nargs="*", default=[0.5e-3, 1e-3, 2e-3, 5e-3])
    p.add_argument("--no-resume", action="store_true", help="rerun every run (default: keep those in OUT's JSON)")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    arm = stjax.anthropomorphic_arm()
    task = stjax.arm_paper_task(arm)
    H = args.horizon
    designs = _designs()
    names, gains = list(designs), list(designs.values())
    dists = _disturbances(arm.n_dof)
    dist_names = ["paper"] + [f"random_phase_{i}" for i in range(N_RANDOM)]
    fam = stjax.family_rate_bound(arm, task, horizon=19.0)
    L_fam = np.asarray(fam["worst"])
    fam_h = stjax.family_rate_bound(arm, task, horizon=H, n_times=int(round(H * 100)) + 1, n_samples=0)
    res = {"command": "python -m experiments.implicit_bound " + " ".join(argv if argv is not None else sys.argv[1:]),
           "machine": platform.platform(), "horizon_s": H, "transient_s": TRANSIENT, "torque_limit": TAU_MAX,
           "designs": {k: {kk: np.asarray(vv).tolist() for kk, vv in v.items()} for k, v in designs.items()},
           "disturbances": dist_names,
           "L_family_worst": L_fam.tolist(), "L_family_sampled": np.asarray(fam["sampled"]).tolist(),
           f"L_family_worst_first_{H:g}s": np.asarray(fam_h["worst"]).tolist(),
           "L_family_source": "stjax.family_rate_bound(arm, task, horizon=19)['worst']: the certificates' per-joint "
                              "L (exact supremum over the random-phase family along the reference)",
           "eq15_holds_for_L_family": {k: np.asarray(stjax.seeber_andritsch_2025_implicit(v["k1"], v["k2"], L_fam))
                                       .tolist() for k, v in designs.items()},
           "runs": {}, "timings_s": {}}

    f = out / "implicit_bound.json"
    old = json.loads(f.read_text()) if f.exists() and not args.no_resume else {}
    if old.get("command") == res["command"]:  # resume: the runs already analysed are kept
        for k in ("runs", "timings_s", "explicit_paper_gains", "constant_and_ramp"):
            if k in old:
                res[k] = old[k]

    def done(label):
        return label in res["runs"]

    def record(label, rows_by_design, wall, Ts, dt, extra=None):
        res["runs"][label] = {"Ts": Ts, "dt": dt, **(extra or {}),
                              "by_design": {names[i]: dict(zip(dist_names, _summary(rows_by_design[i], L_fam, Ts)))
                                            for i in range(len(rows_by_design))}}
        res["timings_s"][label] = wall
        (out / "implicit_bound.json").write_text(json.dumps(res, indent=1))
        print(label, f"{wall:.0f} s", file=sys.stderr, flush=True)

    # (a) and the T sweep: state-dependent at every period; frozen at 1 ms.
    for Ts in args.periods:
        if not done(f"state_Ts{Ts * 1e3:g}ms"):
            tr, wall = _simulate(arm, task, gains, dists, Ts=Ts, dt=Ts, horizon=H)
            record(f"state_Ts{Ts * 1e3:g}ms", _analyse(arm, task, tr, gains, dists, Ts), wall, Ts, Ts)
    if not done("frozen_Ts1ms"):
        tr, wall = _simulate(arm, task, gains, dists, Ts=1e-3, dt=1e-3, horizon=H, frozen=True)
        record("frozen_Ts1ms", _analyse(arm, task, tr, gains, dists, 1e-3, frozen=True), wall, 1e-3, 1e-3)
    # (b) four RK4 steps inside each held sample; no disturbance (the plant's motion between samples alone).
    if not done("state_Ts1ms_dt0.25ms"):
        tr, wall = _simulate(arm, task, gains, dists, Ts=1e-3, dt=0.25e-3, horizon=H)
        record("state_Ts1ms_dt0.25ms", _analyse(arm, task, tr, gains, dists, 1e-3), wall, 1e-3, 0.25e-3)
    if not done("no_disturbance_Ts1ms"):
        zero = jax.tree_util.tree_map(lambda a: a[:1] * 0.0, dists)  # amplitude 0: F = 0
        tr, wall = _simulate(arm, task, gains, zero, Ts=1e-3, dt=1e-3, horizon=H)
        rows = _analyse(arm, task, tr, gains, zero, 1e-3)
        for r in rows:
            for row in r:
                row.pop("L_own_along_reference")
        res["runs"]["no_disturbance_Ts1ms"] = {"Ts": 1e-3, "dt": 1e-3, "by_design": {
            names[i]: {"none": rows[i][0]} for i in range(len(rows))}}
        res["timings_s"]["no_disturbance_Ts1ms"] = wall
        f.write_text(json.dumps(res, indent=1))
    # the explicit law at the paper's gains over the same periods
    expl = res.get("explicit_paper_gains", {})
    for Ts in args.periods:
        if f"{Ts * 1e3:g}ms" in expl:
            continue
        tr, wall = _simulate(arm, task, gains[:1], dists, Ts=Ts, dt=Ts, horizon=H, law="explicit")
        late = tr["t"][0, 0] >= TRANSIENT
        expl[f"{Ts * 1e3:g}ms"] = {"Ts": Ts, "late_max_abs_sigma": {
            dist_names[r]: np.abs(tr["sigma"][0, r][late]).max(0).tolist() for r in range(len(dist_names))},
            "status": [stjax.STATUS_NAMES[int(s)] for s in tr["status"][0]], "wall_s": wall}
        print("explicit", Ts, f"{wall:.0f} s", file=sys.stderr, flush=True)
        res["explicit_paper_gains"] = expl
        f.write_text(json.dumps(res, indent=1))
    # (c) a constant set point with a constant and a ramp torque disturbance.
    if "constant_and_ramp" not in res:
        res["constant_and_ramp"] = _constant_ramp(arm, task, gains, names)
    res["scaling"] = _scaling(res, args.periods, names, dist_names)
    res["inner_branch"] = _inner_branch(designs, args.periods)
    res["wall_s"] = time.perf_counter() - t_all
    res["load_avg_end"] = os.getloadavg()
    (out / "implicit_bound.json").write_text(json.dumps(res, indent=1))
    _plot(out / "implicit_bound.png", res, args.periods, names, dist_names, L_fam)
    print(f"wrote {out / 'implicit_bound.json'} ({res['wall_s']:.0f} s)")
    return 0


def _constant_ramp(arm, task, gains, names, Ts=1e-3, horizon=8.0):
    """At the paper task's start posture held still, ``F = 0.3`` N m and ``F = 0.05 t`` N m: the channel's
    ``w = M(q*)^-1 F`` is constant, then a ramp of slope ``M(q*)^-1 rho``, so the law's late sigma is 0 and
    ``T^2 (M^-1 rho)_j`` (eq. 15's ``x[k] = T (w[k-1] - w[k-2])``)."""
    q_star = np.asarray(task(0.0))
    still = stjax.StepJointTask(target=q_star)
    n = arm.n_dof
    rho = np.full(n, 0.05)
    ds = RampTorque(offset=jnp.stack([jnp.full(n, 0.3), jnp.zeros(n)]), rate=jnp.stack([jnp.zeros(n), rho]))
    tr, wall = _simulate(arm, still, gains, ds, Ts=Ts, dt=Ts, horizon=horizon)
    late = tr["t"][0, 0] >= TRANSIENT
    minv = np.linalg.inv(np.asarray(stjax.mass_matrix(arm, jnp.asarray(q_star))))
    pred = Ts * Ts * (minv @ rho)
    out = {"q_star": q_star.tolist(), "Ts": Ts, "horizon_s": horizon, "ramp_rate_Nm_per_s": rho.tolist(),
           "constant_Nm": 0.3, "predicted_ramp_sigma": pred.tolist(), "wall_s": wall}
    for i, nm in enumerate(names):
        sc, sr = tr["sigma"][i, 0][late], tr["sigma"][i, 1][late]
        out[nm] = {"constant_late_max_abs_sigma": np.abs(sc).max(0).tolist(),
                   "ramp_late_sigma_mean": sr.mean(0).tolist(),
                   "ramp_late_sigma_rel_dev_from_prediction_max": (np.abs(sr - pred).max(0) / np.abs(pred)).tolist(),
                   "status": [stjax.STATUS_NAMES[int(s)] for s in tr["status"][i]]}
    return out


def inner_branch_matrix(slope, T):
    """One joint of the arm under the implicit law's inner (deadbeat) branch, with an exact equivalent control and
    the commanded acceleration held over the sample: ``e'' = u[k] - slope e'[k]`` inside it (e = q_ref - q, no
    disturbance), ``u[k] = v[k] - 2 sigma[k] / T``, ``v[k+1] = v[k] - sigma[k] / T``, ``sigma = e' + slope e``. The
    exact sampled map of the state ``(e, e', v)``. Its ``det(A + I) = 2 - 4 slope T``: an eigenvalue crosses -1 at
    ``slope T = 1/2``, beyond which the deadbeat branch is unstable (the continuous-time channel ``sigma' = u`` that
    eq. 13 assumes holds only as ``slope T -> 0``: the held acceleration leaves ``slope e'`` frozen at ``e'[k]``)."""
    a = np.array([-2.0 * slope / T, -(2.0 / T + slope), 1.0])  # the held acceleration error e'' in the state
    return np.vstack([np.array([1.0, T, 0.0]) + 0.5 * T * T * a, np.array([0.0, 1.0, 0.0]) + T * a,
                      np.array([-slope / T, -1.0 / T, 1.0])])


def _inner_branch(designs, periods):
    out = {"matrix": inner_branch_matrix.__doc__.split(". The")[0], "threshold_slope_T": 0.5}
    for nm, g in designs.items():
        out[nm] = {}
        for T in periods:
            rad = [float(np.abs(np.linalg.eigvals(inner_branch_matrix(sl, T))).max()) for sl in np.asarray(g["slope"])]
            out[nm][f"{T * 1e3:g}ms"] = {"slope_T": (np.asarray(g["slope"]) * T).tolist(), "spectral_radius": rad,
                                          "stable": [r < 1.0 for r in rad]}
    return out


def _scaling(res, periods, names, dist_names):
    """Log-log slope of late max |sigma| against T (least squares over the periods), per design, disturbance and
    joint; and the same for L_hat (0 where the rate does not depend on T)."""
    out = {}
    lt = np.log(np.asarray(periods))
    for nm in names:
        out[nm] = {}
        for dn in dist_names:
            s = np.asarray([res["runs"][f"state_Ts{T * 1e3:g}ms"]["by_design"][nm][dn]["late_max_abs_sigma"]
                            for T in periods])
            Lh = np.asarray([res["runs"][f"state_Ts{T * 1e3:g}ms"]["by_design"][nm][dn]["L_hat"] for T in periods])
            out[nm][dn] = {"sigma_slope": np.polyfit(lt, np.log(s), 1)[0].tolist(),
                           "L_hat_slope": np.polyfit(lt, np.log(Lh), 1)[0].tolist()}
            small = np.asarray(periods) <= 2e-3  # where slope T < 1/2 on every joint of both designs
            if small.sum() >= 2:
                out[nm][dn]["sigma_slope_T_le_2ms"] = np.polyfit(lt[small], np.log(s[small]), 1)[0].tolist()
    ex = res.get("explicit_paper_gains", {})
    if ex:
        small = np.asarray(periods) <= 2e-3
        out["explicit_paper_gains_T_le_2ms"] = {dn: np.polyfit(lt[small], np.log(np.asarray(
            [ex[f"{T * 1e3:g}ms"]["late_max_abs_sigma"][dn] for T in np.asarray(periods)[small]])), 1)[0].tolist()
            for dn in dist_names}
        out["explicit_paper_gains"] = {dn: np.polyfit(lt, np.log(np.asarray(
            [ex[f"{T * 1e3:g}ms"]["late_max_abs_sigma"][dn] for T in periods])), 1)[0].tolist() for dn in dist_names}
    return out


def _plot(path, res, periods, names, dist_names, L_fam):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = np.asarray(periods)
    fig, axs = plt.subplots(1, 4, figsize=(16, 4), sharey=True)
    for j, ax in enumerate(axs):
        for i, nm in enumerate(names):
            for r, dn in enumerate(dist_names):
                s = [res["runs"][f"state_Ts{t * 1e3:g}ms"]["by_design"][nm][dn]["late_max_abs_sigma"][j] for t in T]
                lh = [res["runs"][f"state_Ts{t * 1e3:g}ms"]["by_design"][nm][dn]["L_hat"][j] * t * t for t in T]
                ax.loglog(T * 1e3, s, "o-" if i == 0 else "s-", color=f"C{r}", lw=0.8, ms=3,
                          label=f"{nm}, {dn}" if j == 0 else None, alpha=0.9 if i == 0 else 0.6)
                if r == 0:
                    ax.loglog(T * 1e3, lh, "x", color="k" if i == 0 else "grey", ms=5,
                              label=f"L_hat T^2 ({nm}, paper F)" if j == 0 else None)
        if "explicit_paper_gains" in res:
            ex = [res["explicit_paper_gains"][f"{t * 1e3:g}ms"]["late_max_abs_sigma"]["paper"][j] for t in T]
            ax.loglog(T * 1e3, ex, "v--", color="m", lw=0.8, ms=4, label="explicit, paper gains, paper F" if j == 0
                      else None)
        ax.loglog(T * 1e3, L_fam[j] * T * T, "k-", lw=1.5, label="family L T^2" if j == 0 else None)
        ax.set_xticks(T * 1e3, [f"{t * 1e3:g}" for t in T])
        ax.minorticks_off()
        ax.set_title(f"joint {j + 1} (family L = {L_fam[j]:.0f})", fontsize=9)
        ax.set_xlabel("T = Ts = dt [ms]")
    axs[0].set_ylabel("late max |sigma| [rad/s] (t >= 5 s)")
    fig.legend(fontsize=6, loc="lower center", ncol=6)
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
