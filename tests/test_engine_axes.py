"""A controller batched in its gains only (``in_axes`` for the controller a pytree of 0 and None, as jax.vmap takes):
what the tuner hands the engines (stjax.tune.objective.design_axes), so that they keep one shared nominal model
(folded, and on the GPU kernel its first RK4 stage shared with the controller). The engines must give what the whole
batched controller gives (the general engine): the fast path and the interpreted kernel, in the slow group (their
compiles); the axes and the refusal of bad ones in the default group. The tuner's own tests run this path on the fast
path (tests/test_tune_api.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import engines
from stjax.engines._options import law_axes
from stjax.tune.objective import design_axes

KW = dict(horizon=0.02, dt=1e-3, transient_s=0.01)
B = 4


@pytest.fixture(scope="module")
def sweep(arm):
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, 1.2))
    task = stjax.arm_paper_task(arm)
    dist = jax.vmap(lambda k: stjax.random_phase_disturbance(k, 4))(jax.random.split(jax.random.PRNGKey(5), B))

    def build(d):
        return stjax.arm_super_twisting(arm, k1=d["k1"], k2=d["k2"], slope=d["slope"])

    designs = {"k1": jnp.linspace(40.0, 80.0, B)[:, None] * jnp.ones(4), "k2": jnp.full((B, 4), 1980.0),
               "slope": jnp.linspace(2.0, 6.0, B)[:, None] * jnp.ones(4)}
    axes = design_axes(build, jax.tree_util.tree_map(lambda v: v[0], designs))
    return plant, task, dist, build, designs, axes


def test_design_axes_batch_the_gains_only(sweep):
    plant, task, dist, build, designs, axes = sweep
    la = law_axes(jax.vmap(build, out_axes=axes)(designs), axes)
    assert not la.nominal
    assert la.gains == {"k1": True, "k2": True, "lam": False, "slope": True}
    assert law_axes(jax.vmap(build)(designs), 0) == (True, {"k1": True, "k2": True, "lam": True, "slope": True})


@pytest.fixture(scope="module")
def whole(sweep):
    plant, task, dist, build, designs, axes = sweep
    return stjax.simulate_batch(plant, jax.vmap(build)(designs), task, dist, in_axes=(None, 0, 0, None),
                                backend="generic", **KW)


def _part(sweep, backend, **extra):
    plant, task, dist, build, designs, axes = sweep
    return stjax.simulate_batch(plant, jax.vmap(build, out_axes=axes)(designs), task, dist,
                                in_axes=(None, axes, 0, None), backend=backend, **KW, **extra)


def _agree(part, whole):
    assert np.asarray(whole.metrics["saturation_fraction"]).max() > 0.1  # the limit acts
    np.testing.assert_allclose(part.final_state, whole.final_state, rtol=1e-9, atol=0)
    for k in whole.metrics:
        np.testing.assert_allclose(part.metrics[k], whole.metrics[k], rtol=1e-9, atol=1e-12, err_msg=k)
    np.testing.assert_array_equal(part.status, whole.status)


@pytest.mark.slow  # the general engine's and the fast path's compiles (~30 s of CPU)
def test_fast_path_with_a_shared_model_agrees_with_the_whole_batch(sweep, whole):
    _agree(_part(sweep, "fast"), whole)


@pytest.mark.slow  # the interpreted kernel's compile
def test_kernel_with_a_shared_model_agrees_with_the_whole_batch(sweep, whole):
    _agree(_part(sweep, "pallas", interpret=True, block=4), whole)


def test_bad_controller_axes_are_refused_in_one_line(sweep):
    plant, task, dist, build, designs, axes = sweep
    bad = jax.tree_util.tree_map(lambda a: 1 if a == 0 else a, axes, is_leaf=lambda v: v is None)
    with pytest.raises(ValueError, match="pytree of 0 and None"):
        engines.make_problem(plant, jax.vmap(build, out_axes=axes)(designs), task, dist, in_axes=(None, bad, 0, None),
                             **KW)
