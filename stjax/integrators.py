"""Fixed-step integrators for ``x' = f(x, t)`` on flat state vectors.

* ``"euler"`` — explicit Euler, order 1.
* ``"semi_implicit_euler"`` — symplectic Euler (velocities first, then positions with the new velocities), order 1;
  needs the plant's split of the state into positions and velocities.
* ``"rk4"`` — classic Runge–Kutta, order 4; stable on the negative real axis for ``dt |λ| < 2.785``.
* ``"sdirk2"`` — Alexander's (1977) two-stage, L-stable, stiffly accurate SDIRK of order 2 (γ = 1 − 1/√2). Each stage
  takes one simplified Newton iteration from an explicit predictor with the step-start Jacobian (``jacfwd``): a
  linearly implicit use of the method, L-stable on linear problems; on the arm's PD+ loop 1 and 4 iterations agree
  to 8 digits, and the order test (tests/test_simulate.py) shows order 2. L-stability damps the stiff PD+ mode of the
  arm (rate ~1e4 1/s) at any dt, at the cost of one Jacobian (n JVPs) and 4 function evaluations per step.

Each step function has signature ``step(f, x, t, dt, split) -> (x_next, aux)`` where ``f(x, t, j) -> (x_dot, aux)``
and ``aux`` is the auxiliary output of ``f`` at ``(x, t)`` (the step start), so a controller's output at the sample
instant is available to the metrics without an extra evaluation. ``j`` is a static index into
``STAGE_FRACTIONS[name]``: ``f`` is only ever called at ``t + STAGE_FRACTIONS[name][j] * dt``, so a caller can
precompute anything that depends on time alone (the simulator's reference table) once per stage time, outside the
loop, instead of inside every evaluation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["INTEGRATORS", "STAGE_FRACTIONS", "RK4_TABLEAU", "integrator_step", "integrator_order", "rk4_step"]

_ORDERS = {"euler": 1, "semi_implicit_euler": 1, "rk4": 4, "sdirk2": 2}
INTEGRATORS = tuple(_ORDERS)
_GAMMA = 1.0 - 1.0 / np.sqrt(2.0)
# The distinct times (as fractions of dt after the step start) at which each integrator evaluates f.
STAGE_FRACTIONS = {"euler": (0.0,), "semi_implicit_euler": (0.0,), "rk4": (0.0, 0.5, 1.0), "sdirk2": (0.0, _GAMMA, 1.0)}


# Classic RK4, one row per stage: (time fraction c_j, weight 6 b_j, fraction of dt by which the stage's slope moves
# the next stage's state, a_{j+1,j}); x_next = x + dt/6 * sum_j (6 b_j) k_j. Read only by rk4_step, which every
# engine calls.
RK4_TABLEAU = ((0.0, 1.0, 0.5), (0.5, 2.0, 0.5), (0.5, 2.0, 1.0), (1.0, 1.0, 0.0))
_RK4_STAGE_INDEX = (0, 1, 1, 2)  # index of c_j in STAGE_FRACTIONS["rk4"]


def _axpy(a, x, y):
    """``y + a x`` leaf by leaf (``a`` a scalar)."""
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def rk4_step(f, x, t, dt, aux=None, loop=None, coef=None):
    """One classic RK4 step (:data:`RK4_TABLEAU`) of ``x' = f(x, t)`` over any pytree state ``x``: a realisation's
    flat vector, a list of batch-minor arrays (the CPU fast path), a GPU block's registers (the kernel).

    ``f(x_stage, t_stage, stage, aux) -> (k, aux)``: the stage's slope (``x``'s structure) and ``aux`` threaded
    through the stages (what a caller computes at the step start, e.g. the controller's sample from the first
    stage's mass matrix). ``loop``: ``None`` unrolls the stages (``stage`` is a Python int); ``"scan"`` runs them as
    a ``lax.scan`` over the table's rows and ``"fori"`` as a ``lax.fori_loop`` (one copy of ``f`` in the program;
    ``stage`` traced), the coefficients of row ``j`` from ``coef(j) -> (c, w, a)`` (a Pallas kernel cannot capture
    a constant array; default: the table's rows). Returns ``(x_next, aux)``.
    """
    if loop is None:
        xs, acc = x, None
        for stage, (c, w, a_next) in enumerate(RK4_TABLEAU):
            k, aux = f(xs, t if c == 0.0 else t + c * dt, stage, aux)
            acc = k if stage == 0 else jax.tree_util.tree_map(
                (lambda s, kk: s + kk) if w == 1.0 else (lambda s, kk, w=w: s + w * kk), acc, k)
            if a_next:
                xs = _axpy(a_next * dt, k, x)
        return _axpy(dt / 6.0, acc, x), aux
    zeros = jax.tree_util.tree_map(jnp.zeros_like, x)

    def stage_fn(j, c, w, a, xs, acc, aux):
        k, aux = f(xs, t + c * dt, j, aux)
        return _axpy(a * dt, k, x), _axpy(w, k, acc), aux

    if loop == "scan":
        table = jnp.asarray(RK4_TABLEAU, jnp.result_type(t))

        def body(carry, row):
            j, xs, acc, aux_ = carry
            xs, acc, aux_ = stage_fn(j, row[0], row[1], row[2], xs, acc, aux_)
            return (j + 1, xs, acc, aux_), None

        (_, _, acc, aux), _ = jax.lax.scan(body, (jnp.asarray(0), x, zeros, aux), table)
    elif loop == "fori":
        coef = coef or (lambda j: tuple(jnp.asarray(RK4_TABLEAU, jnp.result_type(t))[j]))

        def body(j, carry):
            xs, acc, aux_ = carry
            c, w, a = coef(j)
            return stage_fn(j, c, w, a, xs, acc, aux_)

        _, acc, aux = jax.lax.fori_loop(0, len(RK4_TABLEAU), body, (x, zeros, aux))
    else:
        raise ValueError(f"rk4_step: `loop` must be None, 'scan' or 'fori', got {loop!r}.")
    return _axpy(dt / 6.0, acc, x), aux


def integrator_order(name: str) -> int:
    return _ORDERS[name]


def _euler(f, x, t, dt, split=None):
    xd, aux = f(x, t, 0)
    return x + dt * xd, aux


def _semi_implicit_euler(f, x, t, dt, split):
    pos, vel = split
    xd, aux = f(x, t, 0)
    x_v = x.at[vel].add(dt * xd[vel])
    xd_v, _ = f(x_v, t, 0)
    return x_v.at[pos].add(dt * xd_v[pos]), aux


def _rk4(f, x, t, dt, split=None):
    def g(xs, ts, stage, aux):
        k, out = f(xs, ts, _RK4_STAGE_INDEX[stage])
        return k, (out if stage == 0 else aux)  # the step start's output

    return rk4_step(g, x, t, dt)


def _sdirk2(f, x, t, dt, split=None, newton_iters=1):
    g = _GAMMA
    k0, aux = f(x, t, 0)
    J = jax.jacfwd(lambda y: f(y, t, 0)[0])(x)
    A = jnp.eye(x.shape[0], dtype=x.dtype) - dt * g * J
    lu = jax.scipy.linalg.lu_factor(A)

    def solve_stage(base, t_stage, j, y_init):
        # Y = base + dt*g*f(Y): simplified Newton with the step-start Jacobian.
        def body(_, y):
            r = y - base - dt * g * f(y, t_stage, j)[0]
            return y - jax.scipy.linalg.lu_solve(lu, r)

        return jax.lax.fori_loop(0, newton_iters, body, y_init)

    y1 = solve_stage(x, t + g * dt, 1, x + g * dt * k0)
    k1 = f(y1, t + g * dt, 1)[0]
    base2 = x + dt * (1.0 - g) * k1
    y2 = solve_stage(base2, t + dt, 2, base2 + g * dt * k1)
    return y2, aux  # stiffly accurate: x_next is the last stage value


_STEPS = {"euler": _euler, "semi_implicit_euler": _semi_implicit_euler, "rk4": _rk4, "sdirk2": _sdirk2}


def integrator_step(name: str):
    """The step function ``step(f, x, t, dt, split) -> (x_next, aux)`` of an integrator, by name."""
    try:
        return _STEPS[name]
    except KeyError:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {name!r}.") from None
