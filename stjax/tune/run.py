"""The arm presets ``arm-st``, ``arm-cst``, ``arm-ist`` and ``arm-cist`` (:func:`stjax.tune.preset`): the problem
(per-joint k1, k2 and surface slope in the Seeber-Horn region of the random-phase family's per-joint worst-case L, by
construction), the designs every report holds out (tuned, the paper's gains, the tuner's start, CMA-ES, random
search, the Levant-margin x slope hand grid; the conditioned presets also the plain law of the same discretisation
tuned beside it and the conditioned design's gains under that plain law) and the report (tuned.json, figures). The
run itself is :func:`stjax.tune.presets.run_preset`.

The laws (``kind``): ``st`` explicit Euler super-twisting (:func:`stjax.arm_super_twisting`), ``cst`` its
conditioned form (:func:`stjax.arm_conditioned_st`), ``ist`` the proper implicit law of Seeber & Andritsch 2025
(:func:`stjax.arm_implicit_st`), ``cist`` its conditioned form (:func:`stjax.arm_conditioned_implicit_st`). The
implicit law's certified parameterisation is the same map: eq. 15's conditions ``k2 > L``, ``k1 > sqrt(k2 + L)`` are
the Seeber-Horn inequalities, so :func:`stjax.tune.params.arm_st_from_raw` keeps every design inside them (the
guarantee is then the discrete-time ``|sigma| <= L Ts^2`` after finitely many steps)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..disturbances.pulse import OVERLOAD_FAMILY, random_overload_disturbance
from ..engines import Exponent
from ..stability import conditioned_st_condition
from ..stability.implicit import implicit_st_accuracy, seeber_andritsch_2025_implicit
from ..plants.base import ManipulatorPlant
from ..plants.arm import anthropomorphic_arm
from ..plants.manipulator import inverse_dynamics
from ..tasks import arm_paper_task, time_derivatives
from .family import RANDOM_PHASE_FAMILY, family_rate_bound
from .objective import ObjectiveWeights, _controller
from .params import arm_st_from_raw, arm_st_to_raw
from .presets import Preset, cache_key, register_preset
from .problem import FunctionParameterisation, Objective, TuningProblem
from .report import arm_cst_targets, arm_st_targets
from .verify import certificate, family_fn, hand_grid, paper_design

__all__ = ["arm_problem", "arm_family_fn", "task_torque_margin", "weights_of", "ARM_PRESET_KINDS", "PLAIN_OF"]

ARM_PRESET_KINDS = ("st", "cst", "ist", "cist")  # stjax tune arm-KIND
PLAIN_OF = {"cst": "st", "cist": "ist"}  # a conditioned law -> the plain law of the same discretisation
_LAW_NAMES = {"st": "arm_super_twisting", "cst": "arm_conditioned_st", "ist": "arm_implicit_st",
              "cist": "arm_conditioned_implicit_st"}


def task_torque_margin(arm, task, tau_max, f_max=0.8, horizon=19.0, n_times=1901):
    """Per joint ``tau_max - max_t |tau*(t)| - f_max``: what the actuator has left along the task after the
    nominal tracking torque ``tau* = M qdd* + C qd* + G + B qd*`` and the disturbance bound."""
    ts = jnp.linspace(0.0, horizon, n_times)
    r = jax.jit(jax.vmap(lambda t: time_derivatives(task, t, 2)))(ts)
    tau = jax.jit(jax.vmap(lambda a, b, c: inverse_dynamics(arm, a, b, c)))(r[:, 0], r[:, 1], r[:, 2])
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


_OVERLOAD_FNS: dict = {}


def _overload(cfg) -> bool:
    """The recipe trains and holds out on the overload family (``family = "overload"``; absent: random-phase)."""
    return cfg.get("family", "random-phase") == "overload"


def arm_family_fn(cfg: dict, n_dof: int = 4):
    """``key -> disturbance`` of a recipe's ``family``: the random-phase family (:func:`stjax.tune.verify.family_fn`),
    or it plus one load pulse beyond the recipe's torque limit (:func:`stjax.random_overload_disturbance`,
    ``family = "overload"``; docs/windup.md). One function object per setting, so that held-out runs share a compiled
    chunk."""
    if not _overload(cfg):
        return family_fn(n_dof)
    lim = float(cfg["torque_limit"])
    if (n_dof, lim) not in _OVERLOAD_FNS:
        _OVERLOAD_FNS[n_dof, lim] = lambda k: random_overload_disturbance(k, n_dof, tau_max=lim)
    return _OVERLOAD_FNS[n_dof, lim]


def _family_report(cfg) -> dict:
    """``family.training`` / ``family.heldout``'s description of the recipe's family."""
    if not _overload(cfg):
        return dict(RANDOM_PHASE_FAMILY)
    return {**OVERLOAD_FAMILY, "random_phase_base": dict(RANDOM_PHASE_FAMILY), "tau_max": float(cfg["torque_limit"]),
            "window_grace_s": float(cfg["window_grace_s"]),
            "lost_tracking": "excused from the window's start to window_grace_s after its end (stjax.metrics)"}


def _train_backend(kind):
    """The forward engine of the training rollouts: the whole-loop GPU kernel on a GPU for the plain law (the
    zeroth-order estimator and the baselines need forward rollouts only), else the default."""
    return "pallas" if kind == "st" and jax.default_backend() == "gpu" else "auto"


def _train_exponent(kind):
    """The plain law's exponent is -1/2 in every design (``arm_super_twisting`` fixes it), but the tuner's designs
    are built under ``vmap`` and so hand the engines a traced exponent, which the fast path and the kernel then
    compile both ways (``Exponent.RUNTIME``; on an H100 the training kernel's compile took 83 s, 39 s with the
    exponent vouched for). Vouched for here; the values are the same (RUNTIME takes the -1/2 branch)."""
    return Exponent.CLASSIC if kind == "st" else None


def _lst(d):
    return {k: np.asarray(v).tolist() for k, v in d.items()}


def _short(m):
    keys = ("iae_mean", "iae_p50", "iae_p95", "iae_max", "lost_tracking_rate", "n_lost", "peak_torque",
            "saturation_fraction", "chattering_index", "objective", "n_failed", "wall_s", "rollouts",
            "window_recovery_p50", "window_recovery_p95", "window_not_recovered", "window_peak_after_p50")
    return {k: m[k] for k in keys if k in m}


def weights_of(cfg) -> ObjectiveWeights:
    """The objective weights of a recipe's ``w_*`` and ``cvar_alpha`` keys."""
    return ObjectiveWeights(cfg["w_chattering"], cfg["w_saturation"], cfg["w_lost"], cfg["w_cvar"], cfg["cvar_alpha"])


def _raw0(cfg, L):
    m0, s0 = cfg["init_margin"], cfg["init_slope"]
    return arm_st_to_raw(1.5 * np.sqrt(m0 * L), 1.1 * m0 * L, s0, L)


def arm_problem(cfg: dict, kind: str = "st") -> TuningProblem:
    """The arm's training problem for the law ``kind`` (``"st"``: :func:`stjax.arm_super_twisting`, ``"cst"``:
    :func:`stjax.arm_conditioned_st`, ``"ist"``: :func:`stjax.arm_implicit_st`, ``"cist"``:
    :func:`stjax.arm_conditioned_implicit_st`, the implicit laws built for ``Ts = dt``) at the recipe's limit:
    per-joint ``k1``, ``k2``, ``surface_slope`` through :func:`stjax.tune.params.arm_st_from_raw` on the family's
    per-joint worst-case L (certified by construction: Seeber-Horn for the explicit laws, eq. 15 of Seeber &
    Andritsch 2025 for the implicit ones, the same inequalities), starting from the hand-grid point
    (``init_margin``, ``init_slope``)."""
    if kind not in ARM_PRESET_KINDS:
        raise ValueError(f"arm_problem: `kind` must be one of {ARM_PRESET_KINDS}, got {kind!r}.")
    lim = float(cfg["torque_limit"])
    arm, task, plant, fam, margin, need = _family(lim, int(cfg["L_samples"]))
    L = np.asarray(fam["worst"])
    Lj = jnp.asarray(L)
    raw0 = _raw0(cfg, L)
    param = FunctionParameterisation(
        ("k1", "k2", "surface_slope"), lambda r: arm_st_from_raw(r, Lj),
        lambda p: arm_st_to_raw(p["k1"], p["k2"], p["surface_slope"], L),
        words="k2 = L (1.001 + e^a), k1 = sqrt(k2 + L) (1.001 + e^b), slope = 0.1 + e^c per joint (Seeber-Horn region "
              "of the family's per-joint worst-case L)")
    h = float(cfg["train_horizon_s"])
    dt = float(cfg["dt"])

    if kind in ("ist", "cist"):  # nothing to smooth (the input is continuous in sigma): the tuner sees an exact law
        def controller(p):
            return _controller(arm, p, kind, plant.tau_max, None, Ts=dt)
    else:
        def controller(p, smooth_width=None):
            return _controller(arm, p, kind, plant.tau_max, smooth_width, Ts=dt)

    def design_log(raw):
        d = arm_st_from_raw(raw, Lj)
        return {"surface_slope": np.asarray(d["surface_slope"]).tolist(), "k2_over_L": (np.asarray(d["k2"]) / L).tolist()}

    extra = {"window_grace_s": float(cfg["window_grace_s"])} if _overload(cfg) else {}
    prob = TuningProblem(plant, task, arm_family_fn(cfg, plant.n_dof), controller, param.from_raw(raw0), horizon=h,
                         dt=float(cfg["dt"]), objective=Objective.from_weights(weights_of(cfg)), parameterisation=param,
                         name=f"arm-{kind}", transient_s=min(5.0, h / 2), backend=_train_backend(kind),
                         exponent=_train_exponent(kind), **extra,
                         info={"L": L, "fam": fam, "margin": margin, "need": need, "kind": kind,
                               "cache_key": cache_key(f"arm-{kind}", cfg, _train_backend(kind)),
                               "design_log": design_log})
    prob.raw0 = raw0  # exactly the hand-grid point (not its round trip through the parameterisation)
    return prob


def _companions(cfg, prob):
    plain = PLAIN_OF.get(prob.info["kind"])
    return {plain: arm_problem(cfg, plain)} if plain else {}


def _plain_key(kind):
    """The report's key of the plain law tuned beside a conditioned one (arm-cst: ``plain_st_tuned``)."""
    return f"plain_{PLAIN_OF[kind]}_tuned"


def _designs(ctx) -> dict:
    cfg, prob = ctx.cfg, ctx.problem
    main = prob.info["kind"]
    P = ctx.problems.get(main) or prob
    d = {"tuned": (P, ctx.trained[main].params, {"kind": main}), "paper": (P, paper_design(), {"kind": main}),
         "initial": (P, P.params(prob.raw0), {"kind": main})}
    plain = PLAIN_OF.get(main)
    if plain:
        Pp = ctx.problems.get(plain) or arm_problem(cfg, plain)
        d[_plain_key(main)] = (Pp, ctx.trained[plain].params, {"kind": plain})
        # The conditioned design's own gains under the plain law: what the conditioning alone changes (windup).
        d["tuned_gains_plain_law"] = (Pp, ctx.trained[main].params, {"kind": plain})
    for name, (raw, _, _) in ctx.baselines.items():
        d[name] = (P, P.params(raw), {"kind": main})
    for m, s, hd in (hand_grid(prob.info["L"], cfg["hand_margins"], cfg["hand_slopes"]) if cfg["hand_grid"] else []):
        d[f"hand_m{m:g}_s{s:g}"] = (P, hd, {"kind": main})
    return d


def _certificate(design, L, kind, margin, T):
    """The held-out row's certificate of a design under law ``kind``: Seeber-Horn per joint for the family's L
    (:func:`stjax.tune.verify.certificate`); the conditioned explicit law also its (reconstructed) condition for the
    task's torque margin; the implicit laws eq. 15 of Seeber & Andritsch 2025 (the same inequalities, a
    discrete-time guarantee: ``|sigma| <= L T^2`` after finitely many steps, ``T`` the sampling period) and, for the
    conditioned implicit law, that its saturated-case conditions (eq. 19) were not recovered."""
    c = certificate(design, L)
    k1, k2 = (np.broadcast_to(np.asarray(design[k], np.float64), np.shape(L)) for k in ("k1", "k2"))
    if kind == "cst":
        c["conditioned_st"] = bool(np.all(np.asarray(conditioned_st_condition(k1, k2, L, margin))))
    if kind in ("ist", "cist"):
        c["seeber_andritsch_2025_implicit"] = bool(np.all(np.asarray(seeber_andritsch_2025_implicit(k1, k2, L))))
        c["implicit_accuracy_L_T2"] = np.asarray(implicit_st_accuracy(np.asarray(L), T)).tolist()
        c["T"] = T
    if kind == "cist":
        c["saturated_conditions"] = ("not recovered (Seeber & Andritsch 2025, eq. 19): eq. 15 plus a disturbance "
                                     "strictly inside the limit is assumed, not checked")
    return c


def _heldout(cfg):
    return {"horizon": float(cfg["heldout_horizon_s"]), "transient_s": float(cfg["heldout_transient_s"]),
            "backend": "auto"}


def _report(ctx) -> dict:
    cfg, prob, held = ctx.cfg, ctx.problem, ctx.held
    main_kind, L, margin = prob.info["kind"], prob.info["L"], prob.info["margin"]
    fam, need, lim = prob.info["fam"], prob.info["need"], float(cfg["torque_limit"])
    designs = {k: v[1] for k, v in ctx.designs.items()}
    grid = hand_grid(L, cfg["hand_margins"], cfg["hand_slopes"]) if cfg["hand_grid"] else []
    baselines, budget, budget_b = ctx.baselines, ctx.budget, ctx.budget_b
    T = float(cfg["dt"])
    for name in held:
        held[name]["certificate"] = _certificate(designs[name], L, held[name]["kind"], margin, T)
    cert = _certificate(designs["tuned"], L, main_kind, margin, T)
    if main_kind in PLAIN_OF:
        cert["torque_margin_along_task"] = margin.tolist()
    cert["L_source"] = ("exact worst case over the random-phase family (phase, amplitude) along the task's "
                        "reference, per joint")
    if _overload(cfg):
        cert["L_source"] += ("; the load pulse's edges are not in L: they lie inside the excused windows, where no law "
                             "tracks, and the certificate speaks of the recovery after them (docs/windup.md)")
    result = {
        "target": ctx.name,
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
            "seed": int(cfg["heldout_seed"]), "wall_s": ctx.heldout_wall_s,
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
            "training": {**_family_report(cfg), "seed": int(cfg["seed"]), "batch_per_iteration": int(cfg["train_batch"]),
                         "horizon_s": float(cfg["train_horizon_s"])},
            "heldout": {**_family_report(cfg), "seed": int(cfg["heldout_seed"]), "n": int(cfg["heldout_n"]),
                        "horizon_s": float(cfg["heldout_horizon_s"])},
            "L_per_joint_worst": L.tolist(), "L_per_joint_nominal_F": np.asarray(fam["nominal"]).tolist(),
            "tracking_torque_max_along_task": need.tolist(),
        },
        "config": {k: v for k, v in cfg.items() if k != "scale_resolved"},
        "history": {k: v.history for k, v in ctx.trained.items()},
        "baseline_history": {k: v[1] for k, v in baselines.items()},
        "baseline_wall_s": {k: v[2] for k, v in baselines.items()},
        "device": str(jax.devices()[0]),
        "x64": bool(jax.config.jax_enable_x64),
    }
    if main_kind in PLAIN_OF:
        result["heldout"][_plain_key(main_kind)] = _short(held[_plain_key(main_kind)])
        result["heldout"]["tuned_gains_plain_law"] = _short(held["tuned_gains_plain_law"])
        result["cst_targets"] = arm_cst_targets(result, plain=_plain_key(main_kind))
    result["law"] = _LAW_NAMES[main_kind]
    if grid:
        result["targets"] = {name: arm_st_targets(result, name) for name in held if not name.startswith("hand")}
    return result


def _plot(ctx, result):
    from .plots import plot_report

    designs = {k: v[1] for k, v in ctx.designs.items()}
    kind_of = {k: v[2]["kind"] for k, v in ctx.designs.items()}
    P = ctx.problem
    plot_report(result, ctx.out, P.plant, P.task, designs, kind_of, jax.random.PRNGKey(int(ctx.cfg["heldout_seed"])),
                ctx.iae, family=P.family)


for _kind in ARM_PRESET_KINDS:
    register_preset(Preset(name=f"arm-{_kind}", build=lambda cfg, k=_kind: arm_problem(cfg, k), designs=_designs,
                           report=_report, heldout=_heldout, main_label=_kind, companions=_companions, plot=_plot))
