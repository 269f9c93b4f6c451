"""The CPU fast path for batches of the arm's super-twisting closed loop: the loop of :func:`stjax.simulate`
(``controller_mode="sampled"``) written as scalar element-wise expressions over *batch-minor* arrays.

Why: the general engine evaluates ``M(q)`` from link Jacobians, ``C qd + G`` by Newton-Euler and a Cholesky solve
with small ``4 x 4`` / ``3 x 3`` array operations per realisation; under ``vmap`` these become batched tiny matrix
products, transposes and reductions, which XLA's CPU back end runs as many small loops with poor vectorisation.
Here every quantity of the recursion is one array of shape ``(batch,)`` (or a scalar where it does not depend on
the realisation), so every operation is a wide element-wise operation that XLA fuses and vectorises; the arms'
exact zeros and ones are folded at trace time (:func:`stjax.engines.fold_spec`).

The engine holds only the layout, the packing and the driver loop: the controller's sample is the law's own
(:class:`stjax.control.arm.ArmLaw`: ``reach`` and ``command``, the one definition :func:`stjax.simulate` also runs),
the saturation, hold update and status test are :mod:`stjax.closed_loop`'s, the plant step
:func:`stjax.integrators.rk4_step`, the metrics :mod:`stjax.metrics`; it agrees with ``jax.vmap(simulate)`` to
rounding (tests/test_engines.py). Supported: a plant that states a :class:`~stjax.plants.base.RigidArm`
(:func:`stjax.plants.base.rigid_arm`: :class:`~stjax.ManipulatorPlant`) under any controller that states an
:class:`~stjax.control.arm.ArmLaw` (:func:`stjax.control.arm.arm_law`: the arm's plain and conditioned
super-twisting), any disturbance pytree (one that states a closed form, :meth:`stjax.Disturbance.closed_form`, is
evaluated by it per joint, others under ``vmap``), RK4 or Euler, no measurement noise, no trajectory recording.
Measurements: docs/performance.md.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._math import st_powers
from ..closed_loop import hold_update, saturate, state_status
from ..control.arm import arm_law
from ..disturbances.base import CosineForm, ZeroForm
from ..integrators import rk4_step
from ..metrics import failure_step, finalize_status, freeze, metrics_finalize, metrics_init, metrics_update
from ..metrics import overload_window, window_excused, window_finalize, window_init, window_update
from ..plants.base import rigid_arm
from ..simulate import STATUS_OK, Solution
from ..tasks import time_derivatives
from ._fold import _cast, _fold_arm, _per_joint, _to_minor, fold_spec
from ._options import Exponent, FastOptions, Problem, exponent_form, law_axes
from ._rigid_body import _cholesky_solve, _dot, _forward_dynamics, _kinematics, _mass_matrix, _materialize, _rnea
from ._scalar import _sub, _vsub, cosine_disturbance, disturbance_form

__all__ = ["supported", "run", "arm_st_supported", "chunk_options"]

NAME = "fast"
OPTIONS = FastOptions
_INTEGRATORS = ("rk4", "euler")


def arm_st_supported(plant, controller, cfg) -> tuple[bool, str]:
    """Whether the loop is a sampled loop of a rigid arm (:func:`stjax.plants.base.rigid_arm`) under a law that
    states its per-joint form (:func:`stjax.control.arm.arm_law`: plain and conditioned super-twisting), which the
    fast path computes."""
    form, why = rigid_arm(plant)
    if form is None:
        return False, why
    law, why = arm_law(controller)
    if law is None:
        return False, why
    if cfg.continuous:
        return False, "controller_mode is not 'sampled'"
    if cfg.integrator not in _INTEGRATORS:
        return False, f"integrator {cfg.integrator!r} not in {_INTEGRATORS}"
    if cfg.noisy:
        return False, "measurement noise"
    if cfg.record_every:
        return False, "trajectory recording"
    if np.shape(form.arm.d)[-1] != np.shape(law.nominal.d)[-1]:
        return False, "plant and controller have different numbers of joints"
    return True, ""


def supported(problem: Problem) -> tuple[bool, str]:
    """``(True, "")`` if this engine computes ``problem``, else ``(False, reason)``."""
    return arm_st_supported(problem.plant, problem.controller, problem.config)


def resolve_fold(fold, plant, controller, in_axes):
    """``fold`` option -> a fold specification (``True``: from the concrete values now; ``False``/``None``: none)."""
    if fold is True:
        return fold_spec(plant, controller, in_axes)
    if fold is False or fold is None:
        return (None, None)
    if not (isinstance(fold, tuple) and len(fold) == 2):
        raise ValueError(f"`fold` must be True, False or a stjax.engines.fold_spec(...) pair, got {fold!r}.")
    return fold


def batch_checks(name, problem: Problem):
    """What both batch engines check alike: support, the controller's own validation, a batch size."""
    ok, why = supported(problem)
    if not ok:
        raise ValueError(f"{name}: configuration not supported ({why}); use stjax.simulate_batch.")
    validate_designs(problem)
    if problem.batch_size is None:
        raise ValueError(f"{name}: nothing is batched; pass `batch_size`.")


def validate_designs(problem: Problem):
    """The controller's ``validate`` against each realisation's plant and design, as the general engine calls it
    (inside ``vmap`` over the batched ones, here traced abstractly: ``jax.eval_shape``, nothing runs): trace-time
    checks (a law's sampling period, static fields) raise their own error for a batched controller too; checks of
    concrete values see tracers there, as in the general engine. Not called with ``check=False``."""
    validate = getattr(problem.controller, "validate", None)
    if validate is None or not problem.check:
        return
    cfg = problem.config
    pax, cax = problem.in_axes[:2]

    def check(plant, controller):
        controller.validate(plant, dt=cfg.dt, Ts=cfg.dt * cfg.n_sub, y0=None, integrator=cfg.integrator)

    if pax is None and cax is None:
        check(problem.plant, problem.controller)
    else:
        jax.eval_shape(eqx.filter_vmap(check, in_axes=(pax, cax), axis_size=problem.batch_size),
                       problem.plant, problem.controller)


def run(problem: Problem, options: FastOptions = FastOptions()) -> Solution:
    """A batch of arm super-twisting closed loops, batch-minor; returns a batch-major :class:`stjax.Solution` as
    ``jax.vmap(stjax.simulate, in_axes=...)`` would (metrics, status, fail_time, final_state, final_cstate)."""
    batch_checks("fast path", problem)
    if options.sincos not in ("poly", "lib"):
        raise ValueError(f"fast path: `sincos` must be 'poly' or 'lib', got {options.sincos!r}.")
    exponent = resolve_exponent(options.exponent, problem.controller)
    resolved = dataclasses.replace(options, exponent=exponent, fold=resolve_fold(
        options.fold, problem.plant, problem.controller, problem.in_axes))
    return _core_jit(problem, resolved)


def resolve_exponent(option, controller) -> Exponent:
    """The ``exponent`` option -> the form the engine compiles (``None``: from the law's exponent; ``CLASSIC``
    refuses a concrete exponent other than -1/2)."""
    exponent = option or exponent_form(controller)
    if exponent is Exponent.CLASSIC:
        exponent_form(controller, classic=True)
    return exponent


def chunk_options(options, plant, controller, plant_fn, opts):
    """``options`` completed with what the engine must know of the concrete values before a Monte Carlo chunk
    function traces them (:func:`stjax.engines.chunk_options`): the fold specification (the plant's part only
    without ``plant_fn``, whose realisations may move any parameter off zero), unless ``opts`` sets ``fold``; the
    exponent's form (from the concrete exponent unless ``opts`` sets ``classic``; ``classic=None``: a run-time
    branch)."""
    changes = {}
    if opts.get("fold", True) is True:
        changes["fold"] = fold_spec(None if plant_fn is not None else plant, controller)
    if "classic" not in opts and options.exponent is None:
        changes["exponent"] = exponent_form(controller)
    elif opts.get("classic", 0) is None and opts.get("runtime_classic", True):
        changes["exponent"] = Exponent.RUNTIME
    return dataclasses.replace(options, **changes)


def st_powers_joints(sl, lams, widths, exponent: Exponent):
    """:func:`stjax._math.st_powers` of the joints' ``s`` in ``sl`` in the given form, with derivatives (also
    w.r.t. ``lam``) of the ``pow`` form: ``CLASSIC`` compiles only sqrt/sign, ``RUNTIME`` tests at run time whether
    every exponent is -1/2 (one ``lax.cond`` per step instead of ``2 n`` ``pow`` per realisation). ``lams=None``:
    a law whose exponent is -1/2 by construction."""
    if lams is None:
        lams, exponent = [-0.5] * len(sl), Exponent.CLASSIC
    if exponent is Exponent.POW:
        return _powers(sl, lams, widths, False)
    return _powers_no_pow(sl, lams, widths, exponent is Exponent.CLASSIC)


def _powers(sl, lams, widths, classic):
    pw = [st_powers(s, lams[i], None if widths is None else widths[i], classic) for i, s in enumerate(sl)]
    return [p[0] for p in pw], [p[1] for p in pw]


@functools.partial(jax.custom_jvp, nondiff_argnums=(3,))
def _powers_no_pow(sl, lams, widths, known):
    if known:
        return _powers(sl, lams, widths, True)
    pred = jnp.all(jnp.stack([jnp.all(lam == -0.5) for lam in lams]))
    return jax.lax.cond(pred, lambda *a: _powers(*a, True), lambda *a: _powers(*a, False), sl, lams, widths)


@_powers_no_pow.defjvp
def _powers_no_pow_jvp(known, primals, tangents):
    _, t_out = jax.jvp(lambda *a: _powers(*a, False), primals, tangents)
    return _powers_no_pow(*primals, known), t_out


def _disturbance_fn(disturbance, dax, n, dtype, options):
    """``F(t, q, qd) -> [n]`` over batch-minor arrays: by the disturbance's closed form where it states one
    (:func:`~stjax.engines._scalar.disturbance_form`), else the disturbance itself under ``vmap``."""
    form = disturbance_form(disturbance)
    if isinstance(form, ZeroForm):
        return lambda t, q, qd: [0.0] * n
    if options.special_disturbance and isinstance(form, CosineForm):
        # A batched form's scalar fields (a Python number, 0-d) are shared by the batch; its arrays are batched.
        rows = {k: _cast(_to_minor(v, dax == 0 and np.ndim(v) > 0), dtype) for k, v in form._asdict().items()}

        # The form's expression, per joint over batch-minor arrays (no stack / vmap), same order. The parameters
        # are sliced per joint inside the loop body, as measured (sliced once outside it, XLA:CPU fused the step
        # differently and the results moved by 2e-14: docs/performance.md, ninth session).
        def F(t, q, qd):
            p = {k: [_per_joint(v, i, dax == 0 and np.ndim(v) > 0) for i in range(n)] for k, v in rows.items()}
            return cosine_disturbance(p, t, q, qd, options.sincos)
        return F
    dist = _cast(_to_minor(disturbance, dax == 0), dtype)
    if dax == 0:
        def F(t, q, qd):
            out = jax.vmap(lambda d, a, b: d(t, a, b), in_axes=(-1, -1, -1), out_axes=-1)(
                dist, jnp.stack(q), jnp.stack(qd))
            return [out[i] for i in range(n)]
        return F

    def F(t, q, qd):
        out = jax.vmap(lambda a, b: dist(t, a, b), in_axes=(-1, -1), out_axes=-1)(jnp.stack(q), jnp.stack(qd))
        return [out[i] for i in range(n)]
    return F


def initial_state_rows(refs0, x0, xax, dtype, n, B):
    """``(2 n, B)`` batch-minor initial states (``x0=None``: on the reference and moving with it, from the first
    row ``refs0`` of the reference table the loop reads, so that sigma(t0) = 0 exactly)."""
    if x0 is None:
        return jnp.broadcast_to(jnp.concatenate([refs0[0], refs0[1]])[:, None], (2 * n, B)).astype(dtype)
    x0 = jnp.asarray(x0, dtype)
    x0m = jnp.moveaxis(x0, 0, -1) if xax == 0 else jnp.broadcast_to(x0[:, None], (2 * n, B))
    return x0m.astype(dtype)


class _NominalModel:
    """The controller's model at the sample's ``(q, qd)`` over batch-minor arrays, what an
    :class:`~stjax.control.arm.ArmLaw` asks of an engine: ``rnea(v)`` and ``forward(tau)``, on one kinematics pass
    (the fusion cuts of ``_materialize`` as measured, docs/performance.md)."""

    def __init__(self, arm, q, qd, one, sincos, rsqrt=False):
        self.arm, self.qd, self.one, self.rsqrt = arm, qd, one, rsqrt
        self.kin = _kinematics(arm, q, one, sincos=sincos)

    def rnea(self, v):
        return _materialize(_rnea(self.arm, self.kin, self.qd, v), self.one)

    def forward(self, tau):
        bias = _rnea(self.arm, self.kin, self.qd, None)
        M, bias = _materialize((_mass_matrix(self.arm, self.kin), bias), self.one)
        return _materialize(_cholesky_solve(M, [_sub(t, b) for t, b in zip(tau, bias)], self.rsqrt), self.one)


def _core(problem: Problem, opts: FastOptions):
    cfg, B, dtype = problem.config, problem.batch_size, problem.dtype
    pax, cax, dax, xax = problem.in_axes
    fold = opts.fold
    law, _ = arm_law(problem.controller)
    rigid, _ = rigid_arm(problem.plant)
    arm = _fold_arm(_cast(_to_minor(rigid.arm, pax == 0), dtype), fold[0], pax == 0)
    tau_max = _cast(_to_minor(rigid.tau_max, pax == 0), dtype)
    la = law_axes(problem.controller, cax)  # which of the law's parts carry the batch
    nom = _fold_arm(_cast(_to_minor(law.nominal, la.nominal), dtype), fold[1], la.nominal)
    n = int(np.shape(rigid.arm.d)[-1])  # also for a batched plant, whose d is (batch, n_dof)
    joints = lambda p, cb: [_per_joint(_cast(_to_minor(p, cb), dtype), i, cb) for i in range(n)]  # noqa: E731
    g = {k: joints(v, la.gains[k]) for k, v in law.gains.items()}
    h = cfg.dt * cfg.n_sub
    sincos = opts.sincos
    tau_lim = [jnp.asarray(tau_max)[i] if jnp.ndim(tau_max) else tau_max for i in range(n)]
    F = _disturbance_fn(problem.disturbance, dax, n, dtype, opts)
    window = overload_window(problem.disturbance)  # (w0, w1): (batch,) where the disturbance is batched
    if window is not None:
        window = tuple(jnp.asarray(w, dtype) for w in window)

    def powers(sigma, lam, width):
        return st_powers_joints(sigma, lam, width, opts.exponent)

    # References: one table for the whole batch (the task is shared).
    ts = cfg.t0 + jnp.arange(cfg.n_macro, dtype=dtype) * h
    refs_table = jax.vmap(lambda t: time_derivatives(problem.task, t, 2).astype(dtype))(ts)  # (n_macro, 3, n)
    x0m = initial_state_rows(refs_table[0], problem.x0, xax, dtype, n, B)

    def plant_f(xl, t, tau, one):
        q, qd = xl[:n], xl[n:]
        Fv = _materialize(F(t, q, qd), one)
        qdd = _forward_dynamics(arm, q, qd, [_sub(tau[i], Fv[i]) for i in range(n)], one, sincos=sincos)
        return list(qd) + list(qdd)

    def integrate(xl, t, tau, one):
        d = cfg.dt
        if cfg.integrator == "euler":
            xd = plant_f(xl, t, tau, one)
            return [x + d * v for x, v in zip(xl, xd)]
        # stage_loop: the four stages as a scan over the tableau, one copy of the dynamics in the compiled program
        # instead of four (compile time / 4; the loop costs little at large batch).
        return rk4_step(lambda xs_, ts_, j, aux: (plant_f(list(xs_), ts_, tau, one), aux), list(xl), t, d,
                        loop="scan" if opts.stage_loop else None)[0]

    def body(carry, ref_k):
        x, zs, (m, wm), status, fail_time, k = carry
        t = cfg.t0 + k.astype(dtype) * h
        # A run-time 1.0 for _materialize: 0 * t is not folded (t could be inf or NaN as far as XLA knows).
        one = (1.0 + 0.0 * t) if opts.materialize else None
        xl = [x[i] for i in range(2 * n)]
        q, qd = xl[:n], xl[n:]
        zl = [zs[i] for i in range(n)]
        ref = tuple([ref_k[j, i] for i in range(n)] for j in range(3))
        # The controller at the sample instant (sampled mode, no noise): the law's one definition.
        r = law.reach(g, ref, q, qd, zl, powers)
        tau_cmd, zdot = law.command(g, ref, q, qd, zl, r, _NominalModel(nom, q, qd, one, sincos))
        tau = [saturate(tau_cmd[i], tau_lim[i]) for i in range(n)]

        def sub(i, xl_):
            return integrate(xl_, t + i * cfg.dt, tau, one)

        if cfg.n_sub > 1:
            x_new = jnp.stack(jax.lax.fori_loop(0, cfg.n_sub, lambda i, xs_: jnp.stack(sub(i, list(xs_))),
                                                jnp.stack(xl)))
        else:
            x_new = jnp.stack(sub(0, xl))
        z_new = jnp.stack(hold_update(zl, h, zdot))
        # Metrics (the shared update, batch-minor).
        kin_pl = _kinematics(arm, q, one, with_inertia=False, sincos=sincos)
        kin_ref = _kinematics(arm, ref[0], with_inertia=False)
        dp = _vsub(kin_pl.o[-1], kin_ref.o[-1])
        ws = jnp.broadcast_to(jnp.sqrt(_dot(dp, dp)), (B,))
        active = status == STATUS_OK
        stack = lambda xs_: jnp.stack([jnp.broadcast_to(a, (B,)) for a in xs_])  # noqa: E731
        excused = None if window is None else window_excused(t, window, cfg)
        m = metrics_update(m, t, h, stack(r.e), ws, stack(tau), stack(tau_cmd), stack(r.sigma), stack(tau_lim),
                           jnp.abs(zs), cfg, active, excused)
        if window is not None:
            wm = window_update(wm, t, h, stack(r.e), stack(tau_cmd), stack(tau_lim), window, cfg, active)
        finite, inside = state_status(list(x_new), list(z_new), cfg.state_bound)
        new_status, fail_time, keep = failure_step(status, fail_time, finite, inside, t + h)
        x_next, z_next = freeze(keep, (x_new, z_new), (x, zs))
        return (x_next, z_next, (m, wm), new_status, fail_time, k + 1), None

    minor = lambda st: jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a[..., None], a.shape + (B,)), st)  # noqa: E731
    wm0 = () if window is None else minor(window_init(n, dtype))
    carry0 = (x0m, jnp.zeros((n, B), dtype), (minor(metrics_init(n, dtype, cfg.t0)), wm0), jnp.full((B,), STATUS_OK),
              jnp.full((B,), jnp.inf, dtype), jnp.asarray(0))
    if opts.remat:
        r = int(opts.remat)
        if cfg.n_macro % r:
            raise ValueError(f"fast path: `remat` ({r}) must divide the number of samples ({cfg.n_macro}).")

        @jax.checkpoint
        def block(carry, refs_block):
            carry, _ = jax.lax.scan(body, carry, refs_block, unroll=opts.unroll)
            return carry, None

        blocks = refs_table.reshape((cfg.n_macro // r, r) + refs_table.shape[1:])
        carry, _ = jax.lax.scan(block, carry0, blocks)
    else:
        carry, _ = jax.lax.scan(body, carry0, refs_table, unroll=opts.unroll)
    x, zs, (m, wm), status, fail_time, _ = carry
    status, fail_time = finalize_status(status, fail_time, m.lost_time, joint_axis=0)
    metrics = metrics_finalize(m, h, cfg, True)
    if window is not None:
        metrics.update(window_finalize(wm, h, window, cfg))
    metrics = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, -1, 0), metrics)
    return Solution(metrics, status, fail_time, jnp.moveaxis(x, -1, 0), jnp.moveaxis(zs, -1, 0), None)


_core_jit = eqx.filter_jit(_core)
