"""Presets: the library's four canned tuning problems, and the one run behind ``stjax tune NAME``.

``preset(name, config=None) -> TuningProblem`` for ``"arm-st"``, ``"arm-cst"``, ``"exo-istsmc"``, ``"exo-ist"``,
``"arm-pdplus"``
(their certified parameterisations inside; ``config`` overrides the recipe's keys, the table of
:data:`stjax.tune.cli.DEFAULTS`). Each preset registers itself (:func:`register_preset`) from the module that
defines its problem, its reference designs and its report; :func:`run_preset` is the one run function that serves
every preset: the tuner (:func:`stjax.tune.tune`), CMA-ES and random search at the tuner's rollouts (the same
function), held-out verification of every design (:func:`stjax.tune.evaluate`), and the preset's report
(``tuned.json``), with the compile and run seconds of each phase (``timings``).
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from pathlib import Path
from typing import Callable

import jax

from .problem import TuningProblem
from .tuner import _Timings, compile_log, evaluate, tune

__all__ = ["Preset", "register_preset", "preset", "PRESETS", "run_preset", "resolve_scale", "ESTIMATOR_METHOD",
           "cache_key"]

ESTIMATOR_METHOD = {"zo": "zo-adam", "pathwise": "pathwise", "mix": "mixed"}
PRESETS: dict = {}
# the modules whose import registers the presets (a new preset: one more module here, nothing else)
_MODULES = ("stjax.tune.run", "stjax.tune.exo_run", "stjax.tune.exo_ist_run", "stjax.tune.pdplus_run")


@dataclasses.dataclass(frozen=True)
class Preset:
    """A registered preset.

    Attributes:
        name: ``stjax tune NAME``.
        build: ``cfg -> TuningProblem`` (the training problem).
        designs: ``ctx -> {name: (problem, params, extra)}``: every design the report holds out (``extra``: keys
            added to its held-out row, e.g. the law), in the report's order.
        report: ``ctx -> dict``: tuned.json (the run adds ``timings`` and ``wall_time_s``).
        companions: ``(cfg, problem) -> {label: problem}`` tuned beside the main one (arm-cst: the plain law).
        heldout: ``cfg -> evaluate keywords`` (horizon, transient, ...).
        main_label: the main training's label (checkpoint ``checkpoint_{label}.npz`` or ``checkpoint.npz``).
        tune_options: ``cfg -> tune keywords`` of the gradient method.
        aliases: ``ctx -> {design: other}``: designs identical to another, reused rather than rerun.
        plot: ``(ctx, result) -> None``: the figures (errors are recorded, not raised).
    """

    name: str
    build: Callable
    designs: Callable
    report: Callable
    heldout: Callable
    main_label: str = "main"
    checkpoint_names: dict = dataclasses.field(default_factory=dict)
    companions: Callable | None = None
    tune_options: Callable | None = None
    aliases: Callable | None = None
    plot: Callable | None = None
    x64: bool = False


# Recipe keys that do not change a preset's traced functions (the loop's settings, the held-out runs' and the
# report's, and the objective weights, which the functions take as arguments); every other key is part of
# :func:`cache_key`.
_NOT_TRACED = frozenset({
    "iterations", "learning_rate", "lr_final", "sigma", "n_pairs", "refresh", "seed", "heldout_seed", "heldout_n",
    "heldout_horizon_s", "heldout_transient_s", "heldout_fault_onset_s", "baselines", "baseline_budget_factor",
    "extra_cma_factor", "cma_sigma0", "rs_radius", "plots", "estimator", "zo_directions", "w_chattering",
    "w_saturation", "w_lost", "w_cvar", "init_margin", "init_slope", "case2_runs", "scale", "scale_resolved",
    "gpu_train_batch", "gpu_heldout_n", "train_batch", "hand_grid", "hand_margins", "hand_slopes",
    "hand_pole_scales", "hand_wn_scales", "hand_zetas"})


def cache_key(name: str, cfg: dict, *extra) -> tuple:
    """The key under which a preset problem's compiled functions are shared in the process: its name and every
    recipe value its traced functions depend on (``cvar_alpha`` included: it sets the CVaR tail's size)."""
    items = tuple(sorted((k, repr(v)) for k, v in cfg.items() if k not in _NOT_TRACED))
    return (name, items) + tuple(repr(e) for e in extra)


def register_preset(p: Preset) -> Preset:
    PRESETS[p.name] = p
    return p


def _load():
    for m in _MODULES:
        importlib.import_module(m)


def get_preset(name: str) -> Preset:
    _load()
    if name not in PRESETS:
        raise ValueError(f"preset {name!r} is not defined; available: {', '.join(sorted(PRESETS))}.")
    return PRESETS[name]


def resolve_scale(cfg: dict) -> dict:
    """``cfg`` with ``scale`` resolved (``"auto"``: ``"gpu"`` where ``jax.default_backend()`` is a GPU) and, at the
    GPU scale, the training batch and held-out count raised to ``gpu_train_batch`` / ``gpu_heldout_n``."""
    cfg = dict(cfg)
    scale = cfg.get("scale", "cpu")
    if scale == "auto":
        scale = "gpu" if jax.default_backend() == "gpu" else "cpu"
    cfg["scale_resolved"] = scale
    if scale == "gpu":
        for k in ("train_batch", "heldout_n"):
            g = cfg.get(f"gpu_{k}")
            if g is not None:
                cfg[k] = max(int(cfg[k]), int(g))
    return cfg


def preset(name: str, config: dict | None = None) -> TuningProblem:
    """The training :class:`~stjax.tune.TuningProblem` of a preset, with the recipe's defaults (``config``
    overrides keys; :func:`stjax.tune.cli.load_config`'s checks apply)."""
    from .cli import load_config
    from .config_rules import check_config

    p = get_preset(name)
    cfg = load_config(name)
    if config:
        unknown = sorted(set(config) - set(cfg))
        if unknown:
            raise ValueError(f"preset({name!r}): unknown keys {unknown}; allowed: {', '.join(sorted(cfg))}.")
        cfg.update(config)
        check_config(name, cfg)
    return p.build(resolve_scale(cfg))


@dataclasses.dataclass
class RunContext:
    """What a preset's ``designs`` and ``report`` see."""

    name: str
    cfg: dict
    out: Path
    problem: TuningProblem
    key: object
    trained: dict = dataclasses.field(default_factory=dict)  # label -> TuningResult
    problems: dict = dataclasses.field(default_factory=dict)  # label -> TuningProblem (trained)
    baselines: dict = dataclasses.field(default_factory=dict)  # name -> (raw, history, wall_s)
    budget: int = 0
    budget_b: int = 0
    designs: dict = dataclasses.field(default_factory=dict)  # name -> (problem, params, extra)
    held: dict = dataclasses.field(default_factory=dict)  # name -> metrics
    iae: dict = dataclasses.field(default_factory=dict)  # name -> per-realisation IAE
    heldout_wall_s: float = 0.0
    resume: bool = True
    progress: object = True
    timings: _Timings | None = None


def _gradient_options(cfg):
    o = {"learning_rate": float(cfg["learning_rate"]), "lr_final": float(cfg["lr_final"]),
         "n_pairs": int(cfg["n_pairs"]), "refresh": int(cfg["refresh"])}
    if cfg["estimator"] in ("zo", "mix"):
        o["sigma"] = float(cfg["sigma"])
        o["directions"] = cfg.get("zo_directions", "gaussian")
    if cfg["estimator"] == "pathwise":
        o.pop("sigma", None)
    return o


def _merge_timings(into: _Timings, res, phase):
    v = res.timings.get(phase, {})
    e = into.entry(phase)
    for k in ("compile_s", "run_s", "host_s"):
        if k in v:
            e[k] = e.get(k, 0.0) + v[k]
    e["n_compilations"] += v.get("n_compilations", 0)


def tuner_vs_baselines(held: dict, baselines) -> dict | None:
    """The tuner's held-out objective against the derivative-free baselines' at its rollouts (``baselines``: the
    names of the designs they returned, as held out in ``held``):
    ``{"tuned": J, "baselines": {name: J}, "beaten_by": [names whose J is lower, best first]}``; None without
    baselines. The run's ``gains`` stay the tuner's: a baseline that did better is reported, not swapped in (the
    held-out set would then pick the design it scores)."""
    t = held.get("tuned", {}).get("objective")
    rows = {b: float(held[b]["objective"]) for b in baselines if "objective" in held.get(b, {})}
    if t is None or not rows:
        return None
    t = float(t)
    better = {b: v for b, v in rows.items() if v < t or (v == v and t != t)}  # a NaN tuner objective is beaten
    return {"tuned": t, "baselines": rows, "beaten_by": sorted(better, key=better.get)}


def run_preset(name: str, cfg: dict, out: Path, *, resume=True, progress=True) -> dict:
    """The run behind ``stjax tune NAME`` (module docstring): returns the tuned.json dict."""
    p = get_preset(name)
    if p.x64 and not jax.config.jax_enable_x64:
        raise ValueError(f"stjax tune {name} needs float64: call jax.config.update('jax_enable_x64', True) first.")
    cfg = resolve_scale(cfg)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings = _Timings()
    t0 = time.perf_counter()
    with compile_log.phase_of("setup"):
        prob = p.build(cfg)
    timings.entry("setup")["run_s"] += time.perf_counter() - t0
    key = jax.random.PRNGKey(int(cfg["seed"]))
    ctx = RunContext(name, cfg, out, prob, key, resume=resume, progress=progress, timings=timings)
    method = ESTIMATOR_METHOD[cfg["estimator"]]
    opts = (p.tune_options or _gradient_options)(cfg)
    trainings = {p.main_label: prob, **(p.companions(cfg, prob) if p.companions else {})}
    for label, tp in trainings.items():
        ckpt = out / p.checkpoint_names.get(label, f"checkpoint_{label}.npz")
        if not resume:
            for f in (ckpt, ckpt.with_suffix(".json")):
                f.unlink(missing_ok=True)
        res = tune(tp, method=method, iterations=int(cfg["iterations"]), batch=int(cfg["train_batch"]), key=key,
                   checkpoint=ckpt, progress=progress, label=f"tune {label} ({cfg['estimator']})", phase="train",
                   **opts)
        _merge_timings(timings, res, "train")
        ctx.trained[label], ctx.problems[label] = res, tp
    ctx.budget = int(ctx.trained[p.main_label].rollouts)
    ctx.budget_b = int(round(ctx.budget * float(cfg["baseline_budget_factor"])))
    if cfg["baselines"]:
        pop, batch = 2 * int(cfg["n_pairs"]) + 1, int(cfg["train_batch"])
        runs = [("cma_es", "cma-es", ctx.budget_b, 7), ("random_search", "random", ctx.budget_b, 8)]
        x = float(cfg.get("extra_cma_factor", 0.0))
        if x > 0:
            runs.append((f"cma_es_x{x:g}", "cma-es", int(round(ctx.budget * x)), 7))
        for bname, m, budget, fold in runs:
            gens = budget // (pop * batch)
            if gens < 1:
                ctx.baselines[bname] = (prob.raw0, [], 0.0)
                continue
            bopts = {"popsize": pop}
            if m == "cma-es":
                bopts.update(sigma0=float(cfg["cma_sigma0"]), seed=int(cfg["seed"]), refresh=int(cfg["refresh"]))
            else:
                bopts.update(radius=float(cfg["rs_radius"]))
            res = tune(prob, method=m, iterations=gens, batch=batch, key=jax.random.fold_in(key, fold),
                       progress=progress, label=f"{bname} ({budget} rollouts)", phase=bname, **bopts)
            _merge_timings(timings, res, bname)
            hist = [{k: v for k, v in h.items() if k not in ("iteration", "objective", "wall_s")}
                    for h in res.history]
            ctx.baselines[bname] = (res.raw, hist, res.wall_time_s)
    ctx.designs = p.designs(ctx)
    alias = p.aliases(ctx) if p.aliases else {}
    hkw = p.heldout(cfg)
    hkey = jax.random.PRNGKey(int(cfg["heldout_seed"]))
    folder = hkw.pop("folder", "heldout_runs")
    t_ver = time.perf_counter()
    from .report import print_heldout

    for dname, (dp, params, extra) in ctx.designs.items():
        if dname in alias and alias[dname] in ctx.held:
            ctx.held[dname] = dict(ctx.held[alias[dname]])
            ctx.iae[dname] = ctx.iae[alias[dname]]
            continue
        met = evaluate(dp, params, n=int(cfg["heldout_n"]), key=hkey, return_iae=True, timings=timings,
                       out_dir=str(out / folder / dname) if resume else None, **hkw)
        ctx.iae[dname] = met.pop("_iae")
        met.pop("feasible", None)
        met.update(extra)
        ctx.held[dname] = met
        if progress not in (False, "none"):
            print_heldout(dname, met)
    ctx.heldout_wall_s = time.perf_counter() - t_ver
    result = p.report(ctx)
    result["tuner_vs_baselines"] = tuner_vs_baselines(ctx.held, ctx.baselines)
    if cfg.get("plots", False) and p.plot is not None:
        t1 = time.perf_counter()
        try:
            with compile_log.phase_of("plots"):
                p.plot(ctx, result)
        except Exception as e:  # a figure must not lose the numbers
            result["plot_error"] = repr(e)
        timings.entry("plots")["run_s"] += time.perf_counter() - t1
    result["timings"] = timings.as_dict()
    result["scale"] = cfg["scale_resolved"]
    result["devices"] = [str(d) for d in jax.local_devices()]
    return result

