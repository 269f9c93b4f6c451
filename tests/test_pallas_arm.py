"""The whole-loop Pallas kernel (stjax.engines.gpu_kernel), run through Pallas's interpreter on the CPU, against the
general engine vmap(simulate) and the XLA fast path; and its support checks and backend choice.

On a GPU the same kernel is compiled by Triton; benchmarks/ab.py --bits compares it there with the fast path
(results in benchmarks/results/). Kept short: 20 samples, 8-16 realisations, blocks of 8.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import montecarlo as mc
from stjax import engines


def pallas_arm_supported(plant, controller, disturbance=None, *, in_axes=(None, None, 0, None)):
    return engines.ENGINES["pallas"].supported(engines.make_problem(plant, controller, None, disturbance,
                                                                    in_axes=in_axes, horizon=1.0, dt=1.0))


def cosine_family(key):
    return stjax.random_cosine_disturbance(key, 4)


def _assert_close(a, b, rtol=1e-9, atol=1e-12):
    assert a.metrics.keys() == b.metrics.keys()
    for k in b.metrics:
        np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=rtol, atol=atol, err_msg=k)
    np.testing.assert_allclose(a.final_state, b.final_state, rtol=10 * rtol, atol=atol)
    np.testing.assert_allclose(a.final_cstate, b.final_cstate, rtol=10 * rtol, atol=atol)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.fail_time, b.fail_time)


def test_kernel_agrees_with_simulate(loop):
    """RK4 (the benchmarked configuration), the exact law, per-realisation disturbances and initial states off the
    reference (sign(sigma) is then never decided by rounding), a batch that is not a multiple of the block
    (12 = 8 + 4 padded): against the general engine."""
    plant, ctrl, task = loop
    keys = jax.random.split(jax.random.PRNGKey(6), 12)
    dist = jax.vmap(cosine_family)(keys)
    x_ref = mc.default_initial_state(plant, task)
    x0 = jax.vmap(lambda k: stjax.sample_initial_state(k, x_ref, q_std=0.02))(keys) + jnp.r_[jnp.full(4, 0.01),
                                                                                             jnp.zeros(4)]
    kw = dict(x0=x0, in_axes=(None, None, 0, 0), horizon=0.02, dt=1e-3)
    ker = stjax.simulate_batch(plant, ctrl, task, dist, backend="pallas", interpret=True, block=8, **kw)
    ref = stjax.simulate_batch(plant, ctrl, task, dist, backend="generic", **kw)
    _assert_close(ker, ref)


def test_kernel_smooth_zoh_batched_gains_failures(loop):
    """Euler (cheap to compile), the smoothed law, a zero-order hold over 2 steps (Ts = 2 dt), gains per
    realisation (a sweep: the nominal model is batched too), no disturbance, and one realisation that leaves the
    state bound: status, failure time and the frozen metrics must match the fast path's."""
    plant, ctrl, task = loop
    B = 8
    k1 = jnp.linspace(40.0, 80.0, B)
    ctrls = jax.vmap(lambda a: stjax.arm_super_twisting(plant.arm, k1=a, smooth_width=0.05))(k1)
    x_ref = mc.default_initial_state(plant, task)
    x0 = jnp.tile(x_ref + jnp.r_[jnp.full(4, 0.01), jnp.zeros(4)], (B, 1)).at[3, 4].set(500.0)
    kw = dict(x0=x0, in_axes=(None, 0, None, 0), horizon=0.012, dt=1e-3, Ts=2e-3, integrator="euler",
              state_bound=400.0)
    ker = stjax.simulate_batch(plant, ctrls, task, None, backend="pallas", interpret=True, block=8, **kw)
    fast = stjax.simulate_batch(plant, ctrls, task, None, backend="fast", **kw)
    assert int(fast.status[3]) == 2 and np.isfinite(fast.fail_time[3])
    _assert_close(ker, fast)


def test_support_and_backend_choice(loop):
    plant, ctrl, task = loop
    dist = jax.eval_shape(cosine_family, jax.random.PRNGKey(0))
    assert pallas_arm_supported(plant, ctrl, dist) == (True, "")
    ok, why = pallas_arm_supported(plant, ctrl, dist, in_axes=(0, None, 0, None))
    assert not ok and "plant is batched" in why
    ok, why = pallas_arm_supported(plant, ctrl, stjax.random_sum_of_sines(jax.random.PRNGKey(0), 4))
    assert not ok and "SumOfSines" in why
    # auto: the kernel only where preferred (monte_carlo on a GPU), the fast path otherwise
    assert mc.resolve_backend(plant, ctrl, disturbance=dist, horizon=0.01, dt=1e-3) == "fast"
    assert mc.resolve_backend(plant, ctrl, disturbance=dist, prefer_kernel=True, horizon=0.01, dt=1e-3) == "pallas"
    assert mc.resolve_backend(plant, ctrl, disturbance=dist, in_axes=(0, None, 0, None), prefer_kernel=True,
                              horizon=0.01, dt=1e-3) == "fast"
    with pytest.raises(ValueError, match="backend='pallas' is not available.*plant is batched"):
        mc.resolve_backend(plant, ctrl, "pallas", disturbance=dist, in_axes=(0, None, 0, None))
    with pytest.raises(ValueError, match="must be a power of two"):
        stjax.simulate_batch(plant, ctrl, task, jax.vmap(cosine_family)(jax.random.split(jax.random.PRNGKey(0), 4)),
                             backend="pallas", interpret=True, block=6, horizon=0.002, dt=1e-3)


@pytest.mark.slow  # the interpreted kernel inside monte_carlo (~60 s of CPU): `pytest -m slow`
def test_monte_carlo_through_the_kernel(loop):
    """monte_carlo with backend='pallas' (interpreted) gives the fast path's per-realisation metrics (Euler)."""
    plant, ctrl, task = loop
    opts = dict(horizon=0.005, dt=1e-3, integrator="euler", progress=False, chunk_size=16)
    a = stjax.monte_carlo(plant, ctrl, task, cosine_family, 16, jax.random.PRNGKey(1), backend="pallas",
                          interpret=True, block=16, **opts)
    b = stjax.monte_carlo(plant, ctrl, task, cosine_family, 16, jax.random.PRNGKey(1), backend="fast", **opts)
    assert a.backend == "pallas" and b.backend == "fast"
    for k in b.metrics:
        np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=1e-9, atol=1e-12, err_msg=k)
    # The kernel's tricks (on by default: the folded arm constants, the shared polynomial sincos, the exponent's
    # form decided on the host -- sqrt/sign for -1/2) against its plain fallbacks (pow), plus the rsqrt pivots;
    # and the run-time branch over the exponent's form (classic=None: the exponent is traced in the chunk function).
    c = stjax.monte_carlo(plant, ctrl, task, cosine_family, 16, jax.random.PRNGKey(1), backend="pallas",
                          interpret=True, block=16, sincos="lib", classic=False, fold=False, rsqrt=True, **opts)
    d = stjax.monte_carlo(plant, ctrl, task, cosine_family, 16, jax.random.PRNGKey(1), backend="pallas",
                          interpret=True, block=16, classic=None, **opts)
    for k in b.metrics:
        np.testing.assert_allclose(c.metrics[k], a.metrics[k], rtol=1e-12, atol=1e-14, err_msg=k)
        # The run-time branch computes the same powers; the interpreted kernel is then compiled by XLA:CPU, whose
        # fusion (and contraction into fused multiply-adds) differs with the program around the branch: since the
        # kernel call became a custom_jvp, the chattering index (a sum of |tau_k - tau_k-1|) moved by ~3e-15.
        np.testing.assert_allclose(d.metrics[k], a.metrics[k], rtol=1e-13, atol=0, err_msg=k)


def test_exponent_form_and_same_arm_decided_on_the_host(loop):
    """monte_carlo tells the kernel the exponent's form and whether the controller's model is the plant's arm from
    the concrete values (the chunk function traces them); explicit claims that contradict concrete values are
    refused."""
    plant, ctrl, task = loop
    from stjax.engines import Exponent

    assert mc.engine_options("pallas", plant, ctrl, None, {}).exponent is Exponent.CLASSIC
    other = eqx.tree_at(lambda c: c.reaching_law.lam, ctrl, -0.3)
    assert mc.engine_options("pallas", plant, other, None, {}).exponent is Exponent.POW
    # classic=None: decided at run time inside the chunk function, where lam is traced
    assert mc.engine_options("pallas", plant, other, None, {"classic": None}).exponent is Exponent.RUNTIME
    assert mc.engine_options("fast", plant, ctrl, None, {}).exponent is Exponent.CLASSIC
    assert not hasattr(mc.engine_options("generic", plant, ctrl, None, {}), "exponent")
    assert mc.engine_options("pallas", plant, ctrl, None, {}).same_arm is True
    assert mc.engine_options("pallas", plant, ctrl, lambda k, p: p, {}).same_arm is False
    heavier = eqx.tree_at(lambda p: p.arm.mass, plant, plant.arm.mass * 1.1)
    assert mc.engine_options("pallas", heavier, ctrl, None, {}).same_arm is False
    with pytest.raises(ValueError, match="same_arm=True but the plant's arm and the controller's model differ"):
        stjax.simulate_batch(heavier, ctrl, task, None, backend="pallas", interpret=True, same_arm=True,
                             batch_size=2, horizon=0.002, dt=1e-3)
    with pytest.raises(ValueError, match="classic=True but the reaching law's exponent"):
        stjax.simulate_batch(plant, other, task, None, backend="pallas", interpret=True, classic=True, batch_size=2,
                             horizon=0.002, dt=1e-3)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_kernel_lowers_to_triton(loop, dtype):
    """The kernel as the GPU compiles it (not interpreted): lowered for CUDA from this CPU-only machine, with the
    exponent traced (the run-time branch), the polynomial sincos, the folded arm and the controller evaluated in the
    first RK4 stage (same_arm). Catches primitives Triton
    cannot lower (it has no round, for instance) without a GPU. A joint-space task: the paper's task solves its
    inverse kinematics in a host callback, which cannot be lowered for another platform."""
    plant, ctrl, _ = loop
    task = stjax.tasks.SineJointTask(jnp.full(4, 0.3), jnp.full(4, 1.0), jnp.zeros(4), jnp.zeros(4))
    dt_ = jnp.dtype(dtype)
    cast = lambda t: jax.tree_util.tree_map(  # noqa: E731
        lambda a: jnp.asarray(a, dt_) if jnp.issubdtype(jnp.result_type(a), jnp.floating) else a, t)
    plant, task = cast(plant), cast(task)
    dist = jax.eval_shape(lambda k: cast(jax.vmap(cosine_family)(jax.random.split(k, 16))), jax.random.PRNGKey(0))
    ctrl_shape = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(jnp.shape(a), dt_)
                                        if hasattr(a, "dtype") and jnp.issubdtype(a.dtype, jnp.floating) else a,
                                        cast(ctrl))
    fold = stjax.engines.fold_spec(plant, ctrl)

    def f(c, d):
        return stjax.simulate_batch(plant, c, task, d, backend="pallas", block=8, fold=fold, same_arm=True,
                                    horizon=0.003, dt=1e-3, x0=jnp.zeros(8, dt_),
                                    in_axes=(None, None, 0, None)).metrics

    text = jax.jit(f).trace(ctrl_shape, dist).lower(lowering_platforms=("cuda",)).as_text()
    assert "triton" in text.lower()
