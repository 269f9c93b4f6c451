"""The exoskeleton at Ts = 10 ms: explicit against proper implicit STSMC (lam = -1/2), each tuned with the library on
the same problem, compared on the same held-out realisations of the case-2 fault family:
``python -m experiments.exo_implicit_10ms --out results/exo_implicit_10ms``.

1. ``stjax.tune.run_preset("exo-ist", cfg)`` twice, ``kind = "ist"`` (implicit) and ``kind = "st"`` (explicit), with
   exo-istsmc's recipe otherwise (CPU scale: 36 iterations x 13 designs x 8 realisations of 3 s for ZO-Adam, CMA-ES
   and random search at the same rollouts; 64 held-out realisations x 15 s, key 1000), the hand grid off.
   Each run writes ``OUT/{ist,st}/tuned.json`` and resumes from its checkpoint.
2. The held-out realisations again (``stjax.monte_carlo``, reloading the runs' chunks where they match) for the
   designs compared -- each law's ZO-Adam and CMA-ES designs, the paper's gains (k1 = 40, k2 = 200 on the triple
   pole at -5) under each law, and exo-istsmc's tuned ISTSMC (``results/tuning/exo_istsmc_default``, lam in
   (-1/2, 0)) as a reference -- keeping the per-realisation metrics: IAE, max |e| after the 1 s transient,
   chattering index, lost tracking, and the paired comparison on each realisation.
3. The paper's case 2 itself (gain 1.5 on joint 2 from 5.9 s) for the tuned designs, with a figure.

Writes ``OUT/compare.json`` and ``OUT/compare.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np


def _held_metrics(mc) -> dict:
    m = {k: np.asarray(v) for k, v in mc.metrics.items()}
    st = np.asarray(mc.status)
    ok = (st == 0) | (st == 3)
    iae = np.where(ok, m["iae_integral"].sum(1), np.inf)
    emax = m["max_abs_error_after_transient"]  # (n, 2)
    chat = m["chattering_index"].sum(1)
    fin = np.isfinite(iae)
    return {"n": int(st.size), "n_failed": int((~ok).sum()), "n_lost": int((st != 0).sum()),
            "iae_mean": float(iae[fin].mean()), "iae_p95": float(np.quantile(iae, 0.95, method="higher")),
            "iae_max": float(iae.max()),
            "max_abs_error_after_transient_max": emax[fin].max(0).tolist(),
            "max_abs_error_after_transient_mean": emax[fin].mean(0).tolist(),
            "chattering_index_mean": float(chat[fin].mean()),
            "chattering_index_per_joint_mean": m["chattering_index"][fin].mean(0).tolist(),
            "peak_torque": float(m["peak_torque"][fin].max()),
            "_iae": iae, "_emax": emax.max(1), "_chat": chat}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/exo_implicit_10ms")
    p.add_argument("--config", nargs="*", default=[], metavar="KEY=JSON",
                   help="recipe overrides for both runs (e.g. iterations=2), JSON values")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    import stjax
    from stjax.tune.cli import load_config
    from stjax.reproduce import exo_setting as S
    from stjax.tune.exo_ist_run import exo_ist_problem, exo_st_controller
    from stjax.tune.exo_run import exo_problem
    from stjax.tune.presets import run_preset

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    over = {"hand_grid": False, "plots": False}
    for kv in args.config:
        k, v = kv.split("=", 1)
        over[k] = json.loads(v)
    t_all = time.perf_counter()
    results, cfgs = {}, {}
    for kind in ("ist", "st"):
        cfg = load_config("exo-ist")
        cfg.update(over, kind=kind)
        cfgs[kind] = cfg
        f = out / kind / "tuned.json"
        t0 = time.perf_counter()
        res = run_preset("exo-ist", cfg, out / kind, progress="lines")
        res["wall_time_s"] = time.perf_counter() - t0
        res["load_avg_end"] = os.getloadavg()
        f.write_text(json.dumps(res, indent=1))
        results[kind] = res
        print(f"exo-ist {kind}: {res['wall_time_s']:.0f} s", file=sys.stderr, flush=True)

    # -- 2. the held-out realisations, per realisation ----------------------------------------------------------
    cfg = cfgs["ist"]
    n, hkey = int(cfg["heldout_n"]), jax.random.PRNGKey(int(cfg["heldout_seed"]))
    horizon = float(cfg["heldout_horizon_s"])
    held = {}
    t_held = time.perf_counter()

    def run(name, prob, params, folder):
        ctrl = prob.build({k: np.asarray(v) for k, v in params.items() if k in prob.params0})
        mc = stjax.monte_carlo(prob.plant, ctrl, prob.task, prob.family, n, hkey, horizon=horizon, dt=prob.dt,
                               progress=False, out_dir=str(folder), **prob.simulate_options)
        held[name] = _held_metrics(mc)
        print(name, {k: v for k, v in held[name].items() if not k.startswith("_")}, file=sys.stderr, flush=True)

    probs = {}
    for kind in ("ist", "st"):
        H = probs[kind] = exo_ist_problem(cfgs[kind], exo_ist_problem(cfgs[kind]).info["heldout_family"])
        for d in ("tuned", "cma_es", "paper"):
            run(f"{kind}_{d}", H, results[kind]["designs"][d], out / "heldout_compare" / f"{kind}_{d}")
    ref = Path("results/tuning/exo_istsmc_default/tuned.json")
    if ref.exists():
        rd = json.loads(ref.read_text())
        ecfg = load_config("exo-istsmc")
        ecfg.update({k: v for k, v in rd["config"].items() if k in ecfg})
        E = exo_problem(ecfg, exo_problem(ecfg).info["heldout_family"])
        run("istsmc_tuned", E, rd["designs"]["tuned"], out / "heldout_compare" / "istsmc_tuned")
    wall_held = time.perf_counter() - t_held

    paired = {}
    for d in ("tuned", "cma_es"):
        a, b = held[f"ist_{d}"], held[f"st_{d}"]
        paired[d] = {"implicit_iae_lower_on": int(np.sum(a["_iae"] < b["_iae"])),
                     "implicit_max_error_lower_on": int(np.sum(a["_emax"] < b["_emax"])),
                     "implicit_chattering_lower_on": int(np.sum(a["_chat"] < b["_chat"])), "of": n,
                     "iae_ratio_median": float(np.median(a["_iae"] / b["_iae"])),
                     "chattering_ratio_median": float(np.median(a["_chat"] / b["_chat"]))}

    # -- 3. the paper's case 2 itself ------------------------------------------------------------------------------
    H = probs["ist"]
    plant, task, x0 = H.plant, H.task, H.simulate_options["x0"]
    fault = stjax.ActuatorGainFault(joint=1, gain=S.FAULT_GAIN, t_start=S.T_FAULT)
    Ts, dt = float(cfg["Ts"]), float(cfg["dt"])
    case2, trajs = {}, {}
    designs = {f"{k}_{d}": (k, results[k]["designs"][d]) for k in ("ist", "st") for d in ("tuned", "cma_es")}
    for name, (kind, d) in designs.items():
        ctrl = exo_st_controller(plant.params, {k: np.asarray(v) for k, v in d.items()}, kind, Ts)
        sol = stjax.simulate(plant, ctrl, task, fault, horizon=horizon, dt=dt, Ts=Ts, x0=x0,
                             transient_s=float(cfg["transient_s"]), record_every=1)
        met = {k: np.asarray(v).tolist() for k, v in sol.metrics.items()
               if k in ("iae_integral", "max_abs_error_after_transient", "chattering_index", "peak_torque")}
        tr = {k: np.asarray(sol.trajectory[k]) for k in ("t", "q", "q_ref", "tau", "sigma")}
        late = tr["t"] >= horizon - 5.0
        met["max_abs_error_last_5s"] = np.abs(tr["q_ref"] - tr["q"])[late].max(0).tolist()
        met["max_abs_s_last_5s"] = np.abs(tr["sigma"])[late].max(0).tolist()
        met["status"] = stjax.STATUS_NAMES[int(sol.status)]
        case2[name], trajs[name] = met, tr

    res = {
        "command": "python -m experiments.exo_implicit_10ms " + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": platform.platform(), "load_avg_end": os.getloadavg(),
        "recipe_overrides": over, "Ts": Ts, "dt": dt,
        "tuning": {k: {"gains": r["gains"], "rollouts_used": r["rollouts_used"], "wall_time_s": r["wall_time_s"],
                       "certificate_super_twisting": {kk: vv for kk, vv in r["certificate"]["super_twisting"].items()
                                                      if kk != "reports"},
                       "hurwitz": r["certificate"]["hurwitz"],
                       "heldout_preset": {d: r["heldout"][d] for d in ("tuned", "cma_es", "random_search", "paper",
                                                                         "hurwitz_default") if d in r["heldout"]},
                       "designs": {d: r["designs"][d] for d in ("tuned", "cma_es", "paper")}}
                   for k, r in results.items()},
        "heldout": {"n": n, "seed": int(cfg["heldout_seed"]), "horizon_s": horizon,
                    "transient_s": float(cfg["transient_s"]), "family": results["ist"]["family"]["heldout"],
                    "wall_s": wall_held,
                    "designs": {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")} for k, v in held.items()},
                    "paired_implicit_vs_explicit": paired},
        "case2": case2,
        "wall_s": time.perf_counter() - t_all,
    }
    (out / "compare.json").write_text(json.dumps(res, indent=1))
    _plot(out / "compare.png", held, trajs)
    print(f"wrote {out / 'compare.json'} ({res['wall_s']:.0f} s)")
    return 0


def _plot(path, held, trajs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 2, figsize=(11, 7))
    ax = axs[0, 0]
    for name, c in (("st_tuned", "C0"), ("ist_tuned", "C1"), ("st_cma_es", "C2"), ("ist_cma_es", "C3")):
        if name in held:
            h = held[name]
            ax.scatter(h["_chat"], h["_iae"], s=10, color=c, label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("chattering index [N m/s] (per realisation, sum over joints)")
    ax.set_ylabel("IAE [rad s] (sum over joints)")
    ax.set_title("held-out realisations of the case-2 fault family, Ts = 10 ms", fontsize=8)
    ax.legend(fontsize=7)
    for j, ax in enumerate((axs[0, 1], axs[1, 0])):
        for name, tr in trajs.items():
            ax.plot(tr["t"], np.maximum(np.abs(tr["q_ref"] - tr["q"])[:, j], 1e-9), lw=0.7, label=name)
        ax.set_yscale("log")
        ax.set_ylabel(f"|e_{j + 1}| [rad]")
        ax.set_xlabel("t [s]")
    axs[0, 1].set_title("the paper's case 2 (gain 1.5 on joint 2 from 5.9 s)", fontsize=8)
    axs[0, 1].legend(fontsize=7)
    ax = axs[1, 1]
    for name, tr in trajs.items():
        ax.plot(tr["t"], tr["tau"][:, 1], lw=0.5, label=name)
    ax.set_ylabel("tau_2 [N m]")
    ax.set_xlabel("t [s]")
    ax.set_xlim(5.5, 7.5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
