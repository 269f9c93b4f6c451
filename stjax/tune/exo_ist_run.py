"""The exoskeleton preset ``exo-ist`` (:func:`stjax.tune.preset`): the exoskeleton paper's STSMC (``lam = -1/2``)
on exo-istsmc's problem (randomised case 4 + case-2 fault, the recipe of :mod:`.exo_run`), with the reaching law
chosen by the recipe's ``kind``:

* ``"ist"``: the proper implicit super-twisting law (Seeber & Andritsch 2025, :func:`stjax.exo_implicit_st`),
  built for the recipe's controller period ``Ts``;
* ``"st"``: the explicit Euler STSMC (:func:`stjax.exo_super_twisting` with ``lam = -1/2``), on the same
  parameterisation, family, objective and held-out realisations, so that the two laws are tuned alike.

Parameterisation (10 raw reals, :func:`exo_st_from_raw`): exo-istsmc's without the exponent -- three negative real
surface poles per joint (Hurwitz by construction) and ``k1 = e^a``, ``k2 = e^b`` per joint. The start is
exo-istsmc's: the triple pole at -5 with Levant's gains for the case-2 fault's ``L`` (which are inside eq. 15's
region ``k2 > L``, ``k1 > sqrt(k2 + L)`` for that ``L``: ``1.1 > 1``, ``1.5 > sqrt(2.1)``).

The certificate reports the Hurwitz check and, per joint, the super-twisting conditions for that ``L``
(``implicit=True`` for the implicit law: eq. 15 and ``L T^2``). That ``L`` is a design value (the fault's jump in
``ds/dt`` asked to be absorbed within 1 s), not a Lipschitz bound of a continuous perturbation: the conditions are
reported, not enforced.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import exo_implicit_st, exo_super_twisting, levant_1998_gains, st_stability_report
from .exo import exo_family_fn, exo_istsmc_from_raw, exo_istsmc_to_raw
from .exo_run import (_case2_runs, _digest, _exo_heldout, _families, _hand, _lst_np, _plant_task, _setting,
                      exo_default_design, hurwitz_certificate)
from .presets import Preset, cache_key, register_preset
from .problem import FunctionParameterisation, Objective, TuningProblem
from .run import _lst, _short, weights_of

__all__ = ["exo_ist_problem", "exo_st_from_raw", "exo_st_to_raw", "exo_st_controller", "check_exo_ist_tuned_json"]

N_RAW = 10  # 3 x 2 pole magnitudes, k1 (2), k2 (2)
LAWS = {"ist": "exo_implicit_st (proper implicit STSMC, Seeber & Andritsch 2025, built for Ts)",
        "st": "exo_super_twisting(lam=-0.5) (explicit Euler STSMC)"}


def exo_st_from_raw(raw) -> dict:
    """``{"poles" (3, 2), "c" (3, 2), "k1" (2,), "k2" (2,)}`` from the raw vector ``(10,)``: exo-istsmc's map
    (:func:`stjax.tune.exo.exo_istsmc_from_raw`) without the exponent. Differentiable, jit/vmap-able."""
    raw = jnp.asarray(raw)
    d = exo_istsmc_from_raw(jnp.concatenate([raw, jnp.zeros((2,), raw.dtype)]))
    return {k: d[k] for k in ("poles", "c", "k1", "k2")}


def exo_st_to_raw(poles, k1, k2):
    """The raw vector ``(10,)`` of a design (inverse of :func:`exo_st_from_raw`; ``ValueError`` as
    :func:`stjax.tune.exo.exo_istsmc_to_raw`)."""
    return exo_istsmc_to_raw(poles, k1, k2, -0.3)[:N_RAW]


def exo_st_design(poles, k1, k2) -> dict:
    """A design dict (NumPy) through the parameterisation (every design with the tuned one's shapes)."""
    return _lst_np(exo_st_from_raw(exo_st_to_raw(poles, k1, k2)))


def exo_st_controller(params, design, kind: str, Ts: float, smooth_width=0.0):
    """The controller of a design dict (``c``, ``k1``, ``k2``): the implicit STSMC (``kind="ist"``, for ``Ts``) or
    the explicit one (``"st"``, ``smooth_width`` as :func:`stjax.exo_super_twisting`)."""
    if kind == "ist":
        return exo_implicit_st(params, c=design["c"], k1=design["k1"], k2=design["k2"], Ts=Ts)
    if kind == "st":
        return exo_super_twisting(params, c=design["c"], k1=design["k1"], k2=design["k2"], lam=-0.5,
                                  smooth_width=smooth_width)
    raise ValueError(f"exo-ist: `kind` = {kind!r}: must be one of {sorted(LAWS)}.")


def exo_ist_problem(cfg: dict, family=None) -> TuningProblem:
    """The exoskeleton's STSMC training problem for ``cfg["kind"]`` (``family``: the held-out one instead of the
    training family); module docstring."""
    lim, kind, Ts = float(cfg["torque_limit"]), str(cfg["kind"]), float(cfg["Ts"])
    plant, task, x0 = _plant_task(lim)
    default, lev = exo_default_design(lim)
    train_fam, held_fam = _families(cfg)
    fam = train_fam if family is None else family
    raw0 = exo_st_to_raw(default["poles"], default["k1"], default["k2"])
    param = FunctionParameterisation(("poles", "c", "k1", "k2"), exo_st_from_raw,
                                     lambda p: exo_st_to_raw(p["poles"], p["k1"], p["k2"]),
                                     words="exo_st_from_raw: poles -(0.01 + e^r), k1 = e^a, k2 = e^b")

    def controller(p, smooth_width=0.0):
        return exo_st_controller(plant.params, p, kind, Ts, smooth_width)

    def design_log(raw):
        d = exo_st_from_raw(raw)
        return {k: np.asarray(d[k]).tolist() for k in ("poles", "k1", "k2")}

    prob = TuningProblem(plant, task, exo_family_fn(fam), controller, param.from_raw(raw0),
                         horizon=float(cfg["train_horizon_s"]), dt=float(cfg["dt"]),
                         objective=Objective.from_weights(weights_of(cfg)), parameterisation=param,
                         name=f"exo-ist ({kind})", x0=x0, Ts=Ts, transient_s=float(cfg["transient_s"]),
                         backend="generic",
                         info={"L": float(lev["L"]), "lev": lev, "default": exo_st_design(default["poles"],
                                                                                          default["k1"], default["k2"]),
                               "train_family": train_fam, "heldout_family": held_fam, "design_log": design_log,
                               "cache_key": cache_key("exo-ist", cfg, fam)})
    prob.raw0 = raw0
    return prob


def exo_ist_certificate(design, L, kind, Ts) -> dict:
    """The surface's Hurwitz check and, per joint, :func:`stjax.st_stability_report` for ``L`` (``implicit=True``
    with ``T = Ts`` for the implicit law)."""
    kw = dict(implicit=True, T=Ts) if kind == "ist" else {}
    reps = [st_stability_report(float(design["k1"][j]), float(design["k2"][j]), float(L), **kw) for j in range(2)]
    name = "seeber_andritsch_2025_implicit" if kind == "ist" else None
    return {**hurwitz_certificate(design),
            "super_twisting": {
                "L": float(L), "certified_per_joint": [bool(r.certified) for r in reps],
                "condition": name or "the report's certificates for the explicit law (Seeber-Horn 2017, Levant 1998)",
                "implicit_accuracy_L_T2": float(L) * Ts * Ts if kind == "ist" else None,
                "L_is": "a design value (the case-2 fault's jump in ds/dt over 1 s), not a Lipschitz bound: "
                        "reported, not enforced",
                "reports": [r.as_dict() for r in reps]}}


def _designs(ctx) -> dict:
    cfg, prob = ctx.cfg, ctx.problem
    S = _setting()
    H = exo_ist_problem(cfg, prob.info["heldout_family"])
    d0, L = prob.info["default"], prob.info["L"]
    d = {"tuned": _lst_np(ctx.trained["main"].params), "paper": exo_st_design([-5.0] * 3, S.K1_PAPER, S.K2_PAPER),
         "hurwitz_default": d0}
    for name, (raw, _, _) in ctx.baselines.items():
        d[name] = _lst_np(exo_st_from_raw(raw))
    for m, s in (_hand(cfg) if cfg["hand_grid"] else []):
        k1, k2 = (float(v) for v in levant_1998_gains(m * L))
        d[f"hand_m{m:g}_p{s:g}"] = exo_st_design(s * np.asarray(d0["poles"]), k1, k2)
    return {k: (H, v, {}) for k, v in d.items()}


def _aliases(ctx):
    return {"hand_m1_p1": "hurwitz_default"} if "hand_m1_p1" in ctx.designs else {}


def _heldout(cfg):
    # exo-istsmc's held-out runs; the folder also names the law (the two laws' chunks must not be reused for each
    # other).
    h = _exo_heldout(cfg)
    h["folder"] = f"heldout_runs_{cfg['kind']}_{_digest(_families(cfg)[1])}"
    return h


def _report(ctx) -> dict:
    cfg, prob, held = ctx.cfg, ctx.problem, ctx.held
    S = _setting()
    kind, Ts = str(cfg["kind"]), float(cfg["Ts"])
    plant, task, x0 = _plant_task(float(cfg["torque_limit"]))
    designs = {k: v[1] for k, v in ctx.designs.items()}
    L = prob.info["L"]
    grid = _hand(cfg) if cfg["hand_grid"] else []
    case2 = {}
    if cfg["case2_runs"]:
        case2, _ = _case2_runs(plant, task, x0, {k: designs[k] for k in ("paper", "hurwitz_default", "tuned")},
                               float(cfg["heldout_horizon_s"]), float(cfg["dt"]), Ts, float(cfg["transient_s"]),
                               build=lambda params, d: exo_st_controller(params, d, kind, Ts))
    b = ctx.baselines
    return {
        "target": ctx.name, "kind": kind, "law": LAWS[kind],
        "gains": _lst(designs["tuned"]),
        "certificate": {**exo_ist_certificate(designs["tuned"], L, kind, Ts), "L_source": prob.info["lev"]["source"]},
        "heldout": {
            **{k: _short(held[k]) for k in held if not k.startswith("hand")},
            "hand": [{"margin": m, "pole_scale": s, **_short(held[f"hand_m{m:g}_p{s:g}"])} for m, s in grid],
            "n": int(cfg["heldout_n"]), "horizon_s": float(cfg["heldout_horizon_s"]),
            "seed": int(cfg["heldout_seed"]), "wall_s": ctx.heldout_wall_s, "full": held,
        },
        "case2": {"setting": f"the paper's case 2: gain {S.FAULT_GAIN:g} on joint 2 from {S.T_FAULT:g} s, no other "
                             f"disturbance, {cfg['heldout_horizon_s']:g} s", **case2} if case2 else None,
        "designs": {k: _lst(v) for k, v in designs.items() if not k.startswith("hand")},
        "torque_limit": float(cfg["torque_limit"]) or None,
        "rollouts_used": {"gradient": ctx.budget, "baseline_budget": ctx.budget_b,
                          **{k: int(v[1][-1]["rollouts"]) for k, v in b.items() if v[1]}},
        "family": {"design": {"n_raw": N_RAW, "in_words": "per joint: three negative real surface poles (log "
                                                          "magnitudes), log k1, log k2; lam = -1/2"},
                   "training": {**prob.info["train_family"].describe(), "seed": int(cfg["seed"]),
                                "batch_per_iteration": int(cfg["train_batch"]),
                                "horizon_s": float(cfg["train_horizon_s"])},
                   "heldout": {**prob.info["heldout_family"].describe(), "seed": int(cfg["heldout_seed"]),
                               "n": int(cfg["heldout_n"]), "horizon_s": float(cfg["heldout_horizon_s"])},
                   "L_fault": prob.info["lev"]},
        "config": {k: v for k, v in cfg.items() if k != "scale_resolved"},
        "history": {"main": ctx.trained["main"].history},
        "baseline_history": {k: v[1] for k, v in b.items()},
        "train_wall_s": ctx.trained["main"].wall_time_s,
        "baseline_wall_s": {k: v[2] for k, v in b.items()},
        "device": str(jax.devices()[0]), "x64": bool(jax.config.jax_enable_x64),
    }


def check_exo_ist_tuned_json(d: dict) -> None:
    """Raise ``ValueError`` naming the first field where ``d`` departs from the exo-ist tuned.json schema."""
    for k in ("kind", "law", "gains", "certificate", "heldout", "rollouts_used", "family"):
        if k not in d:
            raise ValueError(f"tuned.json (exo-ist): missing key {k!r}")
    if d["kind"] not in LAWS:
        raise ValueError(f"tuned.json (exo-ist): kind {d['kind']!r} is not one of {sorted(LAWS)}")
    for k, shape in (("poles", (3, 2)), ("c", (3, 2)), ("k1", (2,)), ("k2", (2,))):
        if np.shape(d["gains"].get(k)) != shape:
            raise ValueError(f"tuned.json (exo-ist): gains.{k} must have shape {shape}")
    for name in ("tuned", "paper", "hurwitz_default"):
        row = d["heldout"].get(name)
        if not isinstance(row, dict) or not isinstance(row.get("iae_mean"), (int, float)):
            raise ValueError(f"tuned.json (exo-ist): heldout.{name}.iae_mean must be a number")
    if not isinstance(d["certificate"].get("hurwitz"), bool):
        raise ValueError("tuned.json (exo-ist): certificate.hurwitz must be a bool")


register_preset(Preset(name="exo-ist", build=exo_ist_problem, designs=_designs, report=_report, heldout=_heldout,
                       main_label="main", checkpoint_names={"main": "checkpoint.npz"}, aliases=_aliases, x64=True))
