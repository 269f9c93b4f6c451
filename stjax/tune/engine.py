"""The tuning loop (optax init/update style), with checkpoints, and the derivative-free baselines.

::

    prob = ArmTuningProblem(plant, task, L, kind="st", horizon=3.0, batch=32, weights=ObjectiveWeights())
    state = tune_init(prob, raw0, TuneConfig(), key)
    for _ in range(n): state, log = tune_step(prob, state, cfg)

The state is a plain pytree (raw parameters, optax state, iteration, rollouts used), saved with
:func:`save_checkpoint` / :func:`load_checkpoint`, so an interrupted run resumes bit for bit (the batch of
iteration ``i`` is drawn from ``fold_in(key, i // refresh)``; nothing depends on the wall clock). The gradient
estimator is ``"zo"`` (antithetic smoothing on the fast forward engine with the exact law), ``"pathwise"``
(``jacfwd`` of the smoothed law with robust aggregation) or ``"mix"`` (their inverse-variance combination); the
smoothing width of the pathwise estimator anneals geometrically from ``width0`` to ``width1``.

Why the training batch is kept for ``refresh`` iterations (common random numbers across iterations, not only
across the perturbed designs of one iteration): with a fresh batch every iteration the change of the objective
from one batch to the next (measured: a 30-iteration run whose objective moved by the batch noise alone and whose
slopes moved by < 1.5) swamps the change that one step makes; on a fixed batch consecutive iterates are compared
on the same realisations, and refreshing every ``refresh`` iterations keeps the design from fitting one batch. The
derivative-free baselines use the same schedule of batches.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .estimators import mixed_grad, pathwise_grad, zeroth_order_grad
from .objective import ObjectiveWeights, arm_rollouts, objective_from_metrics, realisation_terms, tail_weights
from .params import arm_st_from_raw

__all__ = ["ArmTuningProblem", "TuneConfig", "TuneState", "tune_init", "tune_step", "train", "save_checkpoint",
           "load_checkpoint", "cma_es_search", "random_search", "run_baselines", "config_baselines"]


class TuneConfig(NamedTuple):
    estimator: str = "zo"  # "zo", "pathwise" or "mix"
    iterations: int = 60
    learning_rate: float = 0.1  # Adam's step in raw (log-space) coordinates: 0.1 = a 10 % change of a gain
    lr_final: float = 0.01
    sigma: float = 0.1  # zeroth-order smoothing radius in raw coordinates
    n_pairs: int = 8
    directions: str = "gaussian"  # zeroth-order perturbation directions: "gaussian" or "orthogonal"
    refresh: int = 10  # iterations on one training batch
    width0: float = 0.05  # pathwise smoothing width (annealed)
    width1: float = 0.005
    drop_ratio: float = 100.0


class ArmTuningProblem(NamedTuple):
    """The arm's tuning problem. The loop (:func:`tune_step`, :func:`train`) and the baselines use a problem only
    through ``batch``, :meth:`objective`, :meth:`design_log` and :meth:`certified`; another plant's problem with
    these members (``stjax.tune.exo.ExoTuningProblem``) runs in the same loop."""

    plant: object
    task: object
    L: object  # per-joint L the parameterisation certifies
    kind: str = "st"  # "st" or "cst"
    horizon: float = 3.0
    batch: int = 32
    dt: float = 1e-3
    weights: ObjectiveWeights = ObjectiveWeights()
    backend: str = "auto"  # forward rollouts: "auto" (CPU fast path), "pallas" (the GPU kernel), ...

    def objective(self, raws, keys, aux=False):
        """``(m,)`` objective values of the raw designs ``(m, P)`` on the realisations ``keys`` (compiled once per
        problem; with ``aux`` also the batch means of :func:`objective_batch`)."""
        return _objective_jit(self, raws, keys, aux=aux)

    def design_log(self, raw) -> dict:
        d = arm_st_from_raw(raw, self.L)
        return {"surface_slope": np.asarray(d["surface_slope"]).tolist(),
                "k2_over_L": (np.asarray(d["k2"]) / np.asarray(self.L)).tolist()}

    def certified(self, raw) -> bool:
        """Seeber-Horn's ``k2 > L`` per joint (true by construction; the progress bar shows it)."""
        return bool(np.all(np.asarray(arm_st_from_raw(raw, self.L)["k2"]) > np.asarray(self.L)))


class TuneState(NamedTuple):
    raw: jnp.ndarray
    opt_state: object
    iteration: int
    rollouts: int
    key: jnp.ndarray


def _optimizer(cfg: TuneConfig):
    sched = optax.cosine_decay_schedule(cfg.learning_rate, max(cfg.iterations, 1), cfg.lr_final / cfg.learning_rate)
    return optax.adam(sched)


def design_batch(prob: ArmTuningProblem, raws):
    return jax.vmap(lambda r: arm_st_from_raw(r, prob.L))(raws)


def objective_batch(prob: ArmTuningProblem, raws, keys, *, horizon=None, smooth_width=None, with_lost=True,
                    aux=False):
    """``(m,)`` objective values of ``m`` raw designs on the realisations ``keys`` (exact law by default); with
    ``aux`` also ``{"saturation", "lost", "iae", "chattering"}`` per design (batch means: commanded-torque saturation
    fraction summed over joints, tracking-loss share, IAE, chattering index)."""
    m, s = arm_rollouts(prob.plant, prob.task, design_batch(prob, raws), keys, kind=prob.kind,
                        horizon=prob.horizon if horizon is None else horizon, dt=prob.dt,
                        smooth_width=smooth_width, backend=prob.backend if smooth_width is None else "auto")
    return objective_from_metrics(m, s, prob.weights, with_lost=with_lost, aux=aux)


def batch_keys(key, index, size):
    """The training realisations of batch ``index`` (iteration ``i`` uses batch ``i // refresh``)."""
    return jax.random.split(jax.random.fold_in(key, index), size)


def tune_init(prob, raw0, cfg: TuneConfig, key) -> TuneState:
    raw0 = jnp.asarray(raw0)
    return TuneState(raw0, _optimizer(cfg).init(raw0), 0, 0, key)


def tune_step(prob: ArmTuningProblem, state: TuneState, cfg: TuneConfig):
    """One iteration; returns ``(state, log)`` (log: objective at the current design on this batch, gradient norm,
    dropped share, rollouts used so far)."""
    it = state.iteration
    k_dir = jax.random.fold_in(jax.random.fold_in(state.key, 2**30), it)
    keys = batch_keys(state.key, it // max(cfg.refresh, 1), prob.batch)
    log = {"iteration": it}
    rollouts = 0
    if cfg.estimator in ("zo", "mix"):
        f = lambda r: prob.objective(r, keys, aux=True)  # noqa: E731
        g_z, v_z, info = zeroth_order_grad(f, state.raw, k_dir, sigma=cfg.sigma, n_pairs=cfg.n_pairs,
                                           kind=cfg.directions)
        log["objective"] = float(info["f_center"])
        log.update({k: float(v) for k, v in info["aux_center"].items()})
        rollouts += (2 * cfg.n_pairs + 1) * prob.batch
        g = g_z
    if cfg.estimator in ("pathwise", "mix"):
        if not isinstance(prob, ArmTuningProblem):
            raise ValueError(f"TuneConfig.estimator {cfg.estimator!r} is implemented for the arm only; use 'zo' "
                             f"for {type(prob).__name__}.")
        frac = it / max(cfg.iterations - 1, 1)
        width = cfg.width0 * (cfg.width1 / cfg.width0) ** frac
        g_p, v_p, info_p = _pathwise_jit(prob, state.raw, keys, jnp.asarray(width), cfg.drop_ratio)
        log["dropped"] = float(info_p["dropped"])
        log["smooth_width"] = width
        log.setdefault("objective", float(info_p["objective"]))
        rollouts += prob.batch  # one rollout per realisation, carrying the tangents
        g = g_p if cfg.estimator == "pathwise" else mixed_grad(g_z, v_z, g_p, v_p)
    if cfg.estimator not in ("zo", "pathwise", "mix"):
        raise ValueError(f"TuneConfig.estimator must be 'zo', 'pathwise' or 'mix', got {cfg.estimator!r}.")
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    log["grad_norm"] = float(jnp.linalg.norm(g))
    updates, opt_state = _optimizer(cfg).update(g, state.opt_state, state.raw)
    raw = optax.apply_updates(state.raw, updates)
    new = TuneState(raw, opt_state, it + 1, state.rollouts + rollouts, state.key)
    log["rollouts"] = new.rollouts
    log.update(prob.design_log(raw))
    return new, log


def train(prob, raw0, cfg: TuneConfig, key, ckpt, resume=True, progress=True, label="tune"):
    """:func:`tune_step` until ``cfg.iterations``, a checkpoint at ``ckpt`` after every iteration; with ``resume``
    an existing checkpoint is continued (bit for bit). Returns ``(state, history)`` (one log per iteration, with its
    wall time)."""
    state = tune_init(prob, raw0, cfg, key)
    history = []
    if resume and Path(ckpt).exists():
        state, history = load_checkpoint(ckpt, state)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.iterations, initial=state.iteration, desc=label)
    while state.iteration < cfg.iterations:
        t0 = time.perf_counter()
        state, log = tune_step(prob, state, cfg)
        log["wall_s"] = time.perf_counter() - t0
        history.append(log)
        save_checkpoint(ckpt, state, history)
        if bar is not None:
            bar.set_postfix(obj=f"{log['objective']:.4g}", iae=f"{log.get('iae', float('nan')):.3g}",
                            chat=f"{log.get('chattering', float('nan')):.4g}",
                            viol=f"{log.get('saturation', float('nan')):.3g}",
                            lost=f"{log.get('lost', float('nan')):.2f}", cert=prob.certified(state.raw))
            bar.update(1)
    if bar is not None:
        bar.close()
    return state, history


def _term_rows(prob, raw, keys, width):
    """``(track, cost)`` per realisation of one raw design on the smoothed law (no tracking-loss indicator)."""
    m, s = arm_rollouts(prob.plant, prob.task, design_batch(prob, raw[None]), keys, kind=prob.kind,
                        horizon=prob.horizon, dt=prob.dt, smooth_width=width)
    track, cost = realisation_terms(jax.tree_util.tree_map(lambda x: x[0], m), s[0], prob.weights, with_lost=False)
    return jnp.concatenate([track, cost])


def pathwise_objective_grad(prob, raw, keys, width, ratio):
    """The pathwise gradient of ``J = log(sum_i w_i track_i) + mean_i cost_i`` from per-realisation Jacobian rows
    ``row_i = B w_i grad(track_i) / aggregate + grad(cost_i)`` (each realisation's share of the gradient, times
    ``B``), aggregated robustly with weights ``1 / B`` (:func:`stjax.tune.estimators.robust_rows`)."""
    B = keys.shape[0]

    def rows_of(r):
        return _term_rows(prob, r, keys, width)

    def combine(values, jac):
        track, cost = values[:B], values[B:]
        wt = tail_weights(track, prob.weights)
        agg = jnp.sum(wt * track)
        rows = (B * wt / agg)[:, None] * jac[:B] + jac[B:]
        return rows, jnp.full((B,), 1.0 / B), {"objective": jnp.log(agg) + cost.mean(), "losses": track}

    return pathwise_grad(rows_of, raw, combine, ratio=ratio)


# Compiled objectives per problem. The problem (plant, task, L) is closed over, not traced: the batch engines fold
# the arm's exact zeros and ones from its concrete values (docs/performance.md: 1.5-2x on the CPU fast path), which
# a traced plant would hide. Keyed by the problem's fields (the plant and task by identity: the run keeps one of
# each), so that the tuner and both baselines, and every run in one process, share one executable per shape.
_JITTED: dict = {}


def _problem_key(prob):
    w = prob.weights
    return (id(prob.plant), id(prob.task), tuple(np.asarray(prob.L, np.float64).tolist()), prob.kind,
            float(prob.horizon), int(prob.batch), float(prob.dt), float(w.cvar_alpha), prob.backend)


_TRACED_WEIGHTS = ("chattering", "saturation", "lost", "cvar", "clip_iae")


def _jitted(prob, name):
    """``fn(args..., wvec)``: the objective (or pathwise gradient) of ``prob`` with the weights traced (one
    executable for every chattering weight of a Pareto front), ``wvec`` from :func:`_wvec`."""
    k = (name,) + _problem_key(prob)
    if k not in _JITTED:
        alpha = prob.weights.cvar_alpha

        def with_w(wvec):
            return prob._replace(weights=ObjectiveWeights(**dict(zip(_TRACED_WEIGHTS, wvec)), cvar_alpha=alpha))

        if name == "objective":
            fn = jax.jit(lambda raws, keys, wv: objective_batch(with_w(wv), raws, keys))
        elif name == "objective_aux":
            fn = jax.jit(lambda raws, keys, wv: objective_batch(with_w(wv), raws, keys, aux=True))
        else:
            fn = jax.jit(lambda raw, keys, width, ratio, wv: pathwise_objective_grad(with_w(wv), raw, keys, width,
                                                                                   ratio), static_argnums=3)
        _JITTED[k] = (prob, fn)  # the problem is kept alive with its function (the key holds ids)
    return _JITTED[k][1]


def _wvec(prob):
    return jnp.asarray([getattr(prob.weights, n) for n in _TRACED_WEIGHTS])


def _objective_jit(prob, raws, keys, aux=False):
    return _jitted(prob, "objective_aux" if aux else "objective")(raws, keys, _wvec(prob))


def _pathwise_jit(prob, raw, keys, width, ratio):
    return _jitted(prob, "pathwise")(raw, keys, width, float(ratio), _wvec(prob))


def save_checkpoint(path, state: TuneState, history: list, extra: dict | None = None):
    leaves, _ = jax.tree_util.tree_flatten(state.opt_state)
    path = Path(path)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, raw=np.asarray(state.raw), key=np.asarray(jax.random.key_data(state.key))
             if jnp.issubdtype(state.key.dtype, jax.dtypes.prng_key) else np.asarray(state.key),
             iteration=state.iteration, rollouts=state.rollouts,
             **{f"opt_{i}": np.asarray(x) for i, x in enumerate(leaves)})
    tmp.replace(path)
    path.with_suffix(".json").write_text(json.dumps({"history": history, **(extra or {})}, indent=1))


def load_checkpoint(path, template: TuneState):
    d = np.load(path)
    _, treedef = jax.tree_util.tree_flatten(template.opt_state)
    n = len(jax.tree_util.tree_leaves(template.opt_state))
    opt = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(d[f"opt_{i}"]) for i in range(n)])
    state = TuneState(jnp.asarray(d["raw"]), opt, int(d["iteration"]), int(d["rollouts"]), jnp.asarray(d["key"]))
    history = json.loads(Path(path).with_suffix(".json").read_text())["history"]
    return state, history


def cma_es_search(prob, raw0, *, budget_rollouts, sigma0=0.3, popsize=16, seed=0, key, refresh=10):
    """pycma's CMA-ES (Hansen) on the same objective, batch and horizon, until ``budget_rollouts`` rollouts
    (``popsize x batch`` per generation; batch ``g // refresh`` at generation ``g``, the tuner's schedule).
    Returns ``(best_raw, history)``; the returned design is CMA-ES's mean (its estimate of the optimum under
    noise)."""
    import cma

    es = cma.CMAEvolutionStrategy(np.asarray(raw0, np.float64), sigma0,
                                  {"popsize": popsize, "seed": seed + 1, "verbose": -9})
    used, gen, hist = 0, 0, []
    while used + popsize * prob.batch <= budget_rollouts:
        keys = batch_keys(key, gen // max(refresh, 1), prob.batch)
        xs = es.ask()
        f = np.asarray(prob.objective(jnp.asarray(np.stack(xs)), keys))
        es.tell(xs, f.tolist())
        used += popsize * prob.batch
        gen += 1
        hist.append({"generation": gen, "best": float(f.min()), "median": float(np.median(f)), "rollouts": used})
    return jnp.asarray(es.mean), hist


def random_search(prob, raw0, *, budget_rollouts, radius=1.5, per_call=16, key):
    """Uniform random search in a box of half-width ``radius`` (raw log-space coordinates: a factor up to
    ``e^radius`` on each gain's excess and slope) around ``raw0``, each candidate on the same fixed batch; the best of
    ``budget_rollouts / batch`` candidates. Returns ``(best_raw, history)``."""
    keys = batch_keys(key, 0, prob.batch)
    f = lambda r: prob.objective(r, keys)  # noqa: E731
    n_cand = budget_rollouts // prob.batch
    best, best_f, used, hist, i = jnp.asarray(raw0), np.inf, 0, [], 0
    while used + per_call * prob.batch <= budget_rollouts and i * per_call < n_cand:
        u = jax.random.uniform(jax.random.fold_in(key, i), (per_call, raw0.shape[0]), minval=-radius, maxval=radius)
        xs = jnp.asarray(raw0) + u
        fx = np.asarray(f(xs))
        j = int(np.argmin(fx))
        if fx[j] < best_f:
            best, best_f = xs[j], float(fx[j])
        used += per_call * prob.batch
        i += 1
        hist.append({"round": i, "best": best_f, "rollouts": used})
    return best, hist


def run_baselines(prob, raw0, cfg: TuneConfig, *, budget, cma_sigma0, rs_radius, seed, key, extra_cma_factor=0.0,
                  tuner_rollouts=0):
    """``{name: (raw, history, wall_s)}``: CMA-ES (key ``fold_in(key, 7)``) and random search (``fold_in(key, 8)``)
    on ``prob``'s objective with ``budget`` rollouts each, ``2 n_pairs + 1`` candidates per call (the tuner's
    designs per iteration: one compiled objective serves all three methods); with ``extra_cma_factor > 0`` CMA-ES
    also with that many times ``tuner_rollouts`` (``"cma_es_x{factor}"``)."""
    pop = 2 * cfg.n_pairs + 1
    out = {}
    t0 = time.perf_counter()
    raw, hist = cma_es_search(prob, raw0, budget_rollouts=budget, popsize=pop, sigma0=float(cma_sigma0),
                              seed=int(seed), key=jax.random.fold_in(key, 7), refresh=cfg.refresh)
    out["cma_es"] = (raw, hist, time.perf_counter() - t0)
    t0 = time.perf_counter()
    raw, hist = random_search(prob, raw0, budget_rollouts=budget, radius=float(rs_radius), per_call=pop,
                              key=jax.random.fold_in(key, 8))
    out["random_search"] = (raw, hist, time.perf_counter() - t0)
    x = float(extra_cma_factor)
    if x > 0:  # "a third of CMA-ES's rollouts": x = 3
        t0 = time.perf_counter()
        raw, hist = cma_es_search(prob, raw0, budget_rollouts=int(round(tuner_rollouts * x)), popsize=pop,
                                  sigma0=float(cma_sigma0), seed=int(seed), key=jax.random.fold_in(key, 7),
                                  refresh=cfg.refresh)
        out[f"cma_es_x{x:g}"] = (raw, hist, time.perf_counter() - t0)
    return out


def config_baselines(prob, raw0, tcfg: TuneConfig, cfg: dict, key, budget: int):
    """``(baselines, baseline_budget)``: :func:`run_baselines` with a run configuration's keys (``baselines``,
    ``baseline_budget_factor`` x the tuner's ``budget`` rollouts, ``cma_sigma0``, ``rs_radius``, ``seed``,
    ``extra_cma_factor``); ``{}`` for the baselines if ``cfg["baselines"]`` is false."""
    budget_b = int(round(budget * float(cfg["baseline_budget_factor"])))
    if not cfg["baselines"]:
        return {}, budget_b
    return run_baselines(prob, raw0, tcfg, budget=budget_b, cma_sigma0=cfg["cma_sigma0"], rs_radius=cfg["rs_radius"],
                         seed=cfg["seed"], key=key, extra_cma_factor=cfg.get("extra_cma_factor", 0.0),
                         tuner_rollouts=budget), budget_b
