"""The arm PD+ preset ``arm-pdplus`` (:func:`stjax.tune.preset`): the problem on the random-phase family at the
actuator limit (:mod:`.pdplus`), and its report; the run (:func:`stjax.tune.presets.run_preset`) tunes it, runs
CMA-ES and random search at the same rollouts and holds out (:func:`stjax.tune.evaluate`) the tuned design, the paper's PD+ (also the tuner's start, ``initial``), the baselines and a hand grid (the
paper's ``wn`` times a scale, one ``zeta`` for all joints). Writes the numbers only (tuned.json, no figures).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import RK4_REAL_STABILITY, sampled_pd_check
from ..control.arm import arm_pd_plus
from ..plants.arm import anthropomorphic_arm
from ..plants.base import ManipulatorPlant
from ..plants.manipulator import mass_matrix
from ..tasks import arm_paper_task, time_derivatives
from .family import RANDOM_PHASE_FAMILY
from .pdplus import PAPER_WN, PAPER_ZETA, WN_RANGE, ZETA_RANGE, kv_max, pdplus_from_raw, pdplus_to_raw
from .presets import Preset, cache_key, register_preset
from .problem import FunctionParameterisation, Objective, TuningProblem
from .run import _short, weights_of
from .verify import family_fn

__all__ = ["pdplus_problem", "pdplus_certificate", "check_pdplus_tuned_json"]

HELD_KEYS = ("iae_mean", "iae_p95", "peak_torque", "lost_tracking_rate", "chattering_index")


@functools.lru_cache(maxsize=4)
def _setup(lim: float):
    """The arm, its paper task, the plant at the limit ``lim`` and the smallest eigenvalue of ``M(q)`` along the
    19 s task (every 0.1 s)."""
    arm = anthropomorphic_arm()
    task = arm_paper_task(arm)
    qs = jax.vmap(lambda t: time_derivatives(task, t, 0)[0])(jnp.linspace(0.0, 19.0, 191))
    m_min = float(np.min(np.linalg.eigvalsh(np.asarray(jax.vmap(lambda q: mass_matrix(arm, q))(qs)))))
    return arm, task, ManipulatorPlant(arm, tau_max=np.full(4, lim)), m_min


def pdplus_certificate(design, *, kvm, dt, m_min, Ts_sampled=1e-3) -> dict:
    """What applies to continuous-time PD+ with the exact model (the plant is its own nominal model here):
    ``kp > 0, kv > 0`` per joint gives global asymptotic stability of ``e = 0`` for the undisturbed loop (Paden &
    Panja 1988; the paper's eq. 5) -- true by construction. Beside it, two numerical checks: the RK4 step
    (``dt kv / m < 2.785``) at the cap's inertia and at the smallest along the task, and
    :func:`stjax.sampled_pd_check` at ``Ts_sampled`` (informational: the run does not sample PD+; it says whether
    a 1 ms digital implementation of the design would be stable)."""
    kp, kv = (np.asarray(design[k], np.float64) for k in ("kp", "kv"))
    pos = bool(np.all(kp > 0) and np.all(kv > 0))
    samp = sampled_pd_check(kp, kv, m_min, Ts_sampled)
    return {
        "positivity": pos, "holds": pos,
        "condition": "kp > 0 and kv > 0 per joint: global asymptotic stability of the undisturbed continuous-time "
                     "PD+ loop with the exact model (Paden & Panja 1988); by construction (kp = wn^2, kv = 2 zeta wn)",
        "disturbed": "with the bounded disturbance only ultimate boundedness of e; no finite-time certificate",
        "rk4": {"dt_s": dt, "kv_max": kvm, "kv_below_cap": bool(np.all(kv < kvm)),
                "dt_kv_over_m_min_along_task": float(dt * kv.max() / m_min), "limit": RK4_REAL_STABILITY},
        "sampled_pd_check": {"Ts_s": Ts_sampled, "m_min": m_min, "stable": bool(samp.stable),
                             "spectral_radius": float(samp.spectral_radius), "Ts_max_s": float(samp.Ts_max),
                             "applies": False, "message": samp.message},
    }


def _grid(cfg, kvm):
    """``[(scale, zeta, wn, zeta_per_joint or None)]``: the hand grid, ``None`` where a joint's ``kv`` would pass
    the RK4 cap (refused, not run)."""
    out = []
    for s in cfg["hand_wn_scales"]:
        for z in cfg["hand_zetas"]:
            wn = float(s) * np.asarray(PAPER_WN)
            ok = np.all((wn > WN_RANGE[0]) & (wn < WN_RANGE[1])) and np.all(2 * z * wn < kvm) and z > ZETA_RANGE[0]
            out.append((float(s), float(z), wn, np.full(4, float(z)) if ok else None))
    return out


def _check(cond, what):
    if not cond:
        raise ValueError(f"tuned.json (arm-pdplus): {what}")


def check_pdplus_tuned_json(d: dict) -> None:
    """Raise ``ValueError`` naming the first field where ``d`` departs from the arm-pdplus tuned.json schema."""
    for k in ("gains", "certificate", "heldout", "rollouts_used", "wall_time_s", "torque_limit", "family"):
        _check(k in d, f"missing key {k!r}")
    for k in ("kp", "kv"):
        _check(np.shape(d["gains"].get(k)) == (4,), f"gains.{k} must be a list of 4")
    _check(isinstance(d["certificate"].get("positivity"), bool), "certificate.positivity must be a bool")
    h = d["heldout"]
    for name in ("tuned", "paper", "initial", "baseline", "random_search"):
        _check(isinstance(h.get(name), dict), f"heldout.{name} must be a dict")
        for k in HELD_KEYS:
            _check(isinstance(h[name].get(k), (int, float)), f"heldout.{name}.{k} must be a number")
    _check(isinstance(h.get("hand"), list), "heldout.hand must be a list")
    for p in h["hand"]:
        _check(all(k in p for k in ("wn_scale", "zeta")), "heldout.hand[] must name wn_scale and zeta")
    _check(isinstance(d["rollouts_used"].get("gradient"), int), "rollouts_used.gradient must be an int")


def pdplus_problem(cfg: dict) -> TuningProblem:
    """The arm's PD+ training problem: per-joint ``(wn, zeta)`` through :func:`stjax.tune.pdplus.pdplus_from_raw`
    (``kp, kv > 0`` and ``kv`` below the RK4-stable cap by construction), continuous-time PD+ with RK4 at ``dt``,
    starting from the paper's PD+."""
    if cfg["estimator"] != "zo":
        raise ValueError(f"stjax tune arm-pdplus: estimator {cfg['estimator']!r} is not implemented for PD+; use "
                         f"'zo' (the zeroth-order estimator on the exact continuous-time loop).")
    lim, dt = float(cfg["torque_limit"]), float(cfg["dt"])
    arm, task, plant, m_min = _setup(lim)
    kvm = kv_max(dt)
    raw0 = pdplus_to_raw(PAPER_WN, PAPER_ZETA, kvm)
    param = FunctionParameterisation(("wn", "zeta", "kp", "kv"), lambda r: pdplus_from_raw(r, kvm),
                                     lambda p: pdplus_to_raw(p["wn"], p["zeta"], kvm),
                                     words="pdplus_from_raw: wn in (0.5, 20) rad/s, zeta in (0.2, min(2, kv_max / "
                                           "(2 wn))), kp = wn^2, kv = 2 zeta wn")

    def controller(p):
        return arm_pd_plus(arm, kp=p["kp"], kv=p["kv"])

    def design_log(raw):
        d = pdplus_from_raw(raw, kvm)
        return {k: np.asarray(d[k]).tolist() for k in ("wn", "zeta")}

    prob = TuningProblem(plant, task, family_fn(plant.n_dof), controller, param.from_raw(raw0),
                         horizon=float(cfg["train_horizon_s"]), dt=dt, objective=Objective.from_weights(weights_of(cfg)),
                         parameterisation=param, name="arm-pdplus", controller_mode="continuous", integrator="rk4",
                         transient_s=float(cfg["transient_s"]), backend="generic",
                         info={"kvm": kvm, "m_min": m_min, "design_log": design_log,
                               "cache_key": cache_key("arm-pdplus", cfg)})
    prob.raw0 = raw0
    return prob


def _pd_designs(ctx) -> dict:
    cfg, prob = ctx.cfg, ctx.problem
    kvm = prob.info["kvm"]
    design = lambda raw: prob.params(raw)  # noqa: E731
    d = {"tuned": ctx.trained["pdplus"].params, "paper": design(prob.raw0), "initial": design(prob.raw0)}
    d.update({k: design(v[0]) for k, v in ctx.baselines.items()})
    for s, z, wn, zj in (_grid(cfg, kvm) if cfg["hand_grid"] else []):
        if zj is not None:
            d[f"hand_s{s:g}_z{z:g}"] = design(pdplus_to_raw(wn, zj, kvm))
    return {k: (prob, v, {}) for k, v in d.items()}


def _pd_aliases(ctx):
    alias = {"initial": "paper"}
    alias.update({k: "paper" for k in ctx.designs if k == f"hand_s1_z{PAPER_ZETA:g}"})
    return alias


def _pd_heldout(cfg):
    return {"horizon": float(cfg["heldout_horizon_s"]), "transient_s": float(cfg["heldout_transient_s"])}


def _pd_report(ctx) -> dict:
    cfg, prob, held = ctx.cfg, ctx.problem, ctx.held
    lim, dt = float(cfg["torque_limit"]), float(cfg["dt"])
    kvm, m_min = prob.info["kvm"], prob.info["m_min"]
    designs = {k: v[1] for k, v in ctx.designs.items()}
    baselines, budget, budget_b = ctx.baselines, ctx.budget, ctx.budget_b
    grid = _grid(cfg, kvm) if cfg["hand_grid"] else []
    cert = functools.partial(pdplus_certificate, kvm=kvm, dt=dt, m_min=m_min)
    hand = []
    for s, z, wn, zj in grid:
        name = f"hand_s{s:g}_z{z:g}"
        row = {"wn_scale": s, "zeta": z, "wn": wn.tolist()}
        hand.append({**row, **_short(held[name])} if name in held else
                    {**row, "refused": f"kv = 2 zeta wn = {(2 * z * wn).round(3).tolist()} reaches the RK4 cap "
                                       f"{kvm:.4g} N m s/rad (or wn / zeta outside the parameterisation's range)"})
    lst = lambda d: {k: np.asarray(v).tolist() for k, v in d.items()}  # noqa: E731
    return {
        "target": ctx.name,
        "gains": lst(designs["tuned"]),
        "certificate": cert(designs["tuned"]),
        "heldout": {
            **{k: _short(held[k]) for k in held if not k.startswith("hand")},
            "baseline": _short(held["cma_es"]) if "cma_es" in held else None,
            "hand": hand, "n": int(cfg["heldout_n"]), "horizon_s": float(cfg["heldout_horizon_s"]),
            "seed": int(cfg["heldout_seed"]), "wall_s": ctx.heldout_wall_s,
            "certificates": {k: cert(d)["sampled_pd_check"]["stable"] for k, d in designs.items()},
        },
        "designs": {k: lst(v) for k, v in designs.items()},
        "torque_limit": lim,
        "rollouts_used": {"gradient": budget, "baseline_budget": budget_b,
                          **{name: int(h[-1]["rollouts"]) if h else 0 for name, (_, h, _) in baselines.items()},
                          "baseline": int(baselines["cma_es"][1][-1]["rollouts"]) if baselines.get("cma_es", (0, []))[1]
                          else 0,
                          "rollout": f"one realisation x {cfg['train_horizon_s']} s, continuous-time PD+, RK4 at "
                                     f"dt = {dt:g} s"},
        "family": {
            "design": {"in_words": "PD+ (Ibarra et al. 2022, eq. 5), per joint kp = wn^2, kv = 2 zeta wn; raw 8-vector "
                                   "[logit of log(wn / 0.5) / log(40) (4), logit of log(zeta / 0.2) / log(zeta_hi / 0.2) "
                                   "(4)], zeta_hi = min(2, kv_max / (2 wn))",
                       "wn_range": list(WN_RANGE), "zeta_range": list(ZETA_RANGE), "kv_max": kvm,
                       "paper": {"wn": list(PAPER_WN), "zeta": PAPER_ZETA}},
            "training": {**RANDOM_PHASE_FAMILY, "seed": int(cfg["seed"]), "batch_per_iteration": int(cfg["train_batch"]),
                         "horizon_s": float(cfg["train_horizon_s"]), "transient_s": float(cfg["transient_s"])},
            "heldout": {**RANDOM_PHASE_FAMILY, "seed": int(cfg["heldout_seed"]), "n": int(cfg["heldout_n"]),
                        "horizon_s": float(cfg["heldout_horizon_s"]),
                        "transient_s": float(cfg["heldout_transient_s"])},
        },
        "heldout_full": held,
        "config": {k: v for k, v in cfg.items() if k != "scale_resolved"},
        "history": {"pdplus": ctx.trained["pdplus"].history},
        "baseline_history": {name: h for name, (_, h, _) in baselines.items()},
        "train_wall_s": ctx.trained["pdplus"].wall_time_s,
        "baseline_wall_s": {name: s for name, (_, _, s) in baselines.items()},
        "device": str(jax.devices()[0]),
        "x64": bool(jax.config.jax_enable_x64),
    }


register_preset(Preset(name="arm-pdplus", build=pdplus_problem, designs=_pd_designs, report=_pd_report,
                       heldout=_pd_heldout, main_label="pdplus", checkpoint_names={"pdplus": "checkpoint.npz"},
                       aliases=_pd_aliases))
