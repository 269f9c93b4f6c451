"""``tune`` and ``evaluate``: any :class:`~stjax.tune.TuningProblem`, five methods, one compiled function per phase.

Methods (``tune(problem, method=...)``):

* ``"zo-adam"`` — antithetic zeroth-order gradient (:func:`stjax.tune.estimators.zeroth_order_grad`: ``n_pairs``
  perturbed pairs plus the centre, ``2 n_pairs + 1`` designs on the same ``batch`` realisations in one call) with
  Adam (cosine-decayed step from ``learning_rate`` to ``lr_final``) in raw coordinates;
* ``"pathwise"`` — the per-realisation forward-mode Jacobian of the law smoothed with an annealed width
  (``width0`` to ``width1``; the exact law when the controller takes no ``smooth_width``), rows aggregated robustly
  (:func:`stjax.tune.estimators.robust_rows`), with Adam; its rollouts run on
  :meth:`~stjax.tune.TuningProblem.tangent_backend`'s engine (the GPU kernel's tangent kernel on a GPU, the CPU fast
  path on a CPU);
* ``"mixed"`` — the per-coordinate inverse-variance combination of the two;
* ``"cma-es"`` — pycma's CMA-ES (Hansen), the whole population in one call per generation (``iterations``
  generations of ``popsize`` designs, default ``2 n_pairs + 1``: the executable the gradient methods compiled);
* ``"random"`` — uniform random search in a box of half-width ``radius`` (raw coordinates) around the start:
  ``iterations`` rounds of ``popsize`` candidates on one batch, a call per round (the same executable again).

The batch of iteration ``i`` is drawn from ``fold_in(key, i // refresh)`` (common random numbers across ``refresh``
iterations; ``docs/tuning.md`` says why) and the directions from ``fold_in(fold_in(key, 2^30), i)``: nothing depends
on the wall clock, so the same key gives the same result and an interrupted run resumes bit for bit from its
``checkpoint``. Every phase's function is compiled once per run (ahead of time, so that its compile seconds are
measured apart from its run seconds; ``TuningResult.timings``). The training batch is split over the local devices
(``jax.shard_map``, realisations independent) when their number divides it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .engine import TuneState, batch_keys, checkpoint_meta, load_checkpoint, save_checkpoint
from .estimators import mixed_grad, pathwise_grad, zeroth_order_grad
from .objective import realisation_terms, tail_weights
from .problem import TuningProblem

__all__ = ["tune", "evaluate", "TuningResult", "METHODS", "compile_log", "pathwise_objective_grad"]

METHODS = ("zo-adam", "pathwise", "mixed", "cma-es", "random")
_GRADIENT = {"zo-adam": "zo", "pathwise": "pathwise", "mixed": "mix"}

# option: (default, check, what is allowed)
_POS_INT = (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1, "an integer >= 1")
_POS = (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0,
        "a number > 0")
_OPTIONS = {
    "learning_rate": (0.1, *_POS), "lr_final": (0.01, *_POS), "sigma": (0.1, *_POS), "n_pairs": (8, *_POS_INT),
    "directions": ("gaussian", lambda v: v in ("gaussian", "orthogonal"), "'gaussian' or 'orthogonal'"),
    "refresh": (10, *_POS_INT), "width0": (0.05, *_POS), "width1": (0.005, *_POS), "drop_ratio": (100.0, *_POS),
    "popsize": (None, lambda v: v is None or _POS_INT[0](v) and v >= 2, "an integer >= 2"),
    "sigma0": (0.3, *_POS), "radius": (1.5, *_POS), "seed": (0, lambda v: isinstance(v, int), "an integer"),
    "raw0": (None, lambda v: True, "a raw start vector"),
}
_METHOD_OPTIONS = {
    "zo-adam": ("learning_rate", "lr_final", "sigma", "n_pairs", "directions", "refresh", "raw0"),
    "pathwise": ("learning_rate", "lr_final", "refresh", "width0", "width1", "drop_ratio", "n_pairs", "raw0"),
    "mixed": ("learning_rate", "lr_final", "sigma", "n_pairs", "directions", "refresh", "width0", "width1",
              "drop_ratio", "raw0"),
    "cma-es": ("popsize", "sigma0", "refresh", "seed", "n_pairs", "raw0"),
    "random": ("popsize", "radius", "n_pairs", "raw0"),
}


@dataclasses.dataclass(frozen=True)
class TuningResult:
    """What :func:`tune` returns. ``params``: the tuned parameters (NumPy); ``controller``: built from them;
    ``objective``: their objective on the last training batch (as the method sees it: the exact law for
    zo-adam, CMA-ES and random search, the smoothed one without the tracking-loss indicator for pathwise);
    ``history``: one dict per iteration (at least ``objective``, ``rollouts``, ``wall_s`` and ``raw``, the raw
    design the objective belongs to: CMA-ES's mean after the generation, random search's best so far); ``rollouts``: rollouts
    the search used; ``timings``: ``{phase: {"compile_s", "run_s", "n_compilations"}}`` plus totals of every XLA
    compilation in the run; ``feasible``: whether the returned design satisfies the constraint (if the final
    iterate did not, the last feasible one is returned and ``returned`` says so)."""

    params: dict
    controller: object
    objective: float
    history: list
    rollouts: int
    wall_time_s: float
    timings: dict
    raw: np.ndarray
    method: str
    feasible: bool = True
    returned: str = "final"
    resumed_from: int = 0


# -- compilation log -------------------------------------------------------------------------------------------------
class _CompileLog:
    """Every XLA compilation's seconds (``jax.monitoring``'s backend-compile event), attributed to the phase open at
    the time, plus the persistent cache's hits."""

    def __init__(self):
        self.phase = None
        self.events: list = []
        self.hits = 0
        self._registered = False

    def _listen(self, event, duration, **_):
        if event == "/jax/core/compile/backend_compile_duration":
            self.events.append((self.phase, float(duration)))

    def _listen_event(self, event, **_):
        if event == "/jax/compilation_cache/cache_hits":
            self.hits += 1

    def register(self):
        if not self._registered:
            jax.monitoring.register_event_duration_secs_listener(self._listen)
            jax.monitoring.register_event_listener(self._listen_event)
            self._registered = True

    @contextlib.contextmanager
    def phase_of(self, name):
        self.register()
        prev, self.phase = self.phase, name
        try:
            yield
        finally:
            self.phase = prev

    def summary(self, since: int = 0, big: float = 1.0) -> dict:
        ev = self.events[since:]
        per = {}
        for ph, d in ev:
            p = per.setdefault(ph or "other", {"xla_compilations": 0, "xla_compile_s": 0.0, f"over_{big:g}s": 0})
            p["xla_compilations"] += 1
            p["xla_compile_s"] += d
            p[f"over_{big:g}s"] += int(d >= big)
        return per


compile_log = _CompileLog()


class _Timings:
    def __init__(self):
        self.phases: dict = {}
        self.start = len(compile_log.events)

    def entry(self, phase):
        return self.phases.setdefault(phase, {"compile_s": 0.0, "run_s": 0.0, "n_compilations": 0})

    def as_dict(self):
        xla = compile_log.summary(self.start)
        out = {k: dict(v) for k, v in self.phases.items()}
        for k, v in xla.items():
            out.setdefault(k, {"compile_s": 0.0, "run_s": 0.0, "n_compilations": 0}).update(v)
        out["total"] = {"n_compilations": sum(v["n_compilations"] for v in self.phases.values()),
                        "compile_s": sum(v["compile_s"] for v in self.phases.values()),
                        "run_s": sum(v["run_s"] for v in self.phases.values()),
                        "xla_compilations": sum(v["xla_compilations"] for v in xla.values()),
                        "xla_compile_s": sum(v["xla_compile_s"] for v in xla.values()),
                        "persistent_cache_hits": compile_log.hits}
        return out


def _devices_for(batch, devices):
    devs = list(jax.local_devices() if devices is None else devices)
    return devs if len(devs) > 1 and batch % len(devs) == 0 else devs[:1]


# Compiled functions of problems that say what they are (``info["cache_key"]``, the presets: every setting their
# functions depend on), shared by every problem with that key in the process -- the runs of one process (tests, a
# Pareto front, the CLI's tuner and baselines) compile each function once. Other problems keep their own.
_SHARED: dict = {}


def _store(problem: TuningProblem) -> dict:
    key = problem.info.get("cache_key")
    return problem._cache if key is None else _SHARED.setdefault(key, {})


def _compiled(problem: TuningProblem, kind: str, args, timings: _Timings | None, phase: str, devices, **static):
    """The ahead-of-time compiled ``kind`` function of ``problem`` for these argument shapes (one per shape and
    device set per problem, shared by every method and run), its compile seconds booked on ``phase``."""
    shapes = tuple((tuple(np.shape(a)), str(jnp.asarray(a).dtype)) for a in args)
    ck = (kind, shapes, tuple(str(d) for d in devices), tuple(sorted(static.items())))
    store = _store(problem)
    if ck not in store:
        fn = _function(problem, kind, devices, **static)
        t0 = time.perf_counter()
        with compile_log.phase_of(phase):
            exe = jax.jit(fn).lower(*args).compile()
        dt = time.perf_counter() - t0
        store[ck] = exe
        if timings is not None:
            e = timings.entry(phase)
            e["compile_s"] += dt
            e["n_compilations"] += 1
    return store[ck]


def _sharded(problem, devices, fn_rollouts):
    """``fn_rollouts(raws, keys)`` with the realisations split over ``devices`` (``shard_map``; no communication)."""
    if len(devices) == 1:
        return fn_rollouts
    mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
    P = jax.sharding.PartitionSpec
    return jax.shard_map(fn_rollouts, mesh=mesh, in_specs=(P(), P("batch")), out_specs=P(None, "batch"),
                         check_vma=False)


def _function(problem: TuningProblem, kind, devices, **static):
    if kind == "objective":
        roll = _sharded(problem, devices, lambda raws, keys: problem.rollouts(raws, keys))
        return lambda raws, keys, wvec: problem.objective_values(raws, keys, wvec, rollouts=roll)
    if kind == "pathwise":
        ratio = static["ratio"]

        def fn(raw, keys, width, wvec):
            return _pathwise(problem, raw, keys, width, wvec, ratio)

        return fn
    raise ValueError(kind)


def pathwise_objective_grad(problem, raw, keys, width, ratio=100.0, wvec=None):
    """``(g, var, info)``: the pathwise gradient of ``J = log(sum_i w_i track_i) + mean_i cost_i`` (the law smoothed
    with ``width``; no tracking-loss indicator: it has no derivative) from per-realisation Jacobian rows
    ``row_i = B w_i grad(track_i) / aggregate + grad(cost_i)`` (each realisation's share of the gradient, times ``B``),
    aggregated robustly with weights ``1 / B`` (:func:`stjax.tune.estimators.robust_rows`); ``info`` holds the
    ``objective``, the ``rows``, their norms and the ``dropped`` share."""
    wvec = problem.weight_vector() if wvec is None else wvec
    w = problem._weights(wvec)
    B = keys.shape[0]

    def rows_of(r):
        m, s = problem.rollouts(r[None], keys, smooth_width=width)
        track, cost = realisation_terms(jax.tree_util.tree_map(lambda x: x[0], m), s[0], w, with_lost=False)
        return jnp.concatenate([track, cost])

    def combine(values, jac):
        track, cost = values[:B], values[B:]
        wt = tail_weights(track, w)
        agg = jnp.sum(wt * track)
        rows = (B * wt / agg)[:, None] * jac[:B] + jac[B:]
        return rows, jnp.full((B,), 1.0 / B), {"objective": jnp.log(agg) + cost.mean() + wvec[-2], "losses": track}

    return pathwise_grad(rows_of, raw, combine, ratio=ratio)


def _pathwise(problem, raw, keys, width, wvec, ratio):
    """:func:`pathwise_objective_grad` plus the constraint penalty's gradient."""
    g, var, info = pathwise_objective_grad(problem, raw, keys, width, ratio, wvec)

    def penalty(r):
        return problem.penalty(problem.violation(problem.parameterisation.from_raw(r)), wvec[-1])

    pen, gpen = jax.value_and_grad(penalty)(raw)
    return g + gpen, var, {"objective": info["objective"] + pen, "dropped": info["dropped"]}


# -- progress ---------------------------------------------------------------------------------------------------------
def _progress(progress, total, desc, initial=0):
    from .._progress import Progress, progress_mode

    return Progress(total=total, desc=desc, mode=progress_mode(progress), initial=initial)


# -- checkpoints ------------------------------------------------------------------------------------------------------
def _fingerprint(problem, method, iterations, batch, key, opts) -> str:
    kd = np.asarray(jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key)
    d = {"problem": problem.name, "params": {k: list(v.shape) for k, v in problem.params0.items()},
         "raw0": np.asarray(opts.get("raw0") if opts.get("raw0") is not None else problem.raw0).round(12).tolist(),
         "horizon": problem.horizon, "dt": problem.dt, "objective": list(problem.objective), "method": method,
         "iterations": int(iterations), "batch": int(batch), "key": kd.tolist(),
         "options": {k: v for k, v in sorted(opts.items()) if k != "raw0"}}
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _check_resume(path: Path, fp: str):
    try:
        got = checkpoint_meta(path).get("fingerprint")
    except (OSError, ValueError, KeyError):
        raise ValueError(f"checkpoint {path}: not a stjax tuning checkpoint (unreadable); delete it to start "
                         f"over.") from None
    if got != fp:
        raise ValueError(f"checkpoint {path} was written by a different tuning run (problem, method, sizes, key or "
                         f"options differ: fingerprint {got} != {fp}); delete it or pass another checkpoint path.")


# -- tune -------------------------------------------------------------------------------------------------------------
def _check_args(problem, method, iterations, batch, key, opts):
    if not isinstance(problem, TuningProblem):
        raise ValueError(f"tune: `problem` must be a stjax.tune.TuningProblem, got {type(problem).__name__}.")
    if method not in METHODS:
        raise ValueError(f"tune: `method` = {method!r}: must be one of {', '.join(METHODS)}.")
    for name, v in (("iterations", iterations), ("batch", batch)):
        if not _POS_INT[0](v):
            raise ValueError(f"tune: `{name}` = {v!r}: must be an integer >= 1.")
    if key is None:
        raise ValueError("tune: `key` is required (a jax.random.PRNGKey): the same key gives the same result.")
    allowed = _METHOD_OPTIONS[method]
    for k, v in opts.items():
        if k not in _OPTIONS:
            raise ValueError(f"tune: unknown option {k!r}; options of {method!r}: {', '.join(allowed)}.")
        if k not in allowed:
            raise ValueError(f"tune: option {k!r} does not apply to method {method!r} (its options: "
                             f"{', '.join(allowed)}).")
        if not _OPTIONS[k][1](v):
            raise ValueError(f"tune: option `{k}` = {v!r}: must be {_OPTIONS[k][2]}.")
    out = {k: opts.get(k, _OPTIONS[k][0]) for k in allowed}
    if out.get("popsize") is None and "popsize" in allowed:
        out["popsize"] = 2 * int(out["n_pairs"]) + 1
    return out


def tune(problem: TuningProblem, *, method="zo-adam", iterations, batch, key, checkpoint=None, progress=True,
         devices=None, label=None, phase=None, **options) -> TuningResult:
    """Tune ``problem``'s parameters (module docstring). ``iterations``: optimiser steps (CMA-ES: generations;
    random search: rounds of ``popsize`` candidates); ``batch``: realisations per design and iteration;
    ``checkpoint``: a path (``.npz``) written after every iteration, continued when it exists and was written by
    the same run (else refused with one line); ``progress``: ``True``/``False`` or ``"bar"``/``"lines"``/``"none"``;
    ``devices``: the local devices to split the batch over (default all); ``options``: the method's settings
    (``learning_rate``, ``lr_final``, ``sigma``, ``n_pairs``, ``directions``, ``refresh``, ``width0``, ``width1``,
    ``drop_ratio``, ``popsize``, ``sigma0``, ``radius``, ``seed``, ``raw0``: a raw start other than ``params0``'s);
    ``label``: the progress line's name; ``phase``: the name its timings are booked under (default the method)."""
    opts = _check_args(problem, method, iterations, batch, key, options)
    t_start = time.perf_counter()
    timings = _Timings()
    devs = _devices_for(batch, devices)
    raw0 = jnp.asarray(opts["raw0"]) if opts.get("raw0") is not None else problem.raw0
    label = label or f"tune {problem.name} ({method})"
    phase = phase or method
    fp = _fingerprint(problem, method, iterations, batch, key, opts)
    ckpt = None if checkpoint is None else Path(checkpoint)
    with compile_log.phase_of(phase):
        raw, obj, hist, rollouts, resumed = _run_method(problem, method, iterations, batch, key, opts, raw0, devs,
                                                        timings, ckpt, fp, progress, label, phase)
    returned, feasible = "final", problem.feasible(raw)
    if not feasible:
        for h in reversed(hist):
            if h.get("raw") is not None and problem.feasible(h["raw"]):
                raw, returned, feasible = jnp.asarray(h["raw"]), f"iteration {h.get('iteration', '?')}", True
                break
    params = problem.params(raw)
    return TuningResult(params=params, controller=problem.build({k: jnp.asarray(v) for k, v in params.items()}),
                        objective=float(obj), history=hist, rollouts=int(rollouts),
                        wall_time_s=time.perf_counter() - t_start, timings=timings.as_dict(),
                        raw=np.asarray(raw, np.float64), method=method, feasible=bool(feasible), returned=returned,
                        resumed_from=int(resumed))


def _run_method(problem, method, iterations, batch, key, opts, raw0, devs, timings, ckpt, fp, progress, label, phase):
    if method in _GRADIENT:
        return _gradient_loop(problem, method, iterations, batch, key, opts, raw0, devs, timings, ckpt, fp, progress,
                              label, phase)
    if method == "cma-es":
        return _cma_loop(problem, iterations, batch, key, opts, raw0, devs, timings, ckpt, fp, progress, label, phase)
    return _random_once(problem, iterations, batch, key, opts, raw0, devs, timings, progress, label, phase)


def _optimizer(opts, iterations):
    lr = float(opts["learning_rate"])
    sched = optax.cosine_decay_schedule(lr, max(int(iterations), 1), float(opts["lr_final"]) / lr)
    return optax.adam(sched)


def _objective_caller(problem, n_designs, batch, devs, timings, phase):
    wv = problem.weight_vector()
    probe_keys = batch_keys(jax.random.PRNGKey(0), 0, batch)
    raws_probe = jnp.zeros((n_designs, problem.raw0.shape[0]), problem.raw0.dtype)

    def f(raws, keys):
        exe = _compiled(problem, "objective", (raws_probe, probe_keys if keys is None else keys, wv), timings, phase,
                        devs)
        t0 = time.perf_counter()
        out = jax.block_until_ready(exe(raws, keys, wv))
        timings.entry(phase)["run_s"] += time.perf_counter() - t0
        return out

    return f


def _gradient_loop(problem, method, iterations, batch, key, opts, raw0, devs, timings, ckpt, fp, progress, label,
                   phase):
    est = _GRADIENT[method]
    opt = _optimizer(opts, iterations)
    n_pairs = int(opts.get("n_pairs", 8))
    state = TuneState(raw0, opt.init(raw0), 0, 0, key)
    history = []
    if ckpt is not None and ckpt.exists():
        _check_resume(ckpt, fp)
        state, history = load_checkpoint(ckpt, state)
    resumed = state.iteration
    obj_f = _objective_caller(problem, 2 * n_pairs + 1, batch, devs, timings, phase)
    wv = problem.weight_vector()
    bar = _progress(progress, iterations, label, initial=state.iteration)
    refresh = int(opts["refresh"])
    last_obj = float("nan")
    while state.iteration < iterations:
        t0 = time.perf_counter()
        it = state.iteration
        k_dir = jax.random.fold_in(jax.random.fold_in(state.key, 2**30), it)
        keys = batch_keys(state.key, it // refresh, batch)
        log = {"iteration": it}
        rollouts = 0
        g = None
        if est in ("zo", "mix"):
            g_z, v_z, info = zeroth_order_grad(lambda r: obj_f(r, keys), state.raw, k_dir, sigma=float(opts["sigma"]),
                                               n_pairs=n_pairs, kind=opts["directions"])
            log["objective"] = float(info["f_center"])
            log.update({k: float(v) for k, v in info["aux_center"].items()})
            rollouts += (2 * n_pairs + 1) * batch
            g = g_z
        if est in ("pathwise", "mix"):
            frac = it / max(iterations - 1, 1)
            width = float(opts["width0"]) * (float(opts["width1"]) / float(opts["width0"])) ** frac
            args = (state.raw, keys, jnp.asarray(width), wv)
            exe = _compiled(problem, "pathwise", args, timings, phase, devs[:1], ratio=float(opts["drop_ratio"]))
            t1 = time.perf_counter()
            g_p, v_p, info_p = jax.block_until_ready(exe(*args))
            timings.entry(phase)["run_s"] += time.perf_counter() - t1
            log["dropped"] = float(info_p["dropped"])
            if problem.smoothable:  # a law without a smoothed form ran exact: no width to log
                log["smooth_width"] = width
            log.setdefault("objective", float(info_p["objective"]))
            rollouts += batch
            g = g_p if est == "pathwise" else mixed_grad(g_z, v_z, g_p, v_p)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        log["grad_norm"] = float(jnp.linalg.norm(g))
        log["raw"] = np.asarray(state.raw, np.float64).tolist()
        updates, opt_state = opt.update(g, state.opt_state, state.raw)
        raw = optax.apply_updates(state.raw, updates)
        state = TuneState(raw, opt_state, it + 1, state.rollouts + rollouts, state.key)
        log["rollouts"] = state.rollouts
        log.update(problem.design_log(raw))
        log["feasible"] = problem.feasible(raw)
        log["wall_s"] = time.perf_counter() - t0
        last_obj = log["objective"]
        history.append(log)
        if ckpt is not None:
            save_checkpoint(ckpt, state, history, extra={"fingerprint": fp, "method": method})
        if bar is not None:
            bar.set_postfix(obj=f"{log['objective']:.4g}", iae=f"{log.get('iae', float('nan')):.3g}",
                            lost=f"{log.get('lost', float('nan')):.2f}", ok=log["feasible"])
            bar.update(1)
    if bar is not None:
        bar.close()
    # the returned design's objective on the last batch (the compiled shape: the design repeated)
    if iterations > 0 and est in ("zo", "mix"):
        keys = batch_keys(state.key, (iterations - 1) // refresh, batch)
        f, _ = obj_f(jnp.repeat(state.raw[None], 2 * n_pairs + 1, 0), keys)
        last_obj = float(f[0])
    elif est == "pathwise":
        keys = batch_keys(state.key, (iterations - 1) // refresh, batch)
        args = (state.raw, keys, jnp.asarray(float(opts["width1"])), wv)
        exe = _compiled(problem, "pathwise", args, timings, phase, devs[:1], ratio=float(opts["drop_ratio"]))
        last_obj = float(exe(*args)[2]["objective"])
    return state.raw, last_obj, history, state.rollouts, resumed


def _cma_loop(problem, iterations, batch, key, opts, raw0, devs, timings, ckpt, fp, progress, label, phase):
    import pickle

    import cma

    pop = int(opts["popsize"])
    refresh = int(opts["refresh"])
    obj_f = _objective_caller(problem, pop, batch, devs, timings, phase)
    es = cma.CMAEvolutionStrategy(np.asarray(raw0, np.float64), float(opts["sigma0"]),
                                  {"popsize": pop, "seed": int(opts["seed"]) + 1, "verbose": -9})
    gen, used, hist = 0, 0, []
    if ckpt is not None and ckpt.exists():
        _check_resume(ckpt, fp)
        with np.load(ckpt) as d:
            saved = pickle.loads(d["cma"].tobytes())  # pycma's own state (it pickles itself)
        es, gen, used, hist = saved["es"], saved["gen"], saved["used"], saved["hist"]
    resumed = gen
    bar = _progress(progress, iterations, label, initial=gen)
    host_s = 0.0
    while gen < iterations:
        t0 = time.perf_counter()
        keys = batch_keys(key, gen // refresh, batch)
        xs = es.ask()
        th = time.perf_counter()
        f, aux = obj_f(jnp.asarray(np.stack(xs)), keys)
        f = np.asarray(f)
        t_eval = time.perf_counter() - th
        es.tell(xs, f.tolist())
        used += pop * batch
        gen += 1
        wall = time.perf_counter() - t0
        host_s += wall - t_eval
        hist.append({"generation": gen, "iteration": gen - 1, "best": float(f.min()), "median": float(np.median(f)),
                     "objective": float(f.min()), "rollouts": used, "wall_s": wall,
                     "raw": np.asarray(es.mean, np.float64).tolist()})
        if ckpt is not None:  # one file, replaced atomically
            tmp = ckpt.with_suffix(".tmp.npz")
            np.savez(tmp, meta=np.asarray(json.dumps({"fingerprint": fp, "method": "cma-es", "history": hist})),
                     cma=np.frombuffer(pickle.dumps({"es": es, "gen": gen, "used": used, "hist": hist}), np.uint8))
            tmp.replace(ckpt)
        if bar is not None:
            bar.set_postfix(best=f"{f.min():.4g}")
            bar.update(1)
    if bar is not None:
        bar.close()
    timings.entry(phase)["host_s"] = timings.entry(phase).get("host_s", 0.0) + host_s
    mean = jnp.asarray(es.mean)
    keys = batch_keys(key, max(gen - 1, 0) // refresh, batch)
    f, _ = obj_f(jnp.repeat(mean[None], pop, 0), keys)
    return mean, float(f[0]), hist, used, resumed


def _random_once(problem, iterations, batch, key, opts, raw0, devs, timings, progress, label, phase):
    """Rounds of ``popsize`` candidates, all on the same realisations (one batch of keys), each round one call of the
    objective's executable of shape ``(popsize, P)``: the one the gradient methods and CMA-ES use at that population
    (2 n_pairs + 1 in the presets), so random search compiles nothing of its own."""
    pop, radius = int(opts["popsize"]), float(opts["radius"])
    P = raw0.shape[0]
    keys = batch_keys(key, 0, batch)
    obj_f = _objective_caller(problem, pop, batch, devs, timings, phase)
    bar = _progress(progress, iterations, label)
    hist, best, best_x = [], np.inf, raw0
    for i in range(iterations):
        t0 = time.perf_counter()
        xs = raw0[None] + jax.random.uniform(jax.random.fold_in(key, i), (pop, P), raw0.dtype, -radius, radius)
        f = np.asarray(obj_f(xs, keys)[0])
        j = int(np.argmin(f))
        if f[j] < best:
            best, best_x = float(f[j]), xs[j]
        hist.append({"round": i + 1, "iteration": i, "best": best, "objective": best, "rollouts": (i + 1) * pop * batch,
                     "wall_s": time.perf_counter() - t0, "raw": np.asarray(best_x, np.float64).tolist()})
        if bar is not None:
            bar.set_postfix(best=f"{best:.4g}")
            bar.update(1)
    if bar is not None:
        bar.close()
    return best_x, best, hist, iterations * pop * batch, 0


# -- evaluate ---------------------------------------------------------------------------------------------------------
def evaluate(problem: TuningProblem, params: dict, *, n, key, horizon=None, out_dir=None, progress=False,
             timings=None, phase="heldout", return_iae=False, **simulate_options) -> dict:
    """Held-out statistics of one design: ``params`` re-simulated with the exact law on ``n`` fresh realisations of
    the problem's family (``stjax.monte_carlo``, realisation ``i`` from ``fold_in(key, i)``, the fastest engine that
    runs the law, sharded over every device), over ``horizon`` (default the problem's). Returns
    :func:`stjax.tune.report.design_metrics` (``iae_mean``, ``iae_p95``, ``lost_tracking_rate``,
    ``chattering_index``, ``peak_torque``, ``saturation_fraction``, ``n_failed``, ...) plus the problem's
    ``objective`` on this batch, ``wall_s``, ``backend`` and ``rollouts``; ``simulate_options`` override the
    problem's (e.g. ``transient_s``); ``out_dir``: keep the chunks there and reload them on a rerun;
    ``return_iae``: also ``"_iae"``, the per-realisation IAE (``inf`` where a realisation failed)."""
    from ..montecarlo import monte_carlo
    from .objective import design_objective
    from .report import design_metrics

    if not isinstance(problem, TuningProblem):
        raise ValueError(f"evaluate: `problem` must be a stjax.tune.TuningProblem, got {type(problem).__name__}.")
    if not _POS_INT[0](n):
        raise ValueError(f"evaluate: `n` = {n!r}: must be an integer >= 1.")
    if key is None:
        raise ValueError("evaluate: `key` is required (a jax.random.PRNGKey, another than the training key).")
    missing = sorted(set(problem.params0) - set(params))
    if missing:
        raise ValueError(f"evaluate: `params` lacks {missing}; expected the keys {sorted(problem.params0)}.")
    h = problem.horizon if horizon is None else float(horizon)
    if not h > 0:
        raise ValueError(f"evaluate: `horizon` = {horizon!r}: must be > 0 [s].")
    sim = {**problem.simulate_options, **simulate_options}
    tr = sim.get("transient_s")
    if tr is not None and not (0 <= float(tr) < h):
        raise ValueError(f"evaluate: `transient_s` = {tr!r} must be shorter than the horizon {h!r} s (every design "
                         f"would otherwise be reported lost).")
    ctrl = problem.build({k: jnp.asarray(v) for k, v in params.items() if k in problem.params0})
    t0 = time.perf_counter()
    with compile_log.phase_of(phase):
        mc = monte_carlo(problem.plant, ctrl, problem.task, problem.family, int(n), key, horizon=h, dt=problem.dt,
                         progress=progress, out_dir=out_dir, **sim)
    wall = time.perf_counter() - t0
    met = design_metrics(mc.metrics, mc.status)
    o = problem.objective
    track, cost = realisation_terms(mc.metrics, np.asarray(mc.status), o.weights)
    viol = float(problem.violation({k: jnp.asarray(v) for k, v in params.items()}))
    met.update(objective=float(design_objective(track, cost, o.weights)) + o.offset
               + float(problem.penalty(viol, o.constraint)),
               wall_s=wall, backend=mc.backend, rollouts=int(n), feasible=viol <= 0)
    if return_iae:
        met["_iae"] = np.where(np.asarray(mc.status) == 0, np.asarray(mc.metrics["iae_integral"]).sum(1), np.inf)
    if timings is not None:
        timings.entry(phase)["run_s"] += wall
    return met
