"""Operations per realisation-step of the measured loops (``flops_per_realisation_step`` of a record).

XLA's cost analysis counts a loop's body once whatever its trip count. Where the loop is one scan of one step per
iteration (the general engine on the arm) its count of the optimised HLO is used, so recomputation that XLA's
fusion introduces is included. Where loops nest (the fast path's and the kernel's RK4 stages inside the time loop;
the exoskeleton's plant steps inside the controller's samples) or XLA cannot see the code (a Triton kernel), the
operations are counted from the jaxpr instead: scans counted ``length`` times, per realisation-step as the
difference between two horizons (so the set-up is excluded). Everything goes through the public
``stjax.simulate`` / ``stjax.simulate_batch``.
"""

from __future__ import annotations

from .loops import EXO_OPTS, cosine_family, exo_family

_ARITH = {"add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "select_n", "clamp", "square", "integer_pow",
          "rem", "floor", "round"}
_TRANSCENDENTAL = {"sin", "cos", "sqrt", "rsqrt", "pow", "exp", "log", "tan", "atan2", "tanh", "logistic", "exp2"}
_LINALG = {"dot_general", "lu", "triangular_solve", "reduce_sum", "add_any"}


def _linalg_ops(e, out_size):
    import numpy as np

    name = e.primitive.name
    if name == "dot_general":
        (lc, _), _ = e.params["dimension_numbers"]
        k = float(np.prod([e.invars[0].aval.shape[i] for i in lc]))
        return 2.0 * out_size * k
    if name == "lu":
        n = e.invars[0].aval.shape[-1]
        return 2.0 / 3.0 * n ** 3 * float(np.prod(e.invars[0].aval.shape[:-2]))
    if name == "triangular_solve":
        a, b = e.invars[0].aval.shape, e.invars[1].aval.shape
        return float(a[-1]) * float(np.prod(b))
    if name == "reduce_sum":
        return float(np.prod(e.invars[0].aval.shape))
    return out_size  # add_any


def count_ops(jaxpr, mult=1.0):
    """``(arithmetic, transcendental)`` operations of a jaxpr, inner jaxprs included, scans counted ``length``
    times (the kernel's loops are scans: fori_loop with static bounds); the linear algebra of small solves as
    dot products 2 m n k, LU 2/3 n^3, triangular solves n^2 per right-hand side."""
    from jax.extend import core as jcore
    import numpy as np

    arith = trans = 0.0
    for e in jaxpr.eqns:
        size = sum(float(np.prod(v.aval.shape)) for v in e.outvars if hasattr(v.aval, "shape"))
        if e.primitive.name in _ARITH:
            arith += mult * size
        elif e.primitive.name in _LINALG:
            arith += mult * _linalg_ops(e, size)
        elif e.primitive.name in _TRANSCENDENTAL:
            trans += mult * size
        if e.primitive.name == "custom_linear_solve":  # only its forward solve runs (not the matvec, transposes)
            a, t = count_ops(e.params["jaxprs"].solve.jaxpr, mult)
            arith, trans = arith + a, trans + t
            continue
        if e.primitive.name == "cond":  # a uniform branch: count the costlier one (an upper bound)
            counts = [count_ops(b.jaxpr, mult) for b in e.params["branches"]]
            a, t = max(counts, key=lambda c: c[0] + c[1])
            arith, trans = arith + a, trans + t
            continue
        for p in e.params.values():
            for sub in (p if isinstance(p, (list, tuple)) else [p]):
                sub = getattr(sub, "jaxpr", sub)
                if isinstance(sub, jcore.Jaxpr):
                    a, t = count_ops(sub, mult * (e.params["length"] if e.primitive.name == "scan" else 1))
                    arith, trans = arith + a, trans + t
    return arith, trans


def _pallas_jaxpr(j):
    """The kernel's own jaxpr inside a traced program (None if there is no ``pallas_call``)."""
    from jax.extend import core as jcore

    for e in j.eqns:
        if e.primitive.name == "pallas_call":
            return e.params["jaxpr"]
        for p in e.params.values():
            sub = getattr(p, "jaxpr", None)
            if isinstance(sub, jcore.Jaxpr) and (found := _pallas_jaxpr(sub)) is not None:
                return found
    return None


def batch_arith_per_step(stjax, plant, ctrl, task, engine, sim_options, options, batch, kernel_only=False,
                         family=cosine_family, both=False):
    """Arithmetic operations per realisation-step of ``stjax.simulate_batch(..., backend=engine,
    options=options)`` on the arm's loop, from its jaxpr (horizons of 10 and 20 steps); ``kernel_only``: of the
    Pallas kernel's jaxpr alone (what runs per realisation; the set-up around it is excluded anyway). ``family``:
    the disturbance family (of the ``stjax`` package given); ``both``: ``(arithmetic, transcendental)``."""
    import jax

    dist = jax.vmap(family)(jax.random.split(jax.random.PRNGKey(0), batch))
    sim = {k: v for k, v in sim_options.items() if k != "horizon"}
    counts = []
    for steps in (10, 20):
        cj = jax.make_jaxpr(lambda d: stjax.simulate_batch(plant, ctrl, task, d, backend=engine, options=options,
                                                           horizon=steps * 1e-3, **sim).metrics)(dist)
        counts.append(count_ops(_pallas_jaxpr(cj.jaxpr) if kernel_only else cj.jaxpr))
    per_step = [(counts[1][i] - counts[0][i]) / (10 * batch) for i in range(2)]
    return per_step if both else per_step[0]


def generic_flops(stjax, plant, ctrl, task, sim_options, batch):
    """XLA's flop count of the optimised HLO of the general engine over the arm's loop (one step's body: XLA counts
    the time loop's body once), per realisation."""
    import jax

    dist = jax.vmap(cosine_family)(jax.random.split(jax.random.PRNGKey(0), batch))
    o = dict(sim_options, horizon=0.02)
    fn = jax.jit(lambda d: stjax.simulate_batch(plant, ctrl, task, d, backend="generic", **o).metrics)
    return float(fn.lower(dist).compile().cost_analysis().get("flops", 0.0)) / batch


def exo_ops_per_realisation_step(stjax, plant, ctrl, task):
    """Operations (arithmetic and transcendental) per realisation-step of the exo loop (general engine), from the
    jaxpr of one realisation's ``stjax.simulate``, as the difference between horizons of 40 and 20 ms."""
    import jax

    d = exo_family(jax.random.PRNGKey(0))

    def ops(h):
        jaxpr = jax.make_jaxpr(lambda d: stjax.simulate(plant, ctrl, task, d, horizon=h, **EXO_OPTS).metrics)(d)
        return sum(count_ops(jaxpr.jaxpr))

    return (ops(0.04) - ops(0.02)) / 20


def ops_per_realisation_step(stjax, plant, ctrl, task, loop, engine, sim_options, options, batch):
    """The record's ``flops_per_realisation_step`` for ``loop`` run by ``engine`` with ``options``."""
    if loop == "exo":
        return exo_ops_per_realisation_step(stjax, plant, ctrl, task)
    if engine == "generic":
        return generic_flops(stjax, plant, ctrl, task, sim_options, batch)
    if engine == "pallas":
        return batch_arith_per_step(stjax, plant, ctrl, task, engine, sim_options, options, options.block,
                                    kernel_only=True)
    return batch_arith_per_step(stjax, plant, ctrl, task, engine, sim_options, options, batch)
