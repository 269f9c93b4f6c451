"""The once-per-process float32 resolution warning (stjax._precision): it fires for a float32 batch whose late
error sits near float32's spacing of the joint angles, once, and never for float64 or for a loop whose errors are
far above it."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import _precision
from stjax._precision import EPS32, RESOLUTION_FACTOR, PrecisionWarning, warn_if_below_resolution


@pytest.fixture
def fresh():
    _precision._once["warned"] = False
    yield
    _precision._once["warned"] = False


def _batch(late, dtype, status=None):
    late = np.asarray(late, dtype)
    status = np.zeros(late.shape[0], np.int32) if status is None else np.asarray(status, np.int32)
    return stjax.Solution({"max_abs_error_after_transient": late}, status, np.full(late.shape[0], np.inf), None, None)


def test_warns_once_for_float32_near_resolution_only(fresh):
    small = np.full((8, 4), 0.1 * RESOLUTION_FACTOR * EPS32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails these four
        warn_if_below_resolution(_batch(small, np.float64))  # float64: never
        warn_if_below_resolution(_batch(np.full((8, 4), 10 * RESOLUTION_FACTOR * EPS32), np.float32))  # far above
        warn_if_below_resolution(_batch(np.full((8, 4), np.nan), np.float32))  # no sample after the transient
        # the failed realisations' metrics do not count: the valid ones are far above
        late = np.where(np.arange(8)[:, None] < 6, small, 1e-2)
        warn_if_below_resolution(_batch(late, np.float32, status=[1, 2, 1, 2, 1, 2, 0, 0]))
    sol = _batch(small, np.float32)
    with pytest.warns(PrecisionWarning, match="float32"):
        assert warn_if_below_resolution(sol) is sol
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_if_below_resolution(sol)  # once per process


@pytest.mark.slow  # two compilations of the fast path (float32 and float64)
def test_float32_run_of_a_tuned_design_warns_once(fresh, arm):
    """The tuned arm-st design of the library's default run (its float64 error after 0.1 s is below the threshold,
    checked): its float32 batch warns, once; the float64 batch does not."""
    k = dict(k1=jnp.asarray([27.64, 80.22, 106.46, 121.80]), k2=jnp.asarray([276.7, 2327.2, 4353.7, 5711.2]),
             slope=jnp.asarray([432.2, 481.3, 539.6, 540.8]))
    plant, task = stjax.ManipulatorPlant(arm, tau_max=jnp.full(4, 2.5)), stjax.arm_paper_task(arm)
    dist = jax.vmap(lambda key: stjax.random_phase_disturbance(key, 4))(jax.random.split(jax.random.PRNGKey(0), 4))
    x_ref = stjax.montecarlo.default_initial_state(plant, task)

    def run(dtype):
        cast = lambda t: jax.tree_util.tree_map(  # noqa: E731
            lambda a: a.astype(dtype) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else a, t)
        # x0 too: without one the engines compute in the default float type (float64 here)
        p, c, t, d, x0 = cast((plant, stjax.arm_super_twisting(arm, **k), task, dist, x_ref))
        return stjax.simulate_batch(p, c, t, d, x0=x0, horizon=0.2, dt=1e-3, transient_s=0.1, backend="fast")

    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        sol64 = run(jnp.float64)
    assert _precision.late_error_level(sol64.metrics, sol64.status) < RESOLUTION_FACTOR * EPS32
    with pytest.warns(PrecisionWarning):
        assert run(jnp.float32).metrics["iae_integral"].dtype == jnp.float32
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        run(jnp.float32)
