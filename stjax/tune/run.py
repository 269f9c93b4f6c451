"""The arm tuning run behind ``stjax tune arm-st|arm-cst``: L of the family, the tuner, the baselines at the same
rollouts, held-out verification and the report (tuned.json, figures)."""

from __future__ import annotations

import functools
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..stability import conditioned_st_condition
from ..plants.base import ManipulatorPlant
from ..plants.arm import anthropomorphic_arm
from ..plants.manipulator import inverse_dynamics
from ..tasks import arm_paper_task, time_derivatives
from .engine import ArmTuningProblem, TuneConfig, config_baselines, train
from .family import RANDOM_PHASE_FAMILY, family_rate_bound
from .objective import ObjectiveWeights
from .params import arm_st_from_raw, arm_st_to_raw
from .report import arm_cst_targets, arm_st_targets, print_heldout
from .verify import certificate, hand_grid, heldout, paper_design

__all__ = ["run_arm", "task_torque_margin"]


def task_torque_margin(arm, task, tau_max, f_max=0.8, horizon=19.0, n_times=1901):
    """Per joint ``tau_max - max_t |tau*(t)| - f_max``: what the actuator has left along the task after the
    nominal tracking torque ``tau* = M qdd* + C qd* + G + B qd*`` and the disturbance bound."""
    ts = jnp.linspace(0.0, horizon, n_times)
    r = jax.jit(jax.vmap(lambda t: time_derivatives(task, t, 2)))(ts)
    tau = jax.vmap(lambda a, b, c: inverse_dynamics(arm, a, b, c))(r[:, 0], r[:, 1], r[:, 2])
    need = np.abs(np.asarray(tau)).max(0)
    return np.asarray(tau_max) - need - f_max, need


@functools.lru_cache(maxsize=8)
def _family(lim: float, n_samples: int):
    """The arm, task, plant, family L and task torque margin at the limit ``lim`` (cached: every run in one process
    shares these compiled look-ups)."""
    arm = anthropomorphic_arm()
    task = arm_paper_task(arm)
    plant = ManipulatorPlant(arm, tau_max=np.full(4, lim))
    fam = family_rate_bound(arm, task, n_samples=n_samples)
    margin, need = task_torque_margin(arm, task, lim)
    return arm, task, plant, fam, margin, need


def _train_backend(kind):
    """The forward engine of the training rollouts: the whole-loop GPU kernel on a GPU for the plain law (the
    zeroth-order estimator and the baselines need forward rollouts only), else the default."""
    return "pallas" if kind == "st" and jax.default_backend() == "gpu" else "auto"


def _lst(d):
    return {k: np.asarray(v).tolist() for k, v in d.items()}


def _short(m):
    keys = ("iae_mean", "iae_p50", "iae_p95", "iae_max", "lost_tracking_rate", "n_lost", "peak_torque",
            "saturation_fraction", "chattering_index", "objective", "n_failed", "wall_s", "rollouts")
    return {k: m[k] for k in keys if k in m}


def run_arm(cfg: dict, out: Path, *, resume=True, progress=True, target="arm-st") -> dict:
    lim = float(cfg["torque_limit"])
    arm, task, plant, fam, margin, need = _family(lim, int(cfg["L_samples"]))
    L = np.asarray(fam["worst"])
    w = ObjectiveWeights(cfg["w_chattering"], cfg["w_saturation"], cfg["w_lost"], cfg["w_cvar"], cfg["cvar_alpha"])
    tcfg = TuneConfig(estimator=cfg["estimator"], iterations=int(cfg["iterations"]),
                      learning_rate=cfg["learning_rate"], lr_final=cfg["lr_final"], sigma=cfg["sigma"],
                      n_pairs=int(cfg["n_pairs"]), refresh=int(cfg["refresh"]), directions=cfg["zo_directions"])
    key = jax.random.PRNGKey(int(cfg["seed"]))
    m0, s0 = cfg["init_margin"], cfg["init_slope"]
    raw0 = arm_st_to_raw(1.5 * np.sqrt(m0 * L), 1.1 * m0 * L, s0, L)
    kinds = [cfg["kind"]] + (["st"] if cfg["kind"] == "cst" else [])
    trained, histories, rollouts = {}, {}, {}
    for kind in kinds:
        prob = ArmTuningProblem(plant, task, jnp.asarray(L), kind=kind, horizon=float(cfg["train_horizon_s"]),
                                batch=int(cfg["train_batch"]), dt=float(cfg["dt"]), weights=w,
                                backend=_train_backend(kind))
        state, hist = train(prob, raw0, tcfg, key, out / f"checkpoint_{kind}.npz", resume, progress,
                            f"tune {kind} ({tcfg.estimator})")
        trained[kind] = state.raw
        histories[kind] = hist
        rollouts[kind] = int(state.rollouts)
    main_kind = cfg["kind"]
    prob = ArmTuningProblem(plant, task, jnp.asarray(L), kind=main_kind, horizon=float(cfg["train_horizon_s"]),
                            batch=int(cfg["train_batch"]), dt=float(cfg["dt"]), weights=w,
                            backend=_train_backend(main_kind))
    budget = rollouts[main_kind]
    baselines, budget_b = config_baselines(prob, raw0, tcfg, cfg, key, budget)
    designs = {"tuned": arm_st_from_raw(trained[main_kind], jnp.asarray(L)), "paper": paper_design(),
               "initial": arm_st_from_raw(raw0, jnp.asarray(L))}
    kind_of = {"tuned": main_kind, "paper": main_kind, "initial": main_kind}
    if main_kind == "cst":
        designs["plain_st_tuned"] = arm_st_from_raw(trained["st"], jnp.asarray(L))
        kind_of["plain_st_tuned"] = "st"
        # The conditioned design's own gains under the plain law: what the conditioning alone changes (windup).
        designs["tuned_gains_plain_law"] = designs["tuned"]
        kind_of["tuned_gains_plain_law"] = "st"
    for name, (raw, _, _) in baselines.items():
        designs[name] = arm_st_from_raw(raw, jnp.asarray(L))
        kind_of[name] = main_kind
    grid = hand_grid(L, cfg["hand_margins"], cfg["hand_slopes"]) if cfg["hand_grid"] else []
    for m, s, d in grid:
        designs[f"hand_m{m:g}_s{s:g}"] = d
        kind_of[f"hand_m{m:g}_s{s:g}"] = main_kind
    hkey = jax.random.PRNGKey(int(cfg["heldout_seed"]))

    t_ver = time.perf_counter()
    held = heldout(plant, task, {k: _lst(v) for k, v in designs.items()}, n=int(cfg["heldout_n"]), key=hkey,
                   horizon=float(cfg["heldout_horizon_s"]), dt=float(cfg["dt"]), kind=kind_of, progress=print_heldout,
                   out_dir=str(out / "heldout_runs") if resume else None, weights=w)
    t_ver = time.perf_counter() - t_ver
    iae_arrays = {k: v.pop("_iae") for k, v in held.items()}
    for name in held:
        held[name]["certificate"] = certificate(designs[name], L)
        if main_kind == "cst" and kind_of[name] == "cst":
            d = designs[name]
            held[name]["certificate"]["conditioned_st"] = bool(np.all(np.asarray(conditioned_st_condition(
                np.asarray(d["k1"]), np.asarray(d["k2"]), L, margin))))
    cert = certificate(designs["tuned"], L)
    if main_kind == "cst":
        cert["conditioned_st"] = held["tuned"]["certificate"]["conditioned_st"]
        cert["torque_margin_along_task"] = margin.tolist()
    cert["L_source"] = ("exact worst case over the random-phase family (phase, amplitude) along the task's "
                        "reference, per joint")
    result = {
        "target": target,
        "gains": {k: np.asarray(v).tolist() for k, v in designs["tuned"].items()},
        "certificate": cert,
        "heldout": {
            "tuned": _short(held["tuned"]),
            "paper": _short(held["paper"]),
            "initial": _short(held["initial"]),
            "baseline": _short(held["cma_es"]) if "cma_es" in held else None,
            "random_search": _short(held["random_search"]) if "random_search" in held else None,
            **{k: _short(held[k]) for k in held if k.startswith("cma_es_x")},
            "hand": [{"m": m, "slope": s, **_short(held[f"hand_m{m:g}_s{s:g}"])} for m, s, _ in grid],
            "n": int(cfg["heldout_n"]), "horizon_s": float(cfg["heldout_horizon_s"]),
            "seed": int(cfg["heldout_seed"]), "wall_s": t_ver,
            "full": {k: {kk: vv for kk, vv in v.items() if kk != "certificate"} for k, v in held.items()},
            "certificates": {k: v["certificate"] for k, v in held.items()},
        },
        "designs": {k: _lst(v) for k, v in designs.items() if not k.startswith("hand")},
        "torque_limit": lim,
        "rollouts_used": {"gradient": budget,
                          "baseline": int(baselines["cma_es"][1][-1]["rollouts"]) if baselines.get("cma_es", (0, 0))[1]
                          else 0,
                          **{k: int(v[1][-1]["rollouts"]) for k, v in baselines.items() if v[1]},
                          "baseline_budget": budget_b,
                          "rollout": f"one realisation x {cfg['train_horizon_s']} s at dt = {cfg['dt']} s"},
        "family": {
            "training": {**RANDOM_PHASE_FAMILY, "seed": int(cfg["seed"]), "batch_per_iteration": int(cfg["train_batch"]),
                         "horizon_s": float(cfg["train_horizon_s"])},
            "heldout": {**RANDOM_PHASE_FAMILY, "seed": int(cfg["heldout_seed"]), "n": int(cfg["heldout_n"]),
                        "horizon_s": float(cfg["heldout_horizon_s"])},
            "L_per_joint_worst": L.tolist(), "L_per_joint_nominal_F": np.asarray(fam["nominal"]).tolist(),
            "tracking_torque_max_along_task": need.tolist(),
        },
        "config": cfg,
        "history": histories,
        "baseline_history": {k: v[1] for k, v in baselines.items()},
        "baseline_wall_s": {k: v[2] for k, v in baselines.items()},
        "device": str(jax.devices()[0]),
        "x64": bool(jax.config.jax_enable_x64),
    }
    if main_kind == "cst":
        result["heldout"]["plain_st_tuned"] = _short(held["plain_st_tuned"])
        result["heldout"]["tuned_gains_plain_law"] = _short(held["tuned_gains_plain_law"])
        result["cst_targets"] = arm_cst_targets(result)
    if grid:
        result["targets"] = {name: arm_st_targets(result, name) for name in held if not name.startswith("hand")}
    if cfg["plots"]:
        try:
            from .plots import plot_report

            plot_report(result, out, plant, task, designs, kind_of, hkey, iae_arrays)
        except Exception as e:  # a figure must not lose the numbers
            result["plot_error"] = repr(e)
    result["_resumed_wall_s"] = 0.0
    return result
