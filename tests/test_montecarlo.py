"""Monte Carlo API: chunking, resume, sharding over (forced) CPU devices, no recompilation over sweeps, failure
counting, and the batch-minor fast path against vmap(simulate).

Kept short (horizons of 10-50 samples, batches of tens): the API tests use explicit Euler, whose step compiles in
a couple of seconds; the fast-path test uses RK4 (the benchmarked configuration).
"""

import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import montecarlo as mc

N = 40
OPTS = dict(horizon=0.008, dt=1e-3, integrator="euler", progress=False)


def cosine_family(key):
    return stjax.random_cosine_disturbance(key, 4)


def _assert_same(a, b):
    assert a.metrics.keys() == b.metrics.keys()
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.fail_time, b.fail_time)


def test_chunking_and_memory_budget_give_the_same_results(loop):
    plant, ctrl, task = loop
    key = jax.random.PRNGKey(0)
    dev = jax.devices()[:1]
    one = stjax.monte_carlo(plant, ctrl, task, cosine_family, N, key, chunk_size=48, devices=dev, **OPTS)
    assert (one.n_chunks, one.backend) == (1, "fast")
    assert one.metrics["iae_sum"].shape == (N, 4) and one.memory_bytes > 0
    # A budget below one chunk's compiled memory: the chunk shrinks, the results do not change.
    auto = stjax.monte_carlo(plant, ctrl, task, cosine_family, N, key, memory_budget=one.memory_bytes / 2.5,
                             max_chunk_size=48, devices=dev, **OPTS)
    assert auto.chunk_size < 48 and auto.n_chunks > 1 and auto.chunk_size % 16 == 0
    _assert_same(one, auto)
    s = one.summary
    assert s["n"] == N and s["n_failed"] == 0
    for stat in ("mean", "std", "q05", "q50", "q95", "cvar90", "max"):
        assert np.shape(s["metrics"]["iae_sum"][stat]) == (4,)
    np.testing.assert_allclose(s["metrics"]["iae_sum"]["mean"], one.metrics["iae_sum"].mean(0), rtol=1e-12)


def test_resume_recomputes_only_missing_chunks(loop, tmp_path, capsys):
    plant, ctrl, task = loop
    key = jax.random.PRNGKey(1)
    dev = jax.devices()[:1]
    full = stjax.monte_carlo(plant, ctrl, task, cosine_family, N, key, chunk_size=16, out_dir=tmp_path,
                             devices=dev, **{**OPTS, "progress": "lines"})
    assert full.computed_chunks == (0, 1, 2)
    # progress="lines" (the default when stderr is not a terminal): plain lines, no carriage-return bar
    err = capsys.readouterr().err
    assert "start (3 chunk)" in err and "done: 3/3 chunk" in err and "\r" not in err, err
    assert sorted(os.listdir(tmp_path)) == ["chunk_000000.npz", "chunk_000001.npz", "chunk_000002.npz",
                                            "manifest.json"]
    again = stjax.monte_carlo(plant, ctrl, task, cosine_family, N, key, out_dir=tmp_path, devices=dev, **OPTS)
    assert again.computed_chunks == ()
    _assert_same(full, again)
    os.remove(tmp_path / "chunk_000001.npz")
    resumed = stjax.monte_carlo(plant, ctrl, task, cosine_family, N, key, out_dir=tmp_path, devices=dev, **OPTS)
    assert resumed.computed_chunks == (1,)
    _assert_same(full, resumed)
    with pytest.raises(ValueError, match="different configuration"):
        stjax.monte_carlo(plant, ctrl, task, cosine_family, N, jax.random.PRNGKey(2), out_dir=tmp_path,
                          devices=dev, **OPTS)


# Realisations whose metrics come from the state trajectory only (the others also involve the torque or the tool
# position, whose last bits can depend on fusion decisions, see test_sharded_over_devices).
TRAJECTORY_METRICS = ("iae_sum", "ie_sum", "mse", "iae_integral", "ise_integral", "itae_integral", "max_abs_error",
                      "reaching_time", "n_samples")


def faulty_start(k, x):
    """1 in 5 realisations starts with a NaN, 1 in 5 far outside the state bound; the rest near the reference
    (off it, so that sign(sigma(0)) is never decided by rounding)."""
    ku, kx = jax.random.split(k)
    u = jax.random.uniform(ku)
    x = stjax.sample_initial_state(kx, x, q_std=0.01)
    return jnp.where(u < 0.2, jnp.nan, jnp.where(u < 0.4, x.at[4:].add(50.0), x))


FAULTY = dict(initial_state_fn=faulty_start, state_bound=20.0, chunk_size=16, **OPTS)


@pytest.fixture(scope="module")
def faulty_one_device(loop):
    plant, ctrl, task = loop
    return stjax.monte_carlo(plant, ctrl, task, cosine_family, N, jax.random.PRNGKey(5), devices=jax.devices()[:1],
                             **FAULTY)


def test_sharded_over_devices(loop, faulty_one_device):
    """Each chunk is split over a Mesh of the 4 forced CPU devices with shard_map.

    The state trajectories, and every metric computed from them, are bit-identical to one device's. Metrics that
    also involve the torque or the tool position (chattering index, RMS torque, workspace error) agree to
    rounding only: XLA compiles the SPMD-partitioned module with other fusion decisions, and XLA:CPU contracts
    a*b+c into fused multiply-adds inside a fusion, so the last bit of a few sums differs (measured: <= 3e-14
    absolute)."""
    plant, ctrl, task = loop
    if len(jax.devices()) < 4:
        pytest.skip("needs XLA_FLAGS=--xla_force_host_platform_device_count=4 (tests/conftest.py sets it)")
    r1 = faulty_one_device
    r4 = stjax.monte_carlo(plant, ctrl, task, cosine_family, N, jax.random.PRNGKey(5), **FAULTY)
    assert r4.n_devices == 4 and r4.chunk_size == 64  # 16 per device
    np.testing.assert_array_equal(r4.status, r1.status)
    np.testing.assert_array_equal(r4.fail_time, r1.fail_time)
    for k in TRAJECTORY_METRICS:
        np.testing.assert_array_equal(r4.metrics[k], r1.metrics[k], err_msg=k)
    for k in r1.metrics:
        np.testing.assert_allclose(r4.metrics[k], r1.metrics[k], rtol=1e-12, atol=1e-13, err_msg=k)


def test_sweep_reuses_one_compiled_function(loop):
    plant, ctrl, task = loop
    arm = plant.arm
    key = jax.random.PRNGKey(4)
    dev = jax.devices()[:1]
    points = [dict(k1=63.0, k2=1980.0), dict(k1=50.0, k2=1500.0), dict(k1=80.0, k2=2500.0)]
    before = mc.trace_count()
    res = stjax.sweep(lambda p: (plant, stjax.arm_super_twisting(arm, k1=p["k1"], k2=p["k2"])), points, task,
                      cosine_family, 20, key, chunk_size=16, devices=dev, **OPTS)
    assert mc.trace_count() - before <= 1  # one trace for the whole grid (0 if an earlier test compiled it)
    iae = [row["iae_sum.mean"] for row in res.table]
    assert len(set(iae)) == 3  # the gains did change the results
    # Plant-parameter grid (masses x 0.9, 1.0, 1.1): the same compiled function again.
    before = mc.trace_count()
    masses = [eqx.tree_at(lambda a: a.mass, arm, np.asarray(arm.mass) * f) for f in (0.9, 1.0, 1.1)]
    res = stjax.sweep(lambda a: (stjax.ManipulatorPlant(a), ctrl), masses, task, cosine_family, 20, key,
                      chunk_size=16, devices=dev, **OPTS)
    assert mc.trace_count() - before <= 1
    assert res.results[1].summary["metrics"]["iae_sum"]["mean"] != res.results[0].summary["metrics"]["iae_sum"]["mean"]


def test_failures_are_counted_by_reason_and_excluded(faulty_one_device):
    res = faulty_one_device
    keys = jax.vmap(lambda i: jax.random.split(jax.random.fold_in(jax.random.PRNGKey(5), i), 3)[1])(jnp.arange(N))
    u = np.asarray(jax.vmap(lambda k: jax.random.uniform(jax.random.split(k)[0]))(keys))
    n_nan, n_far = int(np.sum(u < 0.2)), int(np.sum((u >= 0.2) & (u < 0.4)))
    assert n_nan > 0 and n_far > 0
    s = res.summary
    assert s["failures"] == {"non-finite state": n_nan, "state left the bound": n_far, "lost_tracking": 0}
    assert s["n_failed"] == n_nan + n_far
    ok = res.status == 0
    assert np.all(np.isfinite(res.fail_time[~ok])) and np.all(np.isinf(res.fail_time[ok]))
    np.testing.assert_allclose(s["metrics"]["iae_sum"]["mean"], res.metrics["iae_sum"][ok].mean(0), rtol=1e-12)


@pytest.mark.parametrize("integrator, smooth, batched_plant", [("rk4", False, True), ("euler", True, False)])
def test_fast_path_agrees_with_simulate(loop, integrator, smooth, batched_plant):
    """The batch-minor fast path against vmap(simulate): 20 samples, per-realisation disturbances, true plants
    with perturbed masses and inertias, initial states off the reference. Off the reference, sign(sigma) is never
    decided by rounding (on it, sigma(0) is zero up to rounding and either path may kick either way)."""
    plant, _, task = loop
    arm = plant.arm
    ctrl = stjax.arm_super_twisting(arm, smooth_width=0.05 if smooth else None)
    keys = jax.random.split(jax.random.PRNGKey(6), 8)
    dist = jax.vmap(cosine_family)(keys)
    plants = jax.vmap(lambda k: stjax.ManipulatorPlant(stjax.perturb_arm(k, arm)))(keys) if batched_plant else plant
    x_ref = mc.default_initial_state(plant, task)
    x0 = jax.vmap(lambda k: stjax.sample_initial_state(k, x_ref, q_std=0.02))(keys) + jnp.r_[jnp.full(4, 0.01),
                                                                                             jnp.zeros(4)]
    kw = dict(x0=x0, in_axes=(0 if batched_plant else None, None, 0, 0), horizon=0.02, dt=1e-3, integrator=integrator)
    fast = stjax.simulate_batch(plants, ctrl, task, dist, backend="fast", **kw)
    ref = stjax.simulate_batch(plants, ctrl, task, dist, backend="generic", **kw)
    assert fast.metrics.keys() == ref.metrics.keys()
    for k in ref.metrics:
        np.testing.assert_allclose(fast.metrics[k], ref.metrics[k], rtol=1e-9, atol=1e-12, err_msg=k)
    np.testing.assert_allclose(fast.final_state, ref.final_state, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fast.final_cstate, ref.final_cstate, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(fast.status, ref.status)


def test_backend_choice_and_errors(loop):
    plant, ctrl, task = loop
    assert mc.resolve_backend(plant, ctrl, horizon=0.01, dt=1e-3) == "fast"
    assert mc.resolve_backend(plant, stjax.arm_pd_plus(plant.arm), horizon=0.01, dt=1e-3) == "generic"
    with pytest.raises(ValueError, match="not available"):
        mc.resolve_backend(plant, ctrl, "fast", controller_mode="continuous")
    with pytest.raises(ValueError, match="positive number"):
        stjax.monte_carlo(plant, ctrl, task, cosine_family, 0, jax.random.PRNGKey(0), **OPTS)
    with pytest.raises(ValueError, match="progress = 'loud': allowed: True, False"):
        stjax.monte_carlo(plant, ctrl, task, cosine_family, 4, jax.random.PRNGKey(0), **{**OPTS, "progress": "loud"})
    # Without the multi-host environment variables this is a no-op (several hosts cannot be tested here).
    env = {k: os.environ.pop(k) for k in ("JAX_COORDINATOR_ADDRESS", "STJAX_DISTRIBUTED") if k in os.environ}
    try:
        assert stjax.initialize_distributed() is False
    finally:
        os.environ.update(env)
