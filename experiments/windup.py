"""Windup where it bites: the four super-twisting laws through a temporary overload of one joint.

``python -m experiments.windup --out results/windup`` (options: ``--n``, ``--horizon``, ``--chunk``, ``--limits``,
``--gains``, ``--laws``; ``--figures-only`` redraws from the saved JSON).

A thin script over the public API. The disturbance is :func:`stjax.random_overload_disturbance` (the arm paper's
random-phase family plus one load pulse beyond the actuator limit, joint, sign, excess, start and duration drawn from
the key), the same keys for every configuration (common random numbers). The laws (explicit
:func:`stjax.arm_super_twisting`, :func:`stjax.arm_conditioned_st`, implicit :func:`stjax.arm_implicit_st`,
:func:`stjax.arm_conditioned_implicit_st`) run at the same gains: the tuned ones (``results/tuning/arm_st_default``
at 2.5 N m, ``results/tuning/arm_cst_default`` at its own limit, 1.6 N m) and the paper's (63, 1980, 2.9). Paper's
task, RK4 at dt = Ts = 1 ms, float64, the CPU fast path (``--engine fast``, the default; ``generic`` gives the same
to rounding).

Per realisation, from the engines' online window metrics (:mod:`stjax.metrics`, ``window_*``, which the engines add
for a disturbance with an overload window; ``e = q_ref - q`` at the samples, ``w0, w1`` the pulse's window
including its ramps; tests/test_window_metrics.py checks them against the recorded trajectory):

* ``peak_after``: ``max_j max_{t >= w1} |e_j|`` [rad], the peak error after the pulse has ended;
* ``recovery``: the time from ``w1`` until ``|e_j| <= 1e-3`` rad on every joint for good [s] (``inf``: not by the
  end of the horizon); ``recovery_0.1`` the same for the lost-tracking bound 0.1 rad;
* ``lost``: ``|e_j| > 0.1`` rad on some joint after the transient outside ``[w0, w1 + grace]``: before the pulse,
  or not back under the bound ``grace`` seconds after it;
* ``iae_from_pulse``: ``int_{w0}^{H} sum_j |e_j| dt`` [rad s];
* ``peak_during``: the peak error inside the window; ``saturated_during``: the share of the window's samples with the
  pulsed joint's command saturated (until commit 255063d: with any joint's; the 8 s study in ``results/windup`` was
  computed that way, from the recorded trajectory of the general engine).

Results go to ``OUT/windup.json`` after every configuration (a rerun skips the configurations present, and within
one resumes from the chunks in ``OUT/partial/``); ``OUT/pulse.png`` is one realisation (plain against conditioned,
the integrator replayed from the recorded states), ``OUT/summary.png`` the metrics.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import stjax
from stjax._progress import Progress

ROOT = Path(__file__).resolve().parents[1]
TUNED = {2.5: ROOT / "results/tuning/arm_st_default/tuned.json",
         "cst": ROOT / "results/tuning/arm_cst_default/tuned.json"}
LAWS = ("st", "cst", "ist", "cist")
LAW_NAMES = {"st": "explicit", "cst": "explicit, conditioned", "ist": "implicit", "cist": "implicit, conditioned"}
TOL, LOST_BOUND = 1e-3, 0.1  # [rad]


def cst_limit() -> float:
    return float(json.loads(TUNED["cst"].read_text())["torque_limit"])


def gains_of(source: str, lim: float) -> dict:
    """Per-joint ``k1, k2, slope``: ``"paper"``, or ``"tuned"``: arm-st's at 2.5 N m, arm-cst's at its limit."""
    if source == "paper":
        return {"k1": np.full(4, 63.0), "k2": np.full(4, 1980.0), "slope": np.full(4, 2.9)}
    path = TUNED[2.5] if abs(lim - 2.5) < 1e-9 else TUNED["cst"]
    d = json.loads(path.read_text())
    if abs(float(d["torque_limit"]) - lim) > 1e-9:
        raise SystemExit(f"windup: no tuned gains at {lim} N m (arm-st is tuned at 2.5, arm-cst at {cst_limit()}).")
    g = d["gains"]
    return {"k1": np.asarray(g["k1"]), "k2": np.asarray(g["k2"]), "slope": np.asarray(g["surface_slope"]),
            "from": str(path.relative_to(ROOT))}


def controller(arm, law, g, lim):
    kw = dict(k1=g["k1"], k2=g["k2"], slope=g["slope"])
    if law == "st":
        return stjax.arm_super_twisting(arm, **kw)
    if law == "cst":
        return stjax.arm_conditioned_st(arm, **kw, tau_max=lim)
    if law == "ist":
        return stjax.arm_implicit_st(arm, **kw, Ts=1e-3)
    return stjax.arm_conditioned_implicit_st(arm, **kw, tau_max=lim, Ts=1e-3)


def family(keys, lim):
    return jax.vmap(lambda k: stjax.random_overload_disturbance(k, 4, tau_max=lim))(keys)


def pulse_rate_bound(arm, task, lim, horizon=19.0, n_times=1901):
    """The pulse's share of the matched perturbation's rate along the reference, per joint ``i``: the largest
    ``|(M^-1)_ij| pi a_max / (2 ramp)`` over the times and the pulsed joint ``j`` (``a_max = tau_max + excess_max``;
    the edge's own rate times the inverse inertia; the ``d/dt M^-1`` term, at most ``|d/dt M^-1| a_max``, is
    small beside it and left out)."""
    fam = stjax.OVERLOAD_FAMILY
    ts = jnp.linspace(0.0, horizon, n_times)
    q = jax.vmap(lambda t: stjax.time_derivatives(task, t, 0)[0])(ts)
    minv = np.abs(np.asarray(jax.jit(jax.vmap(lambda x: jnp.linalg.inv(stjax.mass_matrix(arm, x))))(q))).max(0)
    edge = np.pi * (lim + fam["excess"][1]) / (2 * fam["ramp"])
    return {"edge_rate_N_m_per_s": float(edge), "L_pulse_per_joint": (minv.max(1) * edge).tolist(),
            "max_abs_Minv_along_reference": minv.tolist()}


def realisation_metrics(sol, dists) -> dict:
    """The per-realisation metrics of the module docstring from the engines' online window metrics
    (:mod:`stjax.metrics`, ``window_*``: per joint, reduced over the joints here)."""
    m = {k: np.asarray(v) for k, v in sol.metrics.items()}
    joint = np.asarray(jnp.argmax(jnp.abs(dists.amplitude), -1))
    w1 = np.asarray(dists.window[1])
    return {"peak_after": m["window_peak_error_after"].max(-1),
            "peak_during": m["window_peak_error_during"].max(-1),
            "saturated_during": np.take_along_axis(m["window_saturation_fraction"], joint[:, None], -1)[:, 0],
            "iae_from_pulse": m["window_iae_from"].sum(-1),
            "recovery": m["window_recovery_time"].max(-1),
            "recovery_0.1": m["window_recovery_time_to_bound"].max(-1),
            "lost": np.asarray(sol.status) == stjax.Status.LOST_TRACKING.value,
            "window_end": w1, "joint": joint, "duration": np.asarray(dists.duration)}


def summarise(m: dict, status) -> dict:
    ok = np.isin(np.asarray(status), (0, 3))
    s = {"n": int(ok.size), "n_failed": int((~ok).sum()), "lost_rate": float(np.mean(np.asarray(m["lost"], bool)[ok]))}
    for k in ("peak_after", "peak_during", "iae_from_pulse", "saturated_during", "recovery", "recovery_0.1"):
        v = np.asarray(m[k], float)[ok]
        fin = v[np.isfinite(v)]
        q = lambda p: float(np.quantile(v, p, method="inverted_cdf"))  # noqa: E731  (an order statistic: inf-safe)
        s[k] = {"mean": float(fin.mean()) if fin.size else None, "q50": q(0.5), "q95": q(0.95), "max": float(v.max()),
                "n_inf": int((~np.isfinite(v)).sum())}
    # The realisations whose pulse the actuator could not cover (a saturated command in at least half the window's
    # samples); in the others the base disturbance and the task's own torque pushed back by more than the excess.
    over = ok & (np.asarray(m["saturated_during"], float) >= 0.5)
    rec = np.asarray(m["recovery"], float)[over]
    s["overloaded"] = {"n": int(over.sum()), "lost_rate": float(np.mean(np.asarray(m["lost"], bool)[over])),
                       "recovery_q50": float(np.quantile(rec, 0.5, method="inverted_cdf")) if rec.size else None,
                       "peak_after_q50": float(np.quantile(np.asarray(m["peak_after"], float)[over], 0.5,
                                                           method="inverted_cdf")) if rec.size else None}
    return s


def run_config(arm, task, law, g, lim, keys, args, partial: Path) -> dict:
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, lim))
    ctrl = controller(arm, law, g, lim)
    done = dict(np.load(partial)) if partial.exists() else {}
    chunks = [keys[i:i + args.chunk] for i in range(0, len(keys), args.chunk)]
    n_done = min(int(done.get("n_chunks", 0)), len(chunks))
    if n_done:
        done = {k: v[:n_done * args.chunk] for k, v in done.items() if k != "n_chunks"}
    acc = {k: [v] for k, v in done.items()} if n_done else {}
    t0 = time.perf_counter()
    with Progress(len(chunks), f"{law} {lim:g} N m", initial=n_done, unit="chunk") as bar:
        for i, ks in enumerate(chunks[n_done:], start=n_done):
            d = family(ks, lim)
            sol = stjax.simulate_batch(plant, ctrl, task, d, horizon=args.horizon, dt=1e-3, backend=args.engine,
                                       transient_s=args.transient, window_grace_s=args.grace, recovery_tol=TOL)
            m = realisation_metrics(sol, d)
            m["status"] = np.asarray(sol.status)
            m["horizon_left"] = args.horizon - m["window_end"]
            for k, v in m.items():
                acc.setdefault(k, []).append(np.asarray(v))
            np.savez(partial, n_chunks=i + 1, **{k: np.concatenate(v) for k, v in acc.items()})
            bar.update(1)
    m = {k: np.concatenate(v) for k, v in acc.items()}
    s = summarise(m, m["status"])
    s["wall_s"] = time.perf_counter() - t0
    s["per_realisation"] = {k: np.asarray(v).tolist() for k, v in m.items()}
    return s


def one_realisation(arm, task, g, lim, key, horizon, laws=("st", "cst")):
    """One realisation's recorded trajectory per law, with the integrator ``z`` replayed from the recorded states
    (the controller is a pure function of its state and the sample: ``z[k+1] = z[k] + Ts dz/dt``)."""
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, lim))
    d = stjax.random_overload_disturbance(key, 4, tau_max=lim)
    out = {"window": [float(w) for w in d.window], "joint": int(np.argmax(np.abs(np.asarray(d.amplitude)))),
           "amplitude": float(np.max(np.abs(np.asarray(d.amplitude))))}
    for law in laws:
        c = controller(arm, law, g, lim)
        sol = stjax.simulate(plant, c, task, d, horizon=horizon, dt=1e-3, record_every=1)
        tr = {k: np.asarray(v) for k, v in sol.trajectory.items()}

        def step(z, xs):
            t, x = xs
            o = c(z, t, x, stjax.time_derivatives(task, t, c.ref_order))
            return z + 1e-3 * o.cstate_dot, z

        z0 = c.init(jnp.asarray(tr["x"][0]), stjax.time_derivatives(task, 0.0, c.ref_order))
        _, zs = jax.jit(lambda z, xs: jax.lax.scan(step, z, xs))(z0, (jnp.asarray(tr["t"]), jnp.asarray(tr["x"])))
        out[law] = {"t": tr["t"], "e": tr["q_ref"] - tr["q"], "tau": tr["tau"], "z": np.asarray(zs)}
    return out


def plot_pulse(rec, lim, path, title=""):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    j = rec["joint"]
    w0, w1 = rec["window"]
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for law, col in (("st", "tab:red"), ("cst", "tab:blue")):
        r = rec[law]
        ax[0].plot(r["t"], r["e"][:, j], col, lw=1, label=LAW_NAMES[law])
        ax[1].plot(r["t"], r["tau"][:, j], col, lw=0.8)
        ax[2].plot(r["t"], r["z"][:, j], col, lw=1)
    for a in ax:
        a.axvspan(w0, w1, color="0.85", zorder=0)
    ax[0].set_ylabel(f"e joint {j + 1} [rad]")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].axhline(lim, color="k", lw=0.5, ls="--")
    ax[1].axhline(-lim, color="k", lw=0.5, ls="--")
    ax[1].set_ylabel(f"applied tau {j + 1} [N m]")
    ax[2].set_ylabel(f"integrator z {j + 1} [rad/s^2]")
    ax[2].set_xlabel("t [s] (grey: the load pulse, ramps included)")
    ax[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_summary(results, path):
    """Top: the medians (and the tracking-loss share) per limit, gains and law; bottom: the distribution of the
    recovery time to 1e-3 rad per limit and gains (the curve ends below 1 where realisations did not recover)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfgs = results["configs"]
    groups = list(dict.fromkeys(k.rsplit("/", 1)[0] for k in cfgs))
    metrics = (("peak_after", "peak error after the pulse [rad], median", True),
               ("recovery", "recovery to 1e-3 rad [s], median (x at the top: not recovered)", False),
               ("iae_from_pulse", "IAE from the pulse on [rad s], median", True),
               ("lost_rate", "tracking loss outside the window (share)", False))
    colours = {"st": "tab:red", "cst": "tab:blue", "ist": "tab:orange", "cist": "tab:green"}
    fig, ax = plt.subplots(2, 4, figsize=(16, 7.5))
    width = 0.2
    for mi, (m, label, log) in enumerate(metrics):
        a = ax[0, mi]
        for li, law in enumerate(LAWS):
            for gi, gname in enumerate(groups):
                c = cfgs.get(f"{gname}/{law}")
                if c is None:
                    continue
                y = c[m] if m == "lost_rate" else c[m]["q50"]
                x = gi + (li - 1.5) * width
                if np.isfinite(y):
                    a.plot(x, y, "o", color=colours[law], label=LAW_NAMES[law] if gi == 0 else None)
                else:
                    a.plot(x, 1.0, "x", color=colours[law], ms=8, transform=a.get_xaxis_transform())
        a.set_xticks(range(len(groups)))
        a.set_xticklabels([g.replace("/", "\n") for g in groups], fontsize=8)
        a.set_title(label, fontsize=9)
        a.grid(alpha=0.3)
        if log:
            a.set_yscale("log")
    ax[0, 0].legend(fontsize=7)
    for gi, gname in enumerate(groups[:4]):
        a = ax[1, gi]
        for law in LAWS:
            c = cfgs.get(f"{gname}/{law}")
            if c is None:
                continue
            r = np.sort(np.asarray(c["per_realisation"]["recovery"], float))
            frac = np.arange(1, r.size + 1) / r.size
            fin = np.isfinite(r)
            a.step(r[fin], frac[fin], where="post", color=colours[law], label=LAW_NAMES[law])
        a.set_xlabel("recovery to 1e-3 rad after the pulse [s]")
        a.set_ylabel("share of realisations")
        a.set_title(gname, fontsize=9)
        a.set_ylim(0, 1)
        a.grid(alpha=0.3)
    ax[1, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/windup")
    p.add_argument("--n", type=int, default=1000, help="realisations per configuration")
    p.add_argument("--chunk", type=int, default=64)
    p.add_argument("--horizon", type=float, default=8.0, help="[s]; the pulse ends by 3.02 s")
    p.add_argument("--transient", type=float, default=0.5, help="[s] lost tracking is checked from here")
    p.add_argument("--grace", type=float, default=2.0, help="[s] after the window before lost tracking counts")
    p.add_argument("--limits", type=float, nargs="+", default=None, help="[N m] default: 2.5 and arm-cst's")
    p.add_argument("--gains", nargs="+", default=["tuned", "paper"], choices=["tuned", "paper"])
    p.add_argument("--laws", nargs="+", default=list(LAWS), choices=list(LAWS))
    p.add_argument("--engine", default="fast", choices=["fast", "generic", "pallas"],
                   help="the batch engine (each computes the window metrics online; pallas: the GPU kernel)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure-key", type=int, default=None, help="realisation index of pulse.png (default: chosen)")
    p.add_argument("--figures-only", action="store_true")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    out = Path(args.out)
    (out / "partial").mkdir(parents=True, exist_ok=True)
    path = out / "windup.json"
    limits = args.limits or [2.5, cst_limit()]
    arm = stjax.anthropomorphic_arm()
    task = stjax.arm_paper_task(arm)
    # fold_in, not split: the first n keys are the same for every n, so a run extended to more realisations reuses
    # the chunks already done.
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(args.seed), i))(jnp.arange(args.n))
    results = json.loads(path.read_text()) if path.exists() else {"configs": {}}
    command = "python -m experiments.windup " + " ".join(sys.argv[1:] if argv is None else argv)
    results.setdefault("commands", []).append(command)
    results["setting"] = {
        "command": command,
        "n": args.n, "horizon_s": args.horizon, "dt": 1e-3, "Ts": 1e-3, "integrator": "rk4", "float64": True,
        "engine": args.engine, "metrics": "online window metrics (stjax.metrics, window_*)", "seed": args.seed,
        "family": stjax.OVERLOAD_FAMILY, "transient_s": args.transient, "grace_s": args.grace,
        "recovery_tol_rad": TOL, "lost_bound_rad": LOST_BOUND, "limits": limits,
        "machine": f"{platform.machine()} {platform.processor() or ''} {jax.devices()[0]}".strip()}
    if not args.figures_only:
        for src in args.gains:
            for lim in limits:
                g = gains_of(src, lim)
                for law in args.laws:
                    name = f"{lim:g} N m/{src}/{law}"
                    c = results["configs"].get(name)
                    if c is not None and c["n"] >= args.n:
                        continue
                    part = out / "partial" / f"{lim:g}_{src}_{law}_chunk{args.chunk}.npz"
                    s = run_config(arm, task, law, g, lim, keys, args, part)
                    s.update(law=law, gains=src, limit=lim, gains_values={k: np.asarray(v).tolist() if k != "from"
                                                                          else v for k, v in g.items()})
                    results["configs"][name] = s
                    path.write_text(json.dumps(results, indent=1))
                    print(name, {k: s[k] for k in ("lost_rate", "peak_after", "recovery")}, file=sys.stderr,
                          flush=True)
    for c in results["configs"].values():  # the statistics again from the realisations (one definition)
        c.update(summarise(c["per_realisation"], c["per_realisation"]["status"]))
    L_base = json.loads(TUNED["cst"].read_text())["family"]["L_per_joint_worst"]
    results["bound"] = {f"{lim:g} N m": pulse_rate_bound(arm, task, lim) for lim in limits}
    results["bound"]["L_base_family_worst"] = L_base
    path.write_text(json.dumps(results, indent=1))
    plot_summary(results, out / "summary.png")
    lim = limits[-1]
    g = gains_of("tuned", lim)
    idx = args.figure_key if args.figure_key is not None else _figure_index(results, lim)
    rec = one_realisation(arm, task, g, lim, keys[idx], args.horizon)
    plot_pulse(rec, lim, out / "pulse.png",
               f"tuned arm-cst gains at {lim:g} N m, realisation {idx} (seed {args.seed}): a "
               f"{rec['amplitude']:.2f} N m pulse on joint {rec['joint'] + 1}")
    results["figure"] = {"realisation": int(idx), "limit": lim, "window": rec["window"], "joint": rec["joint"] + 1,
                         "amplitude": rec["amplitude"]}
    path.write_text(json.dumps(results, indent=1))


def _figure_index(results, lim):
    """A typical comparison, not a chosen extreme: among the realisations at the tuned gains at ``lim`` that the
    actuator could not cover (saturated in at least half the window) and that both the plain and the conditioned law
    recovered from, the one with the median difference of their recovery times."""
    st, cst = (results["configs"].get(f"{lim:g} N m/tuned/{law}") for law in ("st", "cst"))
    if st is None or cst is None:
        return 0
    a, b = (np.asarray(c["per_realisation"]["recovery"], float) for c in (st, cst))
    ok = np.isfinite(a) & np.isfinite(b) & (np.asarray(st["per_realisation"]["saturated_during"]) >= 0.5)
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return 0
    order = idx[np.argsort(b[idx] - a[idx], kind="stable")]
    return int(order[len(order) // 2])


if __name__ == "__main__":
    main()
