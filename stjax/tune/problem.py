"""The tuning library's problem: any plant, task, disturbance family and controller, with named parameters.

::

    import stjax, stjax.tune as st

    arm = stjax.anthropomorphic_arm()
    L = jnp.asarray(stjax.family_rate_bound(arm, stjax.arm_paper_task(arm))["worst"])  # per joint
    prob = st.TuningProblem(
        stjax.ManipulatorPlant(arm, tau_max=jnp.full(4, 2.5)), stjax.arm_paper_task(arm),
        family=lambda k: stjax.random_phase_disturbance(k, 4),
        controller=lambda p: stjax.arm_super_twisting(arm, k1=p["k1"], k2=p["k2"], slope=p["slope"]),
        params0={"k1": jnp.full(4, 63.0), "k2": jnp.full(4, 1980.0), "slope": jnp.full(4, 2.9)},
        horizon=2.0, dt=1e-3, bounds={"slope": (0.5, 100.0)},
        constraint=lambda p: jnp.concatenate([L - p["k2"], jnp.sqrt(p["k2"] + L) - p["k1"]]))  # Seeber-Horn: <= 0
    res = st.tune(prob, method="zo-adam", iterations=30, batch=16, key=jax.random.PRNGKey(0))
    st.evaluate(prob, res.params, n=256, key=jax.random.PRNGKey(1), horizon=19.0)

(The paper's gains start outside the constraint on joints 3 and 4, where k2 < L: the penalty below pushes the search
into the region; the preset ``st.preset("arm-st")`` parameterises the region instead, so it never leaves it.)

How the parameters are searched (the *parameterisation*, :class:`BoxParameterisation` unless a problem brings its
own, as the presets do with their certified regions): every parameter entry gets one unconstrained raw coordinate,

* bounded ``(lo, hi)`` with ``lo > 0``: ``x = lo (hi / lo)^sigmoid(r)`` (log scale inside the box);
* bounded with ``lo <= 0``: ``x = lo + (hi - lo) sigmoid(r)``;
* unbounded and ``params0 > 0`` (every entry of that parameter): ``x = exp(r)`` (positive, log scale: a unit step is
  a factor ``e``);
* otherwise: ``x = x0 + s r`` with ``s = max(|x0|, 1)``.

So an optimiser step of size 0.1 in raw coordinates is about a 10 % change of a positive gain, whatever its units.

The constraint ``constraint(params) -> array`` (feasible where every entry is ``<= 0``) enters every method the same
way: a design with violation ``v = sum(max(c, 0)) > 0`` pays ``Objective.constraint * (1 + v)`` on top of its
objective (a step out of the feasible set costs more than any change of the log-IAE term across a decade); the
tuner returns the last feasible iterate when the final one is not (``TuningResult.feasible`` says which).
"""

from __future__ import annotations

import inspect
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..montecarlo import resolve_backend
from .objective import ObjectiveWeights, crn_rollouts, objective_from_metrics

__all__ = ["Objective", "TuningProblem", "BoxParameterisation", "Parameterisation"]


class Objective(NamedTuple):
    """The tuning objective's weights (``stjax.tune.objective`` has the formula and why it takes the logarithm):

        J = log( mean_iae * mean(track) + cvar_iae * CVaR_alpha(track) ) + mean(chattering * chat + saturation * sat)
            + constraint * (1 + violation) where a design violates the problem's constraint,

    ``track = min(IAE, clip_iae) + lost * [lost tracking]`` per realisation (IAE summed over joints [rad s]),
    ``chat`` the chattering index [N m/s], ``sat`` the commanded-torque saturation fraction. A failed realisation
    (non-finite state, state bound) has ``track = clip_iae + lost`` and costs ``constraint`` in place of
    ``chattering * chat + saturation * sat``."""

    mean_iae: float = 0.5
    cvar_iae: float = 0.5
    cvar_alpha: float = 0.9
    chattering: float = 0.01  # per N m/s, against the log of the tracking aggregate
    saturation: float = 1.0
    lost: float = 1.0
    clip_iae: float = 10.0
    constraint: float = 10.0

    def check(self) -> "Objective":
        for name in ("mean_iae", "cvar_iae", "chattering", "saturation", "lost", "constraint"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"Objective: `{name}` = {v!r}: must be a finite number >= 0.")
        if self.mean_iae + self.cvar_iae <= 0:
            raise ValueError("Objective: `mean_iae` + `cvar_iae` must be > 0 (the tracking term is their sum).")
        if not (0 < self.cvar_alpha < 1):
            raise ValueError(f"Objective: `cvar_alpha` = {self.cvar_alpha!r}: must lie in (0, 1).")
        if not (self.clip_iae > 0):
            raise ValueError(f"Objective: `clip_iae` = {self.clip_iae!r}: must be > 0.")
        return self

    @property
    def weights(self) -> ObjectiveWeights:
        s = self.mean_iae + self.cvar_iae
        return ObjectiveWeights(self.chattering, self.saturation, self.lost, self.cvar_iae / s, self.cvar_alpha,
                                self.clip_iae, self.constraint)

    @property
    def offset(self) -> float:
        """``log(mean_iae + cvar_iae)``: the formula's constant beside the normalised aggregate."""
        return math.log(self.mean_iae + self.cvar_iae)

    @classmethod
    def from_weights(cls, w: ObjectiveWeights, constraint: float | None = None) -> "Objective":
        """The objective of ``w`` (``constraint``: ``w.fail`` unless given)."""
        return cls(1.0 - w.cvar, w.cvar, w.cvar_alpha, w.chattering, w.saturation, w.lost, w.clip_iae,
                   w.fail if constraint is None else constraint)


class Parameterisation:
    """What the tuner needs of a parameterisation: ``names``, ``to_raw(params) -> (P,)`` (NumPy, float64; raises
    ``ValueError`` where no raw vector maps) and ``from_raw(raw) -> params`` (jit/vmap/grad-able)."""

    names: tuple = ()

    def to_raw(self, params: dict):  # pragma: no cover - protocol
        raise NotImplementedError

    def from_raw(self, raw) -> dict:  # pragma: no cover - protocol
        raise NotImplementedError

    def describe(self) -> dict:
        return {"kind": type(self).__name__}


class FunctionParameterisation(Parameterisation):
    """A parameterisation from two functions (the presets' certified regions)."""

    def __init__(self, names, from_raw: Callable, to_raw: Callable, words: str = ""):
        self.names, self._from, self._to, self.words = tuple(names), from_raw, to_raw, words

    def from_raw(self, raw):
        return self._from(raw)

    def to_raw(self, params):
        return np.asarray(self._to(params), np.float64)

    def describe(self):
        return {"kind": "certified region", "in_words": self.words}


class BoxParameterisation(Parameterisation):
    """Per-entry transforms from ``params0`` and ``bounds`` (module docstring)."""

    def __init__(self, params0: dict, bounds: dict | None = None):
        bounds = dict(bounds or {})
        self.names = tuple(params0)
        self.shapes = {k: np.shape(v) for k, v in params0.items()}
        self.sizes = {k: int(np.prod(s, dtype=int)) for k, s in self.shapes.items()}
        self.kind, self.lo, self.hi, self.x0, self.scale = {}, {}, {}, {}, {}
        for k, v in params0.items():
            x0 = np.asarray(v, np.float64).reshape(-1)
            self.x0[k] = x0
            if k in bounds:
                lo, hi = (np.broadcast_to(np.asarray(b, np.float64), self.shapes[k]).reshape(-1) for b in bounds[k])
                self.lo[k], self.hi[k] = lo, hi
                self.kind[k] = "log-box" if np.all(lo > 0) else "box"
            elif np.all(x0 > 0):
                self.kind[k] = "log"
            else:
                self.kind[k] = "linear"
                self.scale[k] = np.maximum(np.abs(x0), 1.0)

    @property
    def dim(self) -> int:
        return sum(self.sizes.values())

    def from_raw(self, raw):
        out, i = {}, 0
        for k in self.names:
            r = raw[i:i + self.sizes[k]]
            i += self.sizes[k]
            kind = self.kind[k]
            if kind == "log-box":
                lo, hi = self.lo[k], self.hi[k]
                x = lo * (hi / lo) ** jax.nn.sigmoid(r)
            elif kind == "box":
                x = self.lo[k] + (self.hi[k] - self.lo[k]) * jax.nn.sigmoid(r)
            elif kind == "log":
                x = jnp.exp(jnp.clip(r, -60.0, 60.0))
            else:
                x = self.x0[k] + self.scale[k] * r
            out[k] = jnp.reshape(x, self.shapes[k])
        return out

    def to_raw(self, params):
        parts = []
        for k in self.names:
            x = np.broadcast_to(np.asarray(params[k], np.float64), self.shapes[k]).reshape(-1)
            kind = self.kind[k]
            if kind in ("log-box", "box"):
                lo, hi = self.lo[k], self.hi[k]
                if np.any(x <= lo) or np.any(x >= hi):
                    raise ValueError(f"`{k}` = {np.round(x, 6).tolist()} is not strictly inside its bounds "
                                     f"({lo.tolist()}, {hi.tolist()}).")
                u = np.log(x / lo) / np.log(hi / lo) if kind == "log-box" else (x - lo) / (hi - lo)
                parts.append(np.log(u) - np.log1p(-u))
            elif kind == "log":
                if np.any(x <= 0):
                    raise ValueError(f"`{k}` = {x.tolist()}: must be > 0 (it is tuned in log space: its initial "
                                     f"value was positive and it has no bounds).")
                parts.append(np.log(x))
            else:
                parts.append((x - self.x0[k]) / self.scale[k])
        return np.concatenate(parts) if parts else np.zeros(0)

    def describe(self):
        return {"kind": "box", "transforms": dict(self.kind),
                "bounds": {k: [self.lo[k].tolist(), self.hi[k].tolist()] for k in self.lo}}


def _finite_array(name, v):
    try:
        a = np.asarray(v, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"TuningProblem: params0[{name!r}] = {v!r}: must be a number or an array of numbers.") from None
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise ValueError(f"TuningProblem: params0[{name!r}] = {a.tolist()}: must be non-empty and finite.")
    return a


def _accepts(fn, name) -> bool:
    try:
        return name in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


class TuningProblem:
    """A tuning problem: ``controller(params) -> controller`` of a params dict, tuned on ``family(key) ->
    disturbance`` realisations of the closed loop ``plant`` / ``task`` over ``horizon`` at step ``dt``.

    Args:
        plant, task: as for :func:`stjax.simulate`.
        family: ``key -> disturbance`` (one realisation of the training family).
        controller: ``params -> controller``; if it also takes a keyword ``smooth_width``, the pathwise and mixed
            estimators differentiate the law smoothed with that width (annealed), else the exact law.
        params0: ``{name: array}``, the start (and the shapes) of the tuned parameters, in their own units.
        horizon, dt: training rollouts' length and step [s]; ``dt`` must divide ``horizon``.
        bounds: ``{name: (lo, hi)}`` in the parameters' units, scalars or per entry; ``params0`` strictly inside.
        constraint: ``params -> array``, feasible where every entry is ``<= 0`` (e.g. minus certificate margins).
        objective: an :class:`Objective` (default ``Objective()``).
        parameterisation: a :class:`Parameterisation` (default: :class:`BoxParameterisation` from ``params0`` and
            ``bounds``); the presets pass their certified regions.
        name: a label for reports and checkpoints.
        simulate_options: further keywords of :func:`stjax.simulate_batch` (``Ts``, ``x0``, ``transient_s``,
            ``integrator``, ``controller_mode``, ``backend``, ...).
    """

    def __init__(self, plant, task, family: Callable, controller: Callable, params0: dict, *, horizon, dt,
                 bounds=None, constraint=None, objective=None, parameterisation=None, name="custom", info=None,
                 **simulate_options):
        if not callable(family):
            raise ValueError(f"TuningProblem: `family` must be a function key -> disturbance, got {type(family).__name__}.")
        if not callable(controller):
            raise ValueError(f"TuningProblem: `controller` must be a function params -> controller, got "
                             f"{type(controller).__name__}.")
        if not isinstance(params0, dict) or not params0:
            raise ValueError("TuningProblem: `params0` must be a non-empty dict {name: array} of the tuned parameters.")
        p0 = {str(k): _finite_array(k, v) for k, v in params0.items()}
        for nm, v in (("horizon", horizon), ("dt", dt)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"TuningProblem: `{nm}` = {v!r}: must be a number > 0 [s].")
        n_steps = horizon / dt
        if abs(n_steps - round(n_steps)) > 1e-6 * max(1.0, n_steps):
            raise ValueError(f"TuningProblem: `dt` = {dt!r} must divide `horizon` = {horizon!r} (horizon / dt = "
                             f"{n_steps:.6g}).")
        tr = simulate_options.get("transient_s")
        if tr is not None and not (0 <= float(tr) < float(horizon)):
            raise ValueError(f"TuningProblem: `transient_s` = {tr!r} must lie in [0, horizon = {horizon!r}) (the "
                             f"after-transient metrics and the tracking-loss flag start there).")
        bounds = dict(bounds or {})
        for k, b in bounds.items():
            if k not in p0:
                raise ValueError(f"TuningProblem: bounds[{k!r}] names no parameter; parameters: {sorted(p0)}.")
            try:
                lo, hi = (np.broadcast_to(np.asarray(x, np.float64), p0[k].shape) for x in b)
            except (TypeError, ValueError):
                raise ValueError(f"TuningProblem: bounds[{k!r}] = {b!r}: must be a pair (lo, hi) of numbers or "
                                 f"arrays of params0[{k!r}]'s shape {p0[k].shape}.") from None
            if not np.all(lo < hi):
                raise ValueError(f"TuningProblem: bounds[{k!r}] = ({lo.tolist()}, {hi.tolist()}): need lo < hi.")
            if np.any(p0[k] <= lo) or np.any(p0[k] >= hi):
                raise ValueError(f"TuningProblem: params0[{k!r}] = {p0[k].tolist()} is not strictly inside "
                                 f"bounds[{k!r}] = ({lo.tolist()}, {hi.tolist()}).")
        if constraint is not None and not callable(constraint):
            raise ValueError("TuningProblem: `constraint` must be a function params -> array (feasible where <= 0).")
        objective = Objective() if objective is None else objective
        if isinstance(objective, ObjectiveWeights):
            objective = Objective.from_weights(objective)
        if not isinstance(objective, Objective):
            raise ValueError(f"TuningProblem: `objective` must be a stjax.tune.Objective, got {type(objective).__name__}.")
        self.objective = objective.check()
        self.plant, self.task, self.family, self.controller = plant, task, family, controller
        self.params0 = p0
        self.horizon, self.dt = float(horizon), float(dt)
        self.bounds, self.constraint = bounds, constraint
        self.parameterisation = parameterisation or BoxParameterisation(p0, bounds)
        self.name = str(name)
        self.info = dict(info or {})
        self.simulate_options = dict(simulate_options)
        self.smoothable = _accepts(controller, "smooth_width")
        try:
            self.raw0 = jnp.asarray(self.parameterisation.to_raw(p0))
        except ValueError as e:
            raise ValueError(f"TuningProblem: params0: {e}") from None
        self._cache: dict = {}

    def __repr__(self):
        return (f"TuningProblem({self.name!r}, params={ {k: v.shape for k, v in self.params0.items()} }, "
                f"horizon={self.horizon:g}, dt={self.dt:g})")

    def replace(self, *, horizon=None, objective=None, **simulate_options) -> "TuningProblem":
        """A copy with another training ``horizon``, ``objective`` or simulate options. A copy that changes only the
        objective's weights (not ``cvar_alpha``, which sets the tail's size) shares the compiled functions: the
        weights are arguments of them (one executable for every point of a Pareto front)."""
        import copy

        new = copy.copy(self)
        new.info = dict(self.info)
        same = horizon is None and not simulate_options
        if horizon is not None:
            new.horizon = float(horizon)
        if objective is not None:
            new.objective = objective.check()
            same = same and objective.cvar_alpha == self.objective.cvar_alpha
        new.simulate_options = {**self.simulate_options, **simulate_options}
        if not same:
            new._cache = {}
            new.info.pop("cache_key", None)
        return new

    # -- designs ---------------------------------------------------------------------------------------------------
    def params(self, raw) -> dict:
        """The parameters (NumPy, float64) of a raw vector."""
        return {k: np.asarray(v, np.float64) for k, v in self.parameterisation.from_raw(jnp.asarray(raw)).items()}

    def to_raw(self, params: dict):
        """The raw vector of ``params`` (raises ``ValueError`` naming the parameter where none maps)."""
        return jnp.asarray(self.parameterisation.to_raw(params))

    def build(self, params: dict, smooth_width=None):
        """The controller of one params dict (with the smoothing width where the controller takes it)."""
        if smooth_width is not None and self.smoothable:
            return self.controller(params, smooth_width=smooth_width)
        return self.controller(params)

    def violation(self, params) -> jnp.ndarray:
        """``sum(max(constraint(params), 0))`` (0 without a constraint)."""
        if self.constraint is None:
            return jnp.zeros((), jnp.result_type(float))
        c = jnp.asarray(self.constraint(params))
        return jnp.sum(jnp.maximum(c, 0.0))

    @staticmethod
    def penalty(violation, weight):
        """The constraint's cost on the objective: ``weight * (1 + violation)`` where ``violation > 0``, else 0."""
        return jnp.where(violation > 0, weight * (1.0 + violation), 0.0)

    def feasible(self, raw) -> bool:
        return bool(self.violation(self.parameterisation.from_raw(jnp.asarray(raw))) <= 0)

    # -- rollouts and objective (traced) ---------------------------------------------------------------------------
    def tangent_backend(self, smooth_width=None) -> str:
        """The engine of the rollouts the pathwise and mixed estimators differentiate (``smooth_width``: the law's
        smoothing width, ``None`` for the exact law): the fastest engine that carries forward-mode tangents on this
        back end and runs the law. On a GPU (or where the problem names ``backend="pallas"``) the whole-loop kernel,
        whose ``custom_jvp`` runs a tangent kernel, where it applies; else the CPU fast path (plain JAX) where it
        applies; else the general engine. A problem that names ``"fast"`` or ``"generic"`` keeps it. Forward mode
        throughout: the kernel has no reverse mode, and on the fast path reverse mode measured slower to run and
        6x slower to compile for the arm's 12 raw parameters (docs/tuning.md, "Which engine differentiates")."""
        named = self.simulate_options.get("backend", "auto")
        if named in ("fast", "generic"):
            return named
        sim = {k: v for k, v in self.simulate_options.items() if k != "backend"}
        # Abstract values (shapes and types are what the engines' support checks read): nothing runs.
        raws = jax.ShapeDtypeStruct((1,) + self.raw0.shape, self.raw0.dtype)
        ctrl = jax.eval_shape(jax.vmap(lambda r: self.build(self.parameterisation.from_raw(r), smooth_width)), raws)
        dist = jax.eval_shape(jax.vmap(self.family), jax.ShapeDtypeStruct((1, 2), jnp.uint32))  # one PRNG key
        kernel = named == "pallas" or jax.default_backend() == "gpu"
        return resolve_backend(self.plant, ctrl, "auto", disturbance=dist, in_axes=(None, 0, 0, None),
                               prefer_kernel=kernel, horizon=self.horizon, dt=self.dt, **sim)

    def rollouts(self, raws, keys, *, horizon=None, smooth_width=None):
        """``(metrics, status)`` of the raw designs ``(m, P)`` on the realisations ``keys`` ``(n, 2)`` (common
        random numbers), leading ``(m, n)``. With ``smooth_width`` (the estimators that differentiate them) on
        :meth:`tangent_backend`'s engine."""
        designs = jax.vmap(self.parameterisation.from_raw)(raws)
        sim = dict(self.simulate_options)
        if smooth_width is not None:
            sim["backend"] = self.tangent_backend(smooth_width)
        return crn_rollouts(self.plant, self.task, designs, keys, lambda d: self.build(d, smooth_width),
                            self.family, horizon=self.horizon if horizon is None else horizon, dt=self.dt, **sim)

    def objective_values(self, raws, keys, wvec, *, rollouts=None):
        """``(f (m,), aux)``: the objective of each design on ``keys`` (weights from :meth:`weight_vector`, traced so
        that one executable serves every weight), with the batch means and the constraint violation in ``aux``;
        ``rollouts(raws, keys)`` replaces :meth:`rollouts` (the tuner passes it split over devices)."""
        m, s = (rollouts or self.rollouts)(raws, keys)
        f, aux = objective_from_metrics(m, s, self._weights(wvec), aux=True)
        viol = jax.vmap(lambda r: self.violation(self.parameterisation.from_raw(r)))(raws)
        f = f + wvec[-2] + self.penalty(viol, wvec[-1])
        return f, {**aux, "violation": viol}

    def design_log(self, raw) -> dict:
        """What the tuner logs of a design each iteration (``info["design_log"]`` where a preset gives one)."""
        if "design_log" in self.info:
            return self.info["design_log"](raw)
        return {k: v.tolist() for k, v in self.params(raw).items()}

    def weight_vector(self):
        o = self.objective
        w = o.weights
        return jnp.asarray([w.chattering, w.saturation, w.lost, w.cvar, w.clip_iae, o.offset, o.constraint])

    def _weights(self, wvec):
        return ObjectiveWeights(wvec[0], wvec[1], wvec[2], wvec[3], self.objective.cvar_alpha, wvec[4], wvec[6])
