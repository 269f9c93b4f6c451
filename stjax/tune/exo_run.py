"""The exoskeleton preset ``exo-istsmc`` (:func:`stjax.tune.preset`): the ISTSMC problem on the randomised case 4 +
case-2 fault (:mod:`.exo`), the designs its report holds out and the report (tuned.json, figures); the run is
:func:`stjax.tune.presets.run_preset` (the tuner, CMA-ES and random search at the same rollouts, held-out
verification with the exact law).

Reference designs on the same held-out realisations (all with ``lam = -0.3``, the paper's ISTSMC exponent):

* ``paper``: the exoskeleton paper's gains ``k1 = 40``, ``k2 = 200`` (Table 2) on the Hurwitz default surface (triple
  pole at -5, ``c = (125, 75, 15)``): the paper's own ``c = (50, 1, 1)`` is not Hurwitz and is refused before
  anything runs (the refusal is recorded in tuned.json);
* ``hurwitz_default``: our default, also the tuner's start -- the same surface with Levant's (1998) gains
  ``k1 = 1.5 sqrt(L)``, ``k2 = 1.1 L`` for the ``L`` that the case-2 fault puts into ``ds/dt`` (the jump of the
  matched perturbation along the healthy ISTSMC run, asked to be absorbed within 1 s; as in ``stjax reproduce exo``,
  docs/exoskeleton.md);
* the hand grid: Levant's gains for ``m L`` times the default's poles scaled by ``s``, for the configured ``m``
  and ``s``.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .. import ExoskeletonPlant, SineJointTask, levant_1998_gains, simulate, st_stability_report
from .exo import (ExoFaultFamily, exo_controller, exo_family_fn, exo_istsmc_from_raw,
                  exo_istsmc_to_raw)
from .presets import Preset, cache_key, register_preset
from .problem import FunctionParameterisation, Objective, TuningProblem
from .run import _lst, _short, weights_of

__all__ = ["exo_problem", "exo_default_design", "exo_design", "exo_certificate", "hurwitz_certificate",
           "check_exo_tuned_json"]


def _setting():
    # The paper's constants live with the reproduction (one definition of the case-4 task, the fault, Table 2).
    from ..reproduce import exo_setting

    return exo_setting


@functools.lru_cache(maxsize=4)
def _plant_task(torque_limit: float):
    S = _setting()
    lim = np.full(2, np.inf if torque_limit <= 0 else float(torque_limit))
    plant = ExoskeletonPlant(tau_max=lim)
    task = SineJointTask(amplitude=np.array(S.SINE_AMP_DEG) * math.pi / 180.0, omega=np.full(2, S.SINE_OMEGA),
                         phase=np.zeros(2), offset=np.zeros(2))
    x0 = plant.initial_state(jnp.zeros(2))  # rest at the static equilibrium: theta0 = q0 + K^-1 G(q0)
    return plant, task, x0


def exo_design(poles, k1, k2, lam) -> dict:
    """A design dict (NumPy, ``poles``/``c`` ``(3, 2)``, gains ``(2,)``) through the parameterisation, so that every
    design has the shapes of the tuned one (one compiled held-out program for all)."""
    return _lst_np(exo_istsmc_from_raw(exo_istsmc_to_raw(poles, k1, k2, lam)))


def _lst_np(d):
    return {k: np.asarray(v, np.float64) for k, v in d.items()}


@functools.lru_cache(maxsize=4)
def exo_default_design(torque_limit: float = 0.0):
    """``(design, L_info)``: the Hurwitz default (triple pole at -5, ``lam = -0.3``) with Levant's gains for the
    case-2 fault's ``L`` from the healthy ISTSMC run of case 4 (paper's gains, 15 s; see the module docstring)."""
    from ..reproduce.exo_analysis import levant_from_fault

    S = _setting()
    plant, task, x0 = _plant_task(torque_limit)
    sol = simulate(plant, S.st_law(S.K1_PAPER, S.K2_PAPER, S.LAM_ISTSMC), task, None, horizon=S.H_SINE, dt=S.DT,
                   Ts=S.TS, x0=x0, transient_s=S.TRANSIENT, record_every=1)
    sol = jax.tree_util.tree_map(np.asarray, sol)
    lev = levant_from_fault(plant.params, sol, S.T_FAULT)
    k1, k2 = (float(v) for v in levant_1998_gains(lev["L"]))
    lev.update(k1=k1, k2=k2, source="Levant 1998 for L = max |phi| / T_recover_design_s along the healthy ISTSMC run "
                                    "of case 4 (paper's gains), phi the jump the +50 % fault puts into ds/dt")
    return exo_design([-5.0, -5.0, -5.0], k1, k2, S.LAM_ISTSMC), lev


def hurwitz_certificate(design) -> dict:
    """Per joint: the Hurwitz check of the surface (roots of ``p^3 + c3 p^2 + c2 p + c1``, ``stjax.hurwitz_check``)."""
    from .._checks import hurwitz_check

    c = np.asarray(design["c"], np.float64)
    roots, ok = [], []
    for j in range(2):
        r = np.roots([1.0, c[2, j], c[1, j], c[0, j]])
        roots.append([[float(z.real), float(z.imag)] for z in r])
        try:
            hurwitz_check(c[:, j])
            ok.append(True)
        except ValueError:
            ok.append(False)
    return {"hurwitz": bool(all(ok)), "hurwitz_per_joint": ok, "roots_per_joint": roots,
            "poles": np.asarray(design["poles"]).tolist(), "c": c.tolist(),
            "hurwitz_source": "by construction (negative real poles) and checked by stjax.hurwitz_check"}


def exo_certificate(design, L) -> dict:
    """Per joint: the Hurwitz check of the surface (:func:`hurwitz_certificate`) and the library's ISTSMC condition
    (:func:`stjax.st_stability_report`: for ``lam != -1/2`` only the unperturbed loop is certified -- finite-time
    for any ``k1, k2 > 0`` -- and the super-twisting certificates do not apply)."""
    reps = [st_stability_report(float(design["k1"][j]), float(design["k2"][j]), float(L), float(design["lam"][j]))
            for j in range(2)]
    unp = [bool(r.condition("unperturbed_finite_time").holds) if not r.applicable else None for r in reps]
    return {
        **hurwitz_certificate(design),
        "istsmc": {
            "condition": "unperturbed_finite_time (stjax.st_stability_report): k1 > 0 and k2 > 0; Lyapunov function "
                         "V = k2|s|^(2+2lam)/(2+2lam) + z^2/2, finite time for phi = 0 only",
            "holds_per_joint": unp, "holds": bool(all(u is True for u in unp)),
            "super_twisting_certificates": "not applicable for lam != -1/2 (Seeber-Horn 2017, Levant 1998 cover the "
                                           "classic law only); under the fault expect a bounded residual",
            "paper_theorem_1": "ultimate boundedness of (s, z) (Zhang, Zhang & Sun 2023, Theorem 1) for k1 >= "
                               "2^(-lam/(1+lam)) (eps1 + eps2 + eps3 + 1); the eps_i are not given in closed form, "
                               "so it is not checked",
            "certified_for_L": [bool(r.certified) for r in reps], "L": float(L),
            "reports": [r.as_dict() for r in reps],
        },
    }


def _case2_runs(plant, task, x0, designs, horizon, dt, Ts, transient_s, build=None):
    """The paper's case 2 itself (gain 1.5 on joint 2 from 5.9 s, no other disturbance) for each design: the
    summary metrics and the recorded trajectory (every 10 ms). ``build(params, design)``: the controller (default
    :func:`stjax.tune.exo.exo_controller`)."""
    from .. import ActuatorGainFault

    S = _setting()
    fault = ActuatorGainFault(joint=1, gain=S.FAULT_GAIN, t_start=S.T_FAULT)
    out, trajs = {}, {}
    for name, d in designs.items():
        sol = simulate(plant, (build or exo_controller)(plant.params, d), task, fault, horizon=horizon, dt=dt, Ts=Ts,
                       x0=x0, transient_s=transient_s, record_every=int(round(Ts / dt)))
        met = {k: np.asarray(v).tolist() for k, v in sol.metrics.items()}
        out[name] = {"status": int(sol.status), **{k: met[k] for k in ("iae_integral", "max_abs_error_after_transient",
                                                                        "peak_torque", "chattering_index")}}
        trajs[name] = {k: np.asarray(sol.trajectory[k]) for k in ("t", "q", "q_ref", "tau")}
    return out, trajs


def _digest(family) -> str:
    """A short digest of the held-out family: its parameters live in the disturbance function's closure, which
    ``monte_carlo``'s resume fingerprint does not see, so the resume folder is named by them."""
    import hashlib

    return hashlib.sha256(repr(tuple(family)).encode()).hexdigest()[:10]


def _hand(cfg):
    return [(float(m), float(s)) for m in cfg["hand_margins"] for s in cfg["hand_pole_scales"]]


_HELD_KEYS = ("iae_mean", "iae_p95", "peak_torque", "lost_tracking_rate", "chattering_index")


def check_exo_tuned_json(d: dict) -> None:
    """Raise ``ValueError`` naming the first field where ``d`` departs from the exo-istsmc tuned.json schema
    (gains, certificate, heldout with tuned / paper / hurwitz_default / hand, rollouts_used, wall_time_s,
    family)."""
    def need(cond, what):
        if not cond:
            raise ValueError(f"tuned.json (exo-istsmc): {what}")

    for k in ("gains", "certificate", "heldout", "rollouts_used", "wall_time_s", "family"):
        need(k in d, f"missing key {k!r}")
    g = d["gains"]
    need(np.shape(g.get("poles")) == (3, 2) and np.shape(g.get("c")) == (3, 2), "gains.poles and gains.c must be 3 x 2")
    for k in ("k1", "k2", "lam"):
        need(np.shape(g.get(k)) == (2,), f"gains.{k} must be a list of 2")
    c = d["certificate"]
    need(isinstance(c.get("hurwitz"), bool), "certificate.hurwitz must be a bool")
    need(isinstance(c.get("istsmc"), dict) and isinstance(c["istsmc"].get("condition"), str),
         "certificate.istsmc must name its condition")
    h = d["heldout"]
    for name in ("tuned", "paper", "hurwitz_default"):
        need(isinstance(h.get(name), dict), f"heldout.{name} must be a dict")
        for k in _HELD_KEYS:
            need(isinstance(h[name].get(k), (int, float)), f"heldout.{name}.{k} must be a number")
    need(isinstance(h.get("hand"), list), "heldout.hand must be a list")
    for p in h["hand"]:
        for k in ("margin", "pole_scale") + _HELD_KEYS:
            need(isinstance(p.get(k), (int, float)), f"heldout.hand[].{k} must be a number")
    r = d["rollouts_used"]
    need(isinstance(r.get("gradient"), int) and isinstance(r.get("baseline"), int),
         "rollouts_used.gradient and .baseline must be ints")
    need(isinstance(d["wall_time_s"], (int, float)), "wall_time_s must be a number")
    f = d["family"]
    need(isinstance(f, dict) and all(k in f for k in ("design", "training", "heldout")),
         "family must describe the design and the training and held-out families")


def _families(cfg):
    fl = lambda v: tuple(map(float, v))  # noqa: E731 (TOML lists -> hashable tuples)
    fam_kw = dict(fault_gain=fl(cfg["fault_gain"]), sines_amplitude=fl(cfg["sines_bound"]),
                  sines_terms=int(cfg["sines_terms"]), sines_omega=fl(cfg["sines_omega"]), onset_grid=float(cfg["Ts"]))
    return (ExoFaultFamily(onset=fl(cfg["train_fault_onset_s"]), **fam_kw),
            ExoFaultFamily(onset=fl(cfg["heldout_fault_onset_s"]), **fam_kw))


def exo_problem(cfg: dict, family=None) -> TuningProblem:
    """The exoskeleton's ISTSMC training problem (``family``: the held-out one instead of the training family):
    the 12-vector of :func:`stjax.tune.exo.exo_istsmc_from_raw` (Hurwitz surface, ``k1, k2 > 0``, ``lam`` in
    (-1/2, 0) by construction), starting from the Hurwitz default with Levant's gains for the case-2 fault's L."""
    lim = float(cfg["torque_limit"])
    plant, task, x0 = _plant_task(lim)
    default, lev = exo_default_design(lim)
    train_fam, held_fam = _families(cfg)
    fam = train_fam if family is None else family
    raw0 = exo_istsmc_to_raw(default["poles"], default["k1"], default["k2"], default["lam"])
    param = FunctionParameterisation(("poles", "c", "k1", "k2", "lam"), exo_istsmc_from_raw,
                                     lambda p: exo_istsmc_to_raw(p["poles"], p["k1"], p["k2"], p["lam"]),
                                     words="exo_istsmc_from_raw: poles -(0.01 + e^r), k1 = e^a, k2 = e^b, lam in "
                                           "(-1/2, 0)")

    def controller(p, smooth_width=0.0):
        return exo_controller(plant.params, p, smooth_width=smooth_width)

    def design_log(raw):
        d = exo_istsmc_from_raw(raw)
        return {k: np.asarray(d[k]).tolist() for k in ("poles", "k1", "k2", "lam")}

    prob = TuningProblem(plant, task, exo_family_fn(fam), controller, param.from_raw(raw0),
                         horizon=float(cfg["train_horizon_s"]), dt=float(cfg["dt"]),
                         objective=Objective.from_weights(weights_of(cfg)), parameterisation=param, name="exo-istsmc",
                         x0=x0, Ts=float(cfg["Ts"]), transient_s=float(cfg["transient_s"]), backend="generic",
                         info={"L": float(lev["L"]), "lev": lev, "default": default, "train_family": train_fam,
                               "cache_key": cache_key("exo-istsmc", cfg, fam),
                               "heldout_family": held_fam, "design_log": design_log})
    prob.raw0 = raw0
    return prob


def _exo_designs(ctx) -> dict:
    cfg, prob = ctx.cfg, ctx.problem
    S = _setting()
    H = exo_problem(cfg, prob.info["heldout_family"])
    d0 = prob.info["default"]
    L = prob.info["L"]
    d = {"tuned": _lst_np(ctx.trained["istsmc"].params),
         "paper": exo_design([-5.0, -5.0, -5.0], S.K1_PAPER, S.K2_PAPER, S.LAM_ISTSMC), "hurwitz_default": d0}
    for name, (raw, _, _) in ctx.baselines.items():
        d[name] = _lst_np(exo_istsmc_from_raw(raw))
    for m, s in (_hand(cfg) if cfg["hand_grid"] else []):
        k1, k2 = (float(v) for v in levant_1998_gains(m * L))
        d[f"hand_m{m:g}_p{s:g}"] = exo_design(s * np.asarray(d0["poles"]), k1, k2, S.LAM_ISTSMC)
    return {k: (H, v, {}) for k, v in d.items()}


def _exo_aliases(ctx):
    return {"hand_m1_p1": "hurwitz_default"} if "hand_m1_p1" in ctx.designs else {}


def _exo_heldout(cfg):
    return {"horizon": float(cfg["heldout_horizon_s"]), "folder": f"heldout_runs_{_digest(_families(cfg)[1])}"}


_WORDS = ("ISTSMC (Zhang, Zhang & Sun 2023, eqs. 6-9) on the exoskeleton, per joint: fourth-order surface "
          "s = c1 e + c2 e' + c3 e'' + e''' with c from three negative real poles, reaching law u = -k1 sig(s, "
          "1 + lam) + z, z' = -k2 sig(s, 1 + 2 lam), lam in (-1/2, 0); raw 12-vector [log(|p| - 0.01) (3 x 2), "
          "log k1 (2), log k2 (2), logit of the exponent (2)]")


def _exo_report(ctx) -> dict:
    cfg, prob, held = ctx.cfg, ctx.problem, ctx.held
    S = _setting()
    from ..reproduce.exo_analysis import paper_surface_refusal

    refusal = {k: v for k, v in paper_surface_refusal().items()  # the paper's c = (50, 1, 1): refused
               if k != "simulations_started_before_refusal"}  # (a counter of the reproduction's, not of this run)
    lim = float(cfg["torque_limit"])
    plant, task, x0 = _plant_task(lim)
    designs = {k: v[1] for k, v in ctx.designs.items()}
    L, lev = prob.info["L"], prob.info["lev"]
    train_fam, held_fam = prob.info["train_family"], prob.info["heldout_family"]
    grid = _hand(cfg) if cfg["hand_grid"] else []
    baselines, budget, budget_b = ctx.baselines, ctx.budget, ctx.budget_b
    certs = {k: exo_certificate(d, L) for k, d in designs.items()}
    case2, trajs = ({}, {})
    if cfg["case2_runs"]:
        case2, trajs = _case2_runs(plant, task, x0, {k: designs[k] for k in ("paper", "hurwitz_default", "tuned")},
                                   float(cfg["heldout_horizon_s"]), float(cfg["dt"]), float(cfg["Ts"]),
                                   float(cfg["transient_s"]))
    ctx.trajs = trajs
    return {
        "target": ctx.name,
        "gains": _lst(designs["tuned"]),
        "certificate": {**certs["tuned"], "L_source": lev["source"]},
        "heldout": {
            **{k: _short(held[k]) for k in held if not k.startswith("hand")},
            "hand": [{"margin": m, "pole_scale": s, **_short(held[f"hand_m{m:g}_p{s:g}"])} for m, s in grid],
            "n": int(cfg["heldout_n"]), "horizon_s": float(cfg["heldout_horizon_s"]),
            "seed": int(cfg["heldout_seed"]), "wall_s": ctx.heldout_wall_s, "full": held,
            "certificates": {k: {"hurwitz": v["hurwitz"], "istsmc_unperturbed": v["istsmc"]["holds"]}
                             for k, v in certs.items()},
        },
        "case2": {"setting": f"the paper's case 2: gain {S.FAULT_GAIN:g} on joint 2 from {S.T_FAULT:g} s, no other "
                             f"disturbance, {cfg['heldout_horizon_s']:g} s; status 0 ok, 1 non-finite, 2 bound, 3 "
                             f"lost tracking", **case2} if case2 else None,
        "designs": {k: _lst(v) for k, v in designs.items() if not k.startswith("hand")},
        "paper_surface": refusal,
        "torque_limit": lim if lim > 0 else None,
        "rollouts_used": {"gradient": budget,
                          "baseline": int(baselines["cma_es"][1][-1]["rollouts"]) if baselines.get("cma_es", (0, []))[1]
                          else 0,
                          **{k: int(v[1][-1]["rollouts"]) for k, v in baselines.items() if v[1]},
                          "baseline_budget": budget_b,
                          "rollout": f"one realisation x {cfg['train_horizon_s']} s at dt = {cfg['dt']} s, "
                                     f"controller every {cfg['Ts']} s"},
        "family": {
            "design": {"in_words": _WORDS, "n_raw": 12, "pole_floor": 0.01, "lam_range": [-0.5, 0.0]},
            "training": {**train_fam.describe(), "seed": int(cfg["seed"]),
                         "batch_per_iteration": int(cfg["train_batch"]), "horizon_s": float(cfg["train_horizon_s"])},
            "heldout": {**held_fam.describe(), "seed": int(cfg["heldout_seed"]), "n": int(cfg["heldout_n"]),
                        "horizon_s": float(cfg["heldout_horizon_s"])},
            "L_fault": lev,
        },
        "config": {k: v for k, v in cfg.items() if k != "scale_resolved"},
        "history": {"istsmc": ctx.trained["istsmc"].history},
        "baseline_history": {k: v[1] for k, v in baselines.items()},
        "train_wall_s": ctx.trained["istsmc"].wall_time_s,
        "baseline_wall_s": {k: v[2] for k, v in baselines.items()},
        "device": str(jax.devices()[0]),
        "x64": bool(jax.config.jax_enable_x64),
    }


def _exo_plot(ctx, result):
    from .exo_plots import plot_exo_report

    plot_exo_report(result, ctx.out, getattr(ctx, "trajs", {}))


register_preset(Preset(name="exo-istsmc", build=exo_problem, designs=_exo_designs, report=_exo_report,
                       heldout=_exo_heldout, main_label="istsmc", checkpoint_names={"istsmc": "checkpoint.npz"},
                       aliases=_exo_aliases, plot=_exo_plot, x64=True))
