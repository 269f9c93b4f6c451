"""A whole-loop GPU kernel (Pallas) for batches of the arm's super-twisting closed loop.

Why: on a GPU, the CPU fast path is a ``lax.scan`` whose every step is some hundreds of XLA kernels, each reading
and writing ``(batch,)`` buffers in GPU memory; at 2^20 realisations a step is launch- and memory-bound
(docs/performance.md). Here one Pallas kernel runs the *whole* time loop: each program takes a block of
realisations, keeps its state, super-twisting integrators and online metrics in registers for all steps, reads the
(shared) reference table and writes only the final state and metrics. The loop is the fast path's and the general
engine's (the same scalar rigid-body routines, surface, super-twisting powers, RK4 tableau, metrics update and
failure step, each called from one place). ``interpret=True`` runs the same kernel through Pallas's interpreter on
any back end, which is how the tests check it on a CPU.

The kernel holds only the layout (packing into one shared vector and per-realisation rows, unpacking into
registers) and the driver loop: the controller's sample is the law's own (:class:`stjax.control.arm.ArmLaw`), the
saturation, hold update and status test :mod:`stjax.closed_loop`'s, the plant step
:func:`stjax.integrators.rk4_step`. Supported: what the fast path supports (every law that states an ``ArmLaw``:
plain and conditioned super-twisting), with the plant shared by the batch (``in_axes[0] is None``) and a
disturbance that states a closed form (:meth:`stjax.Disturbance.closed_form`: none, or the cosine form of
:class:`stjax.CosineStateDisturbance`; shared or per realisation).

Forward-mode derivatives (``jax.jvp``, ``jax.jacfwd``) go through the kernel: the kernel call is a ``custom_jvp``
whose rule runs a tangent kernel, the same loop under ``jax.jvp`` at trace time (tangents as a second set of
registers beside the primal values), w.r.t. every packed value (plant, controller and disturbance parameters, the
initial state; the task's reference table is taken as constant). The rule also runs the forward kernel for the
primal, so a ``jvp`` costs a forward and a tangent kernel and ``jacfwd`` over ``d`` directions one forward and ``d``
tangent kernels. Reverse mode (``jax.grad``) is not available through the kernel: use the fast path.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._math import st_powers
from ..closed_loop import hold_update, saturate, state_status
from ..control.arm import arm_law
from ..disturbances.base import PulseForm, ZeroForm
from ..disturbances.pulse import pulse_profile, pulse_window
from ..integrators import RK4_TABLEAU, rk4_step
from ..metrics import SHARED_FIELDS, MetricsState, failure_step, finalize_status, freeze, initial_value
from ..metrics import metrics_finalize
from ..metrics import WindowState, metrics_update, window_excused, window_finalize
from ..metrics import window_init, window_update
from ..simulate import STATUS_OK, Solution
from ..tasks import time_derivatives
from . import cpu_fast
from ._fold import ARM_FIELDS, _arm_view, concretely_equal, same_arm
from ._options import Exponent, KernelOptions, Problem, law_axes
from ._rigid_body import _cholesky_solve, _forward_dynamics, _kinematics, _mass_matrix, _rnea
from ..plants.base import rigid_arm
from ._scalar import COSINE_FIELDS, _sincos, _sub, cosine_disturbance, disturbance_form

__all__ = ["supported", "run"]

NAME = "pallas"
OPTIONS = KernelOptions
_DIST_FIELDS = COSINE_FIELDS
_PULSE_FIELDS = (("amplitude", None), ("t_start", ()), ("duration", ()), ("ramp", ()))


def supported(problem: Problem) -> tuple[bool, str]:
    """``(True, "")`` if the kernel computes ``problem``, else ``(False, reason)``."""
    ok, why = cpu_fast.supported(problem)
    if not ok:
        return ok, why
    if problem.in_axes[0] is not None:
        return False, "the plant is batched (the kernel takes one plant for the whole batch)"
    d = problem.disturbance
    if disturbance_form(d, abstract=True) is None:
        return False, (f"disturbance is {type(d).__name__}, which states no closed form the kernel evaluates "
                       "(closed_form(): a ZeroForm, a CosineForm, or a PulseForm over one of them)")
    return True, ""


def _pow2(n):
    return 1 << max(0, int(n - 1).bit_length())


class _Layout:
    """Offsets of named arrays packed into one vector (shared values) or one row block (per-realisation)."""

    def __init__(self):
        self.items = {}
        self.size = 0

    def add(self, name, shape):
        self.items[name] = (tuple(shape), self.size)
        self.size += int(np.prod(shape, dtype=int))

    def view(self, load):
        """``{name: object array of loaded scalars/rows}`` with ``load(offset)`` giving one element."""
        out = {}
        for name, (shape, off) in self.items.items():
            flat = [load(off + j) for j in range(int(np.prod(shape, dtype=int)))]
            arr = np.empty(len(flat), dtype=object)
            for j, v in enumerate(flat):
                arr[j] = v
            out[name] = arr.reshape(shape)
        return out


def resolve_same_arm(option, plant, controller, in_axes):
    """The ``same_arm`` option -> a static bool (``None``: from the concrete values; ``True`` checked where it
    can be)."""
    known = same_arm(plant, controller, in_axes)
    if option is None:
        return bool(known)
    if option and known is False:
        raise ValueError("gpu kernel: same_arm=True but the plant's arm and the controller's model differ (or one "
                         "is batched); pass same_arm=None (decide from the values) or False.")
    return bool(option)


def chunk_options(options, plant, controller, plant_fn, opts):
    """The fast path's (:func:`stjax.engines.cpu_fast.chunk_options`) and whether the plant's arm is the
    controller's model (``same_arm``; never with ``plant_fn``), unless ``opts`` sets it."""
    options = cpu_fast.chunk_options(options, plant, controller, plant_fn, opts)
    if "same_arm" not in opts:
        options = dataclasses.replace(
            options, same_arm=False if plant_fn is not None else bool(same_arm(plant, controller)))
    return options


def run(problem: Problem, options: KernelOptions = KernelOptions()) -> Solution:
    """A batch of arm super-twisting closed loops in one Pallas kernel; returns a batch-major
    :class:`stjax.Solution` as the fast path does."""
    ok, why = supported(problem)
    if not ok:
        raise ValueError(f"gpu kernel: configuration not supported ({why}); use stjax.simulate_batch.")
    if options.block < 1 or options.block & (options.block - 1):
        raise ValueError(f"gpu kernel: `block` must be a power of two, got {options.block}.")
    if options.sincos not in ("poly", "lib"):
        raise ValueError(f"gpu kernel: `sincos` must be 'poly' or 'lib', got {options.sincos!r}.")
    cpu_fast.batch_checks("gpu kernel", problem)
    plant, controller, in_axes = problem.plant, problem.controller, problem.in_axes
    exponent = cpu_fast.resolve_exponent(options.exponent, controller)
    resolved = dataclasses.replace(
        options, exponent=exponent, sincos="poly-floor" if options.sincos == "poly" else "lib",
        same_arm=resolve_same_arm(options.same_arm, plant, controller, in_axes),
        fold=cpu_fast.resolve_fold(options.fold, plant, controller, in_axes))
    same_kin = (_same_kinematics(rigid_arm(plant)[0].arm, arm_law(controller)[0].nominal)
                and not law_axes(controller, in_axes[1]).nominal)
    return _pallas_jit(problem, resolved, same_kin)


def _same_kinematics(arm, nom):
    """True if the plant's and the controller's arms have concretely the same DH geometry (then the kernel
    reuses the controller's forward kinematics for the workspace metric)."""
    return concretely_equal(arm, nom, ("d", "a", "alpha", "theta_offset")) is True


def _pallas_core(problem: Problem, opts: KernelOptions, same_kin: bool):
    from jax.experimental import pallas as pl

    controller, task, x0 = problem.controller, problem.task, problem.x0
    plant, _ = rigid_arm(problem.plant)  # the plant's rigid arm and limit
    cfg, B, dtype, block, fold = problem.config, problem.batch_size, problem.dtype, opts.block, opts.fold
    sincos, rsqrt = opts.sincos, opts.rsqrt
    _, cax, dax, xax = problem.in_axes
    n = int(np.shape(plant.arm.d)[-1])
    h = cfg.dt * cfg.n_sub
    law, _ = arm_law(controller)
    la = law_axes(controller, cax)  # which of the law's parts carry the batch
    form = disturbance_form(problem.disturbance)
    pulse = form if isinstance(form, PulseForm) else None  # a load pulse: its window metrics too (stjax.metrics)
    base_form = form if pulse is None else pulse.base
    no_dist = isinstance(base_form, ZeroForm)

    # ---- pack: shared scalars into one vector, per-realisation values into rows of one (rows, batch) array
    shared, per = _Layout(), _Layout()
    shared_vals, per_vals = [], []

    def add_shared(name, value, shape):
        shared.add(name, shape)
        shared_vals.append(jnp.broadcast_to(jnp.asarray(value, dtype), shape).reshape(-1))

    def add_per(name, value, shape, batched=True):
        """``value``: ``(B,) + shape`` or ``(B,)`` (one value for every entry) if batched, else ``shape``."""
        per.add(name, shape)
        v = jnp.asarray(value, dtype)
        if batched:
            v = v.reshape((B,) + (1,) * (len(shape) - v.ndim + 1) + v.shape[1:])
        v = jnp.broadcast_to(v, (B,) + tuple(shape))
        per_vals.append(v.reshape(B, -1).T)

    for k in ARM_FIELDS:
        shape = np.shape(getattr(plant.arm, k))
        add_shared("arm." + k, getattr(plant.arm, k), shape)
        # A batched controller (a sweep built by vmap) carries a batched nominal model: one row per entry.
        (add_per if la.nominal else add_shared)("nom." + k, getattr(law.nominal, k), shape)
    # The link twists' cosines and sines, once, outside the kernel.
    for part, arm_, batched in (("arm", plant.arm, False), ("nom", law.nominal, la.nominal)):
        alpha = jnp.asarray(arm_.alpha, dtype)
        (add_per if batched else add_shared)(part + ".alpha_c", jnp.cos(alpha), (n,))
        (add_per if batched else add_shared)(part + ".alpha_s", jnp.sin(alpha), (n,))
    add_shared("tau_max", plant.tau_max, (n,))
    # RK4 (time fraction, weight, next-stage increment) per stage, read by the kernel's stage loop.
    add_shared("rk4", np.asarray(RK4_TABLEAU).T, (3, 4))  # rows: time fraction, weight, next increment
    for k, v in law.gains.items():  # the law's parameters, one register per joint
        (add_per if la.gains[k] else add_shared)("g." + k, v, (n,))
    if opts.exponent is Exponent.RUNTIME and law.lam is not None:  # one flag for the batch: a uniform branch
        add_shared("classic", jnp.all(jnp.asarray(law.lam) == -0.5), ())
    if not no_dist:
        for k in _DIST_FIELDS:
            v = getattr(base_form, k)  # a scalar field of a batched form is shared by the batch
            (add_per if dax == 0 and np.ndim(v) else add_shared)("F." + k, v, (n,))
    if pulse is not None:
        for k, shape in _PULSE_FIELDS:
            v = getattr(pulse, k)
            (add_per if dax == 0 and np.ndim(v) else add_shared)("P." + k, v, (n,) if shape is None else shape)
    # References: (q*, qd*, qdd*) and the tool position of q* at every sample, one shared table.
    ts = cfg.t0 + jnp.arange(cfg.n_macro, dtype=dtype) * h

    def ref_row(t):
        r = time_derivatives(task, t, 2).astype(dtype)
        p = _kinematics(plant.arm, [r[0, i] for i in range(n)], with_inertia=False).o[-1]
        return jnp.concatenate([r.reshape(-1), jnp.stack([jnp.asarray(c, dtype) for c in p])])

    width_ref = 3 * n + 3
    table = jax.vmap(ref_row)(ts)
    refs = table.reshape(-1)
    if x0 is None:  # on the reference, moving with it, from the table the loop reads: sigma(t0) = 0 exactly
        add_per("x0", jnp.concatenate([table[0, :n], table[0, n:2 * n]]), (2 * n,), batched=False)
    else:
        add_per("x0", x0, (2 * n,), batched=xax == 0)

    refs = jnp.pad(refs, (0, _pow2(refs.size) - refs.size))
    pvec = jnp.concatenate(shared_vals)
    pvec = jnp.pad(pvec, (0, _pow2(pvec.size) - pvec.size))
    n_blocks = -(-B // block)
    Bp = n_blocks * block
    rows = jnp.concatenate(per_vals, axis=0)
    rows = jnp.pad(rows, ((0, _pow2(rows.shape[0]) - rows.shape[0]), (0, Bp - B)), mode="edge")

    # Output rows: x (2n), z (n), the metric carries (per joint, then shared), status, fail time.
    metric_names = list(MetricsState._fields)
    per_metric = [k for k in metric_names if k not in SHARED_FIELDS]
    out_layout = _Layout()
    out_layout.add("x", (2 * n,))
    out_layout.add("z", (n,))
    for k in per_metric:
        out_layout.add(k, (n,))
    for k in SHARED_FIELDS:
        out_layout.add(k, ())
    out_layout.add("status", ())
    out_layout.add("fail_time", ())
    if pulse is not None:
        for k in WindowState._fields:
            out_layout.add("win." + k, (n,))
    n_out = _pow2(out_layout.size)

    rk_off = shared.items["rk4"][1]
    shared_stage = opts.same_arm and cfg.n_sub == 1 and cfg.integrator == "rk4"

    def loop(p_ref, refs_ref, pvals, rvals):
        """The whole time loop of one block: the output rows (``out_layout``'s order) from the loaded shared
        values ``pvals`` and per-realisation rows ``rvals`` (what the tangent kernel differentiates)."""
        P = shared.view(lambda j: pvals[j])
        R = per.view(lambda j: rvals[j])
        V = {**P, **R}
        arm, nom = (_arm_view({k: V[part + "." + k] for k in ARM_FIELDS}, f,
                                  lambda i, part=part: (V[part + ".alpha_c"][i], V[part + ".alpha_s"][i]))
                    for part, f in (("arm", fold[0]), ("nom", fold[1])))
        tau_lim = list(V["tau_max"])
        g = {k: list(V["g." + k]) for k in law.gains}
        Fp = None if no_dist else {k: list(V["F." + k]) for k in _DIST_FIELDS}
        zero = jnp.zeros((block,), dtype)
        x = [R["x0"][i] + zero for i in range(2 * n)]
        if pulse is not None:
            amp = list(V["P.amplitude"])
            t_s, dur, rmp = (V["P." + k][()] + zero for k in ("t_start", "duration", "ramp"))
            window = pulse_window(t_s, dur, rmp)

        def F(t, q, qd):
            Fb = [0.0] * n if no_dist else cosine_disturbance(Fp, t, q, qd, sincos)
            if pulse is None:
                return Fb
            p_t = pulse_profile(t, t_s, dur, rmp, cos=lambda a: _sincos(a, sincos)[0])
            return [Fb[i] + amp[i] * p_t for i in range(n)]

        def plant_f(xl, t, tau):
            q, qd = xl[:n], xl[n:]
            Fv = F(t, q, qd)
            qdd = _forward_dynamics(arm, q, qd, [_sub(tau[i], Fv[i]) for i in range(n)], sincos=sincos,
                                        rsqrt=rsqrt)
            return list(qd) + [a + zero for a in qdd]

        def coef(j):  # the Butcher coefficients of stage j from the shared vector (a dynamic index)
            return tuple(p_ref[rk_off + 4 * r + j] for r in range(3))

        def integrate(xl, t, tau):
            d = cfg.dt
            if cfg.integrator == "euler":
                return [a + d * b for a, b in zip(xl, plant_f(xl, t, tau))]
            # The four stages as a loop (one copy of the dynamics in the kernel: compiles ~4x faster than unrolled
            # stages).
            return list(rk4_step(lambda xs_, ts_, j, aux: (tuple(plant_f(list(xs_), ts_, tau)), aux), tuple(xl), t,
                                 d, loop="fori", coef=coef)[0])

        class _SharedModel:
            """The nominal model from the first RK4 stage's mass matrix and bias (``same_arm``)."""

            def __init__(self, M, bias):
                self.M, self.bias = M, bias

            def rnea(self, v):
                M = self.M
                return [self.bias[i] + sum(M[(min(i, k), max(i, k))] * v[k] for k in range(n)) for i in range(n)]

            def forward(self, tau):
                return _cholesky_solve(self.M, [_sub(tau[i], self.bias[i]) for i in range(n)], rsqrt)

        class _KernelModel:
            """The nominal model at the sample's ``(q, qd)`` from its own kinematics pass."""

            def __init__(self, q, qd):
                self.qd, self.kin = qd, _kinematics(nom, q, sincos=sincos)

            def rnea(self, v):
                return _rnea(nom, self.kin, self.qd, v)

            def forward(self, tau):
                bias = _rnea(nom, self.kin, self.qd, None)
                return _cholesky_solve(_mass_matrix(nom, self.kin), [_sub(tau[i], bias[i]) for i in range(n)],
                                       rsqrt)

        def integrate_shared(xl, t, command, with_zdot):
            """RK4 step (one plant step per control sample) that also evaluates the controller's command: with the
            plant's arm equal to the controller's model (``same_arm``), the equivalent control's inverse dynamics
            at the sample, RNEA(q, qd, v), is ``M(q) v + bias(q, qd)`` with the mass matrix and the bias that the
            first RK4 stage computes anyway, and its link kinematics give the tool position. So the first stage
            also yields the commanded and saturated torques, the tool position and (for a law that decides it from
            the command: ``with_zdot``) the integrator's rate (a uniform branch on the stage index), and the
            controller's own kinematics and Newton-Euler pass are not computed."""
            n_rest = 2 * n + 3 + (n if with_zdot else 0)

            def f(xs_, ts_, j, rest):
                q_s, qd_s = list(xs_[:n]), list(xs_[n:])
                kin = _kinematics(arm, q_s, sincos=sincos)
                bias = _rnea(arm, kin, qd_s, None)
                M = _mass_matrix(arm, kin)

                def first(*_):
                    tc, zdot = command(_SharedModel(M, bias))
                    tl = [saturate(tc[i], tau_lim[i]) for i in range(n)]
                    return tuple(a_ + zero for a_ in tl + tc + list(kin.o[-1]) + (zdot if with_zdot else []))

                rest = jax.lax.cond(j == 0, first, lambda *r: r, *rest)
                tau_ = rest[:n]
                Fv = F(ts_, q_s, qd_s)
                qdd = _cholesky_solve(M, [_sub(_sub(tau_[i], Fv[i]), bias[i]) for i in range(n)], rsqrt)
                return tuple(qd_s + [a_ + zero for a_ in qdd]), rest

            x_new, rest = rk4_step(f, tuple(xl), t, cfg.dt, tuple(zero for _ in range(n_rest)), loop="fori",
                                   coef=coef)
            rest = list(rest)
            return list(x_new), rest[:n], rest[n:2 * n], rest[2 * n:2 * n + 3], rest[2 * n + 3:] if with_zdot else None

        def powers(sigma, lam, width):
            def all_powers(classic, *s):
                return tuple(p for i in range(n)
                             for p in st_powers(s[i], -0.5 if lam is None else lam[i],
                                                None if width is None else width[i], classic))

            if lam is None:
                flat = all_powers(True, *sigma)
            elif opts.exponent is Exponent.RUNTIME:
                flat = jax.lax.cond(V["classic"][()] != 0, lambda *s: all_powers(True, *s),
                                    lambda *s: all_powers(False, *s), *sigma)
            else:
                flat = all_powers(opts.exponent is Exponent.CLASSIC, *sigma)
            return [flat[2 * i] for i in range(n)], [flat[2 * i + 1] for i in range(n)]

        def body(k, carry):
            x, zs, m, status, fail_time, wm = carry
            t = cfg.t0 + k.astype(dtype) * h
            base = k * width_ref
            ref_row = [refs_ref[base + j] for j in range(width_ref)]
            ref = tuple(ref_row[j * n:(j + 1) * n] for j in range(3))
            q, qd = list(x[:n]), list(x[n:])
            zl = list(zs)
            # The controller at the sample instant: the law's one definition.
            r = law.reach(g, ref, q, qd, zl, powers)

            def command(model):
                return law.command(g, ref, q, qd, zl, r, model)

            xl = list(x)
            if shared_stage:
                # A law whose reach leaves dz/dt to its command (the conditioned law) gets it from the first stage.
                x_new, tau, tau_cmd, tip, zdot = integrate_shared(xl, t, command, r.zdot is None)
                zdot = r.zdot if zdot is None else zdot
            else:
                model = _KernelModel(q, qd)
                tau_cmd, zdot = command(model)
                tau = [saturate(tau_cmd[i], tau_lim[i]) for i in range(n)]
                if cfg.n_sub > 1:
                    x_new = list(jax.lax.fori_loop(0, cfg.n_sub, lambda i, xs_: tuple(
                        integrate(list(xs_), t + i.astype(dtype) * cfg.dt, tau)), tuple(xl)))
                else:
                    x_new = integrate(xl, t, tau)
                tip = (model.kin if same_kin else _kinematics(arm, q, with_inertia=False, sincos=sincos)).o[-1]
            z_new = hold_update(zl, h, zdot)
            dp = [tip[j] - ref_row[3 * n + j] for j in range(3)]
            ws = jnp.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]) + zero
            active = status == STATUS_OK
            new_m = {k_: [None] * n for k_ in per_metric}
            shared_m = None
            excused = None if pulse is None else window_excused(t, window, cfg)
            new_w = {k_: [None] * n for k_ in wm}
            for i in range(n):
                mi = {k_: (m[k_] if k_ in SHARED_FIELDS else m[k_][i]) for k_ in metric_names}
                mi = metrics_update(MetricsState(**mi), t, h, r.e[i] + zero, ws, tau[i] + zero,
                                    tau_cmd[i] + zero, r.sigma[i] + zero, tau_lim[i], jnp.abs(zs[i]), cfg,
                                    active, excused)._asdict()
                for k_ in per_metric:
                    new_m[k_][i] = mi[k_]
                if pulse is not None:
                    wi = window_update(WindowState(**{k_: wm[k_][i] for k_ in wm}), t, h, r.e[i] + zero,
                                       tau_cmd[i] + zero, tau_lim[i], window, cfg, active)._asdict()
                    for k_ in wm:
                        new_w[k_][i] = wi[k_]
                if shared_m is None:
                    shared_m = {k_: mi[k_] for k_ in SHARED_FIELDS}
            new_m.update(shared_m)
            finite, inside = state_status(x_new, z_new, cfg.state_bound)
            new_status, fail_time, keep = failure_step(status, fail_time, finite, inside, t + h)
            x_next, z_next = freeze(keep, (tuple(x_new), tuple(z_new)), (tuple(x), tuple(zs)))
            return x_next, z_next, new_m, new_status, fail_time, new_w

        m0 = {k_: [jnp.full((block,), initial_value(k_, cfg.t0), dtype) for _ in range(n)] for k_ in per_metric}
        m0.update({k_: zero for k_ in SHARED_FIELDS})
        w0_ = {} if pulse is None else {k_: [v + zero for v in getattr(window_init(n, dtype), k_)]
                                        for k_ in WindowState._fields}
        carry0 = (tuple(x), tuple(zero for _ in range(n)), m0, jnp.zeros((block,), jnp.int32),
                  jnp.full((block,), jnp.inf, dtype), w0_)
        xf, zf, mf, status, fail_time, wf = jax.lax.fori_loop(0, cfg.n_macro, body, carry0)
        vals = list(xf) + list(zf) + [v for k_ in per_metric for v in mf[k_]] + [mf[k_] for k_ in SHARED_FIELDS]
        wvals = [v for k_ in WindowState._fields for v in wf[k_]] if pulse is not None else []
        return [(v + zero).astype(dtype) for v in vals + [status.astype(dtype), fail_time] + wvals]

    def load(p_ref, rows_ref):
        return [p_ref[j] for j in range(shared.size)], [rows_ref[j, :] for j in range(per.size)]

    def put(out_ref, vals):
        for j, v in enumerate(vals):
            out_ref[j, :] = v

    def kernel(p_ref, rows_ref, refs_ref, out_ref):
        put(out_ref, loop(p_ref, refs_ref, *load(p_ref, rows_ref)))

    def tangent_kernel(p_ref, rows_ref, refs_ref, tp_ref, trows_ref, tout_ref):
        # Forward-mode tangents carried as a second set of registers through the same loop: jax.jvp of the loop
        # body at trace time, so the kernel holds the primal and the tangent computation side by side.
        _, touts = jax.jvp(lambda pv, rv: loop(p_ref, refs_ref, pv, rv), load(p_ref, rows_ref),
                           load(tp_ref, trows_ref))
        put(tout_ref, touts)

    kw = {}
    if not opts.interpret:
        from jax.experimental.pallas import triton as plgpu

        kw["compiler_params"] = plgpu.CompilerParams(num_warps=opts.num_warps, num_stages=1)
    in_specs = [pl.BlockSpec((pvec.size,), lambda i: (0,)), pl.BlockSpec((rows.shape[0], block), lambda i: (0, i)),
                pl.BlockSpec((refs.size,), lambda i: (0,))]
    out_spec = pl.BlockSpec((n_out, block), lambda i: (0, i))
    out_shape = jax.ShapeDtypeStruct((n_out, Bp), dtype)

    @jax.custom_jvp
    def run_kernel(pvec, rows, refs):
        return pl.pallas_call(kernel, out_shape=out_shape, grid=(n_blocks,), in_specs=in_specs,
                              out_specs=out_spec, interpret=opts.interpret, name="stjax_arm_st_loop", **kw)(
            pvec, rows, refs)

    @run_kernel.defjvp
    def run_kernel_jvp(primals, tangents):
        """Tangents w.r.t. everything packed (plant, controller, disturbance parameters and the initial state);
        the reference table (the task) is taken as constant. The primal comes from the forward kernel, so that
        the primal stays unbatched under ``jax.jacfwd`` (a ``vmap`` over tangent directions: the tangent kernel
        then runs once per direction)."""
        pvec, rows, refs = primals
        tp, tr, _ = tangents
        tout = pl.pallas_call(tangent_kernel, out_shape=out_shape, grid=(n_blocks,), in_specs=in_specs + in_specs[:2],
                              out_specs=out_spec, interpret=opts.interpret, name="stjax_arm_st_loop_jvp", **kw)(
            pvec, rows, refs, tp, tr)
        return run_kernel(pvec, rows, refs), tout

    out = run_kernel(pvec, rows, refs)[:, :B]

    def get(name):
        shape, off = out_layout.items[name]
        size = int(np.prod(shape, dtype=int))
        v = out[off:off + size]
        return v.reshape(shape + (B,)) if shape else v[0]

    m = {k_: get(k_) for k_ in metric_names}
    metrics = metrics_finalize(MetricsState(**m), h, cfg, True)
    if pulse is not None:
        win = tuple(jnp.asarray(w, dtype) for w in pulse_window(pulse.t_start, pulse.duration, pulse.ramp))
        metrics.update(window_finalize(WindowState(**{k_: get("win." + k_) for k_ in WindowState._fields}), h, win,
                                       cfg))
    metrics = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, -1, 0), metrics)
    status, fail_time = finalize_status(get("status").astype(jnp.int32), get("fail_time"), m["lost_time"], 0)
    return Solution(metrics, status, fail_time, jnp.moveaxis(get("x"), -1, 0),
                         jnp.moveaxis(get("z"), -1, 0), None)


_pallas_jit = eqx.filter_jit(_pallas_core)
