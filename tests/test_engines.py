"""The three engines behind one interface: the fast path and the (interpreted) kernel pinned against the general
engine on a fixed batch; the loss-of-tracking status computed alike by all three; empty after-transient windows."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import engines


def cosine_family(key):
    return stjax.random_cosine_disturbance(key, 4)


@pytest.fixture(scope="module")
def batch(loop):
    plant, ctrl, task = loop
    keys = jax.random.split(jax.random.PRNGKey(13), 8)
    dist = jax.vmap(cosine_family)(keys)
    x_ref = stjax.montecarlo.default_initial_state(plant, task)
    x0 = jax.vmap(lambda k: stjax.sample_initial_state(k, x_ref, q_std=0.03))(keys)
    return plant, ctrl, task, dist, x0


KW = dict(in_axes=(None, None, 0, 0), horizon=0.02, dt=1e-3, integrator="euler", transient_s=0.005,
          lost_tracking_bound=0.065)


@pytest.fixture(scope="module")
def three(batch):
    plant, ctrl, task, dist, x0 = batch
    return {b: stjax.simulate_batch(plant, ctrl, task, dist, x0=x0, backend=b, **KW, **extra)
            for b, extra in (("generic", {}), ("fast", {}), ("pallas", dict(interpret=True, block=8)))}


def test_engines_agree_with_the_general_engine(three):
    """The fast path and the kernel against vmap(simulate) on one fixed batch (same tolerances as the engines'
    own tests: the same mathematics in another order of operations)."""
    ref = three["generic"]
    for name in ("fast", "pallas"):
        out = three[name]
        assert out.metrics.keys() == ref.metrics.keys()
        for k in ref.metrics:
            np.testing.assert_allclose(out.metrics[k], ref.metrics[k], rtol=1e-9, atol=1e-12, err_msg=(name, k))
        np.testing.assert_allclose(out.final_state, ref.final_state, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(out.status, ref.status)
        np.testing.assert_allclose(out.fail_time, ref.fail_time, rtol=1e-12)


def test_lost_tracking_status_in_every_engine(three):
    """A realisation is lost_tracking exactly when |e| after the transient exceeded the bound on some joint, at
    the first such sample; status ok never has max_abs_error_after_transient above the bound; the realisation is
    not frozen (its metrics cover the whole horizon)."""
    lost_code = [c for c, n in stjax.STATUS_NAMES.items() if n == "lost_tracking"][0]
    for name, sol in three.items():
        worst = np.max(np.asarray(sol.metrics["max_abs_error_after_transient"]), axis=-1)
        status = np.asarray(sol.status)
        assert np.all(worst[status == 0] <= KW["lost_tracking_bound"]), name
        np.testing.assert_array_equal(status == lost_code, worst > KW["lost_tracking_bound"], err_msg=name)
        assert 0 < np.sum(status == lost_code) < status.size, name  # the batch has both kinds
        ft = np.asarray(sol.fail_time)
        assert np.all(ft[status == lost_code] >= KW["transient_s"]) and np.all(np.isinf(ft[status == 0]))
        np.testing.assert_array_equal(np.asarray(sol.metrics["n_samples"]), 20)  # not frozen


def test_integrator_bound_flags_lost_tracking(batch):
    plant, ctrl, task, dist, x0 = batch
    kw = dict(KW, lost_tracking_bound=np.inf, integrator_bound=1e-9)
    for b, extra in (("generic", {}), ("fast", {})):
        sol = stjax.simulate_batch(plant, ctrl, task, dist, x0=x0, backend=b, **kw, **extra)
        assert np.all(np.asarray(sol.status) == 3), b


def test_monte_carlo_counts_lost_tracking(loop):
    plant, ctrl, task = loop
    res = stjax.monte_carlo(plant, ctrl, task, cosine_family, 16, jax.random.PRNGKey(2), chunk_size=16,
                            devices=jax.devices()[:1], progress=False, horizon=0.01, dt=1e-3, integrator="euler",
                            transient_s=0.002, lost_tracking_bound=1e-9,
                            initial_state_fn=lambda k, x: stjax.sample_initial_state(k, x, q_std=0.01))
    s = res.summary
    assert s["failures"]["lost_tracking"] == 16 == s["n_failed"] == s["n_lost_tracking"]
    assert s["lost_tracking_rate"] == 1.0
    assert "iae_sum" in s["metrics"]  # completed realisations are aggregated


def test_lost_tracking_run_goes_on_and_is_not_frozen(loop):
    """A realisation that loses track keeps being simulated (its fail_time is when it lost track); only failures
    freeze: stjax.frozen_time gives inf for it and the failure time for a failure."""
    plant, ctrl, task = loop
    sol = stjax.simulate(plant, ctrl, task, horizon=0.01, dt=1e-3, integrator="euler", transient_s=0.002,
                         lost_tracking_bound=1e-12, record_every=1,
                         x0=stjax.montecarlo.default_initial_state(plant, task) + jnp.r_[jnp.full(4, 0.01), jnp.zeros(4)])
    assert stjax.STATUS_NAMES[int(sol.status)] == "lost_tracking" and float(sol.fail_time) == pytest.approx(0.002)
    q, t = np.asarray(sol.trajectory["q"]), np.asarray(sol.trajectory["t"])
    assert np.all(np.abs(np.diff(q[t > 0.003], axis=0)).max(axis=1) > 0)  # still moving after it lost track
    assert stjax.frozen_time(sol.status, sol.fail_time) == np.inf
    status = np.array([stjax.Status.OK, stjax.Status.NONFINITE, stjax.Status.BOUND, stjax.Status.LOST_TRACKING])
    np.testing.assert_array_equal(stjax.frozen_time(status, [np.inf, 1.0, 2.0, 3.0]), [np.inf, 1.0, 2.0, np.inf])


def test_empty_after_transient_window_is_nan_with_a_warning(loop):
    plant, ctrl, task = loop
    with pytest.warns(RuntimeWarning, match=r"transient_s = 5 s .* horizon 0.003 s"):
        sol = stjax.simulate(plant, ctrl, task, horizon=0.003, dt=1e-3, integrator="euler")
    assert np.all(np.isnan(np.asarray(sol.metrics["max_abs_error_after_transient"])))
    assert np.all(np.isnan(np.asarray(sol.metrics["max_workspace_error_after_transient"])))
    assert np.all(np.isfinite(np.asarray(sol.metrics["max_abs_error"])))


def test_problem_and_engine_selection(loop):
    plant, ctrl, task = loop
    p = engines.make_problem(plant, ctrl, task, None, batch_size=4, horizon=0.01, dt=1e-3)
    assert engines.select_engine(p) == "fast"
    assert engines.select_engine(p, prefer_kernel=True) == "pallas"
    pd = engines.make_problem(plant, stjax.arm_pd_plus(plant.arm), task, None, batch_size=4, horizon=0.01, dt=1e-3)
    ok, why = engines.ENGINES["fast"].supported(pd)
    assert not ok and "PDPlus" in why and engines.select_engine(pd) == "generic"
    with pytest.raises(ValueError, match="backend='pallas' is not available.*PDPlus"):
        engines.select_engine(pd, "pallas")


@pytest.mark.slow  # three engines over the full default start (~33 s of CPU): `pytest -m slow`
def test_default_start_is_exactly_on_the_reference(loop):
    """Without x0 every engine starts from the first row of the reference table its loop reads: sigma(0) = 0
    exactly, so the super-twisting integrator does not move in the first step (it moved by +-k2 dt when the start
    and the table were evaluated by different paths and sigma(0) came out as +-1e-18)."""
    plant, ctrl, task = loop
    sol = stjax.simulate(plant, ctrl, task, horizon=0.002, dt=1e-3, integrator="euler", record_every=1)
    np.testing.assert_array_equal(np.asarray(sol.trajectory["sigma"][0]), 0.0)
    kw = dict(in_axes=(None, None, 0, None), horizon=0.001, dt=1e-3, integrator="euler")
    dist = jax.vmap(lambda k: stjax.random_cosine_disturbance(k, 4))(jax.random.split(jax.random.PRNGKey(0), 2))
    for b, extra in (("generic", {}), ("fast", {}), ("pallas", dict(interpret=True, block=2))):
        out = stjax.simulate_batch(plant, ctrl, task, dist, backend=b, **kw, **extra)
        np.testing.assert_array_equal(np.asarray(out.final_cstate), 0.0, err_msg=b)
