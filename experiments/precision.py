"""float32 against float64: how much the metrics of the arm's sliding-mode loop move with the precision, per engine.

    python -m experiments.precision --out results/precision [--n 64] [--horizon 10] [--engines generic,fast]
    python3 -m experiments.precision --out results/precision/gpu --n 4096 --engines pallas,fast  # on a GPU

The same realisations are simulated twice per engine (``--engines``: ``generic``, ``fast``, ``pallas``), once with
every input and the whole computation in float64 and once in float32 (plant, controller, task, disturbances and
initial states cast; nothing computed in float64 and rounded), at the tuning library's torque limit (2.5 N m),
dt = 1 ms, RK4. Designs (``--designs``):

* ``paper``: the arm paper's super-twisting gains (k1 = 63, k2 = 1980, slope 2.9);
* ``tuned-st``: the tuned plain super-twisting design of the library's default ``stjax tune arm-st``
  (``results/tuning/arm_st_library_cpu/cold_tuned.json``);
* ``tuned-ist``: the tuned implicit super-twisting design (``results/tuning/implicit_vs_explicit_full``, the
  implicit front's point at chattering weight 0.005, trained like the default recipe), built for Ts = dt.

Families (``--families``; each design on the ones listed in ``PAIRS``):

* ``paper``: the paper's disturbance ``F = -0.8 cos(2t + 0.5 q + 0.2 qd)``, initial joint offsets N(0, 0.01 rad);
* ``random-phase``: the tuning family (``stjax.random_phase_disturbance``), starting on the reference;
* ``random``: the randomised cosine family (``stjax.random_cosine_disturbance``, amplitudes up to 1.2 N m), where
  many realisations of the paper's gains leave the sliding mode.

Per (engine, design, family): the relative difference of the batch's mean IAE (total over joints) between float32
and float64, the median and max per realisation, the same for the max error after the transient (max over joints;
also the batch maximum's relative change), the late error's level in float64 against float32's resolution of the
joint angles, and how many statuses differ; and each engine against the first at the same precision. Results in
``<out>/results.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import stjax

ROOT = Path(__file__).resolve().parents[1]
TUNED_ST = ROOT / "results/tuning/arm_st_library_cpu/cold_tuned.json"
TUNED_IST = ROOT / "results/tuning/implicit_vs_explicit_full/implicit_vs_explicit.json"
IST_WEIGHT = 0.005  # the implicit front's point measured in results/precision/
PAIRS = {"paper": ("paper", "random-phase", "random"), "tuned-st": ("paper", "random-phase"),
         "tuned-ist": ("paper", "random-phase")}
EPS32 = float(np.finfo(np.float32).eps)
LIMIT = 2.5  # N m, the tuning library's torque limit


def _cast(tree, dtype):
    return jax.tree_util.tree_map(lambda a: a.astype(dtype) if _is_float(a) else a, tree)


def _is_float(a):
    return isinstance(a, (jax.Array, np.ndarray)) and jnp.issubdtype(a.dtype, jnp.floating)


def _design(name, arm, dt):
    """``(controller, gains)`` of a design."""
    if name == "paper":
        g = {"k1": 63.0, "k2": 1980.0, "surface_slope": 2.9, "source": "the arm paper"}
    elif name == "tuned-st":
        g = {**json.loads(TUNED_ST.read_text())["gains"], "source": str(TUNED_ST.relative_to(ROOT))}
    elif name == "tuned-ist":
        point = next(p for p in json.loads(TUNED_IST.read_text())["front"]["implicit"]
                     if p["w_chattering"] == IST_WEIGHT)
        g = {**point["gains"], "source": f"{TUNED_IST.relative_to(ROOT)} (front.implicit, w_chattering {IST_WEIGHT})"}
    else:
        raise ValueError(f"unknown design {name!r}; one of {sorted(PAIRS)}")
    k = {"k1": jnp.asarray(g["k1"]), "k2": jnp.asarray(g["k2"]), "slope": jnp.asarray(g["surface_slope"])}
    ctrl = stjax.arm_implicit_st(arm, **k, Ts=dt) if name == "tuned-ist" else stjax.arm_super_twisting(arm, **k)
    return ctrl, g


def _family(name, n, key, x_ref):
    keys = jax.random.split(key, n)
    if name == "paper":
        x0 = jax.vmap(lambda k: stjax.sample_initial_state(k, x_ref, q_std=0.01))(keys)
        return stjax.arm_paper_disturbance(), x0, (None, None, None, 0)
    if name == "random-phase":
        dist = jax.vmap(lambda k: stjax.random_phase_disturbance(k, 4))(keys)
    else:
        dist = jax.vmap(lambda k: stjax.random_cosine_disturbance(k, 4))(keys)
    return dist, jnp.tile(x_ref, (n, 1)), (None, None, 0, 0)


def _rel(a, b):
    """``|a - b| / |b|`` where ``b != 0`` and both are finite."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    fin = np.isfinite(a) & np.isfinite(b) & (np.abs(b) > 0)
    return np.abs(a - b)[fin] / np.abs(b)[fin]


def _valid(sol):
    """Realisations whose metrics are valid: every status but a failure (non-finite state, state bound)."""
    st = np.asarray(sol.status)
    return (st != stjax.Status.NONFINITE.value) & (st != stjax.Status.BOUND.value)


def _summary(r):
    return {"median": float(np.median(r)), "max": float(np.max(r))} if r.size else None


def compare(x, ref) -> dict:
    """Run ``x`` against ``ref`` (host solutions of the same realisations): relative differences over the
    realisations valid in both."""
    ok = _valid(x) & _valid(ref)
    iae_x, iae_r = (np.asarray(s.metrics["iae_integral"], np.float64)[ok].sum(-1) for s in (x, ref))
    late_x, late_r = (np.asarray(s.metrics["max_abs_error_after_transient"], np.float64)[ok].max(-1) for s in (x, ref))
    chat_x, chat_r = (np.asarray(s.metrics["chattering_index"], np.float64)[ok].sum(-1) for s in (x, ref))
    return {
        "n_ok_both": int(ok.sum()),
        "n_status_differs": int(np.sum(np.asarray(x.status) != np.asarray(ref.status))),
        "iae_mean_rel": float(abs(iae_x.mean() - iae_r.mean()) / iae_r.mean()) if ok.any() else None,
        "iae_rel": _summary(_rel(iae_x, iae_r)),
        "late_error_batch_max_rel": float(abs(late_x.max() - late_r.max()) / late_r.max()) if ok.any() else None,
        "late_error_rel": _summary(_rel(late_x, late_r)),
        "chattering_mean_rel": float(abs(chat_x.mean() - chat_r.mean()) / chat_r.mean()) if ok.any() else None,
    }


def levels(sol) -> dict:
    """The float64 run's scales: mean IAE, the late error (median and max over realisations of the max over
    joints) and that median over float32's spacing at the final joint angles (``eps32 max|q|``)."""
    ok = _valid(sol)
    late = np.asarray(sol.metrics["max_abs_error_after_transient"], np.float64)[ok].max(-1)
    q_scale = float(np.max(np.abs(np.asarray(sol.final_state, np.float64)[ok][:, :4]))) if ok.any() else float("nan")
    med = float(np.median(late)) if late.size else float("nan")
    return {"iae_mean": float(np.asarray(sol.metrics["iae_integral"], np.float64)[ok].sum(-1).mean()),
            "late_error_median_rad": med, "late_error_max_rad": float(late.max()) if late.size else float("nan"),
            "q_scale_rad": q_scale, "late_error_over_eps32_q": med / (EPS32 * q_scale),
            "late_error_over_eps32": med / EPS32, "n_failed": int(np.sum(~ok)),
            "n_lost_tracking": int(np.sum(np.asarray(sol.status) == stjax.Status.LOST_TRACKING.value))}


def run(out, n=64, horizon=10.0, transient=5.0, engines=("generic", "fast"), designs=tuple(PAIRS),
        families=("paper", "random-phase", "random"), interpret=False):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dt = 1e-3
    arm = stjax.anthropomorphic_arm()
    plant, task = stjax.ManipulatorPlant(arm, tau_max=jnp.full(4, LIMIT)), stjax.arm_paper_task(arm)
    x_ref = stjax.montecarlo.default_initial_state(plant, task)
    report = {"command": (f"python -m experiments.precision --out {out} --n {n} --horizon {horizon} --transient "
                          f"{transient} --engines {','.join(engines)} --designs {','.join(designs)} --families "
                          f"{','.join(families)}" + (" --interpret" if interpret else "")),
              "device": str(jax.devices()[0].device_kind), "jax_version": jax.__version__, "n": n,
              "horizon_s": horizon, "transient_s": transient, "dt_s": dt, "torque_limit_Nm": LIMIT,
              "eps32": EPS32, "engines": list(engines), "designs": {}, "runs": [], "skipped": [], "load_average": []}
    path = out / "results.json"
    for dname in designs:
        ctrl, gains = _design(dname, arm, dt)
        report["designs"][dname] = gains
        for fam in (f for f in PAIRS[dname] if f in families):
            dist, x0, in_axes = _family(fam, n, jax.random.PRNGKey(0), x_ref)
            sols = {}
            for engine in engines:
                extra = {"interpret": True} if interpret and engine == "pallas" else {}
                try:  # a named engine that does not run this loop is a ValueError saying why
                    stjax.montecarlo.resolve_backend(plant, ctrl, engine, disturbance=dist, in_axes=in_axes,
                                                     horizon=horizon, dt=dt)
                except ValueError as e:
                    report["skipped"].append({"design": dname, "family": fam, "engine": engine, "why": str(e)})
                    print(f"{dname:9s} {fam:12s} {engine:7s} skipped: {e}", flush=True)
                    continue
                for dtype in (jnp.float64, jnp.float32):
                    args = _cast((plant, ctrl, task, dist, x0), dtype)
                    t = time.perf_counter()
                    sol = stjax.simulate_batch(*args[:4], x0=args[4], in_axes=in_axes, backend=engine,
                                               horizon=horizon, dt=dt, transient_s=transient, **extra)
                    sols[engine, jnp.dtype(dtype).name] = jax.device_get(jax.block_until_ready(sol))
                    print(f"{dname:9s} {fam:12s} {engine:7s} {jnp.dtype(dtype).name}: {time.perf_counter() - t:.1f} s",
                          flush=True)
                rec = {"design": dname, "family": fam, "engine": engine,
                       "float64": levels(sols[engine, "float64"]), "float32": levels(sols[engine, "float32"]),
                       "float32_vs_float64": compare(sols[engine, "float32"], sols[engine, "float64"])}
                first = next(e for e in engines if (e, "float64") in sols)
                if engine != first:
                    rec["vs_" + first] = {dt_: compare(sols[engine, dt_], sols[first, dt_])
                                          for dt_ in ("float64", "float32")}
                report["runs"].append(rec)
                c = rec["float32_vs_float64"]
                print(f"  f32 vs f64: mean IAE {c['iae_mean_rel']}, late error batch max "
                      f"{c['late_error_batch_max_rel']}, statuses differ {c['n_status_differs']}; late error "
                      f"{rec['float64']['late_error_median_rad']:.3g} rad = "
                      f"{rec['float64']['late_error_over_eps32_q']:.3g} eps32 max|q|", flush=True)
                report["load_average"].append(os.getloadavg()[0])
                path.write_text(json.dumps(report, indent=2))
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/precision")
    p.add_argument("--n", type=int, default=64)
    p.add_argument("--horizon", type=float, default=10.0)
    p.add_argument("--transient", type=float, default=5.0)
    p.add_argument("--engines", default="generic,fast")
    p.add_argument("--designs", default=",".join(PAIRS))
    p.add_argument("--families", default="paper,random-phase,random")
    p.add_argument("--interpret", action="store_true", help="the kernel through Pallas's interpreter (slow)")
    a = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    return run(a.out, a.n, a.horizon, a.transient, tuple(a.engines.split(",")), tuple(a.designs.split(",")),
               tuple(a.families.split(",")), a.interpret)


if __name__ == "__main__":
    raise SystemExit(main())
