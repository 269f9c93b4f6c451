"""Forward-mode tangents through the GPU kernel (a custom_jvp whose rule runs a tangent kernel: the loop's jvp inside
the kernel), run through Pallas's interpreter on the CPU, against the general engine's and the fast path's tangents.

Kept short (20 RK4 samples, 4 realisations): each engine's tangent program is compiled once.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax

pytestmark = pytest.mark.slow  # two interpreted tangent kernels (~95 s of CPU): `pytest -m slow`


@pytest.fixture(scope="module")
def mean_iae(loop):
    """Mean total IAE of a batch that tracks (the paper's gains, small initial offsets) as a function of
    (k1, k2, slope), per engine."""
    plant, _, task = loop
    arm = plant.arm
    keys = jax.random.split(jax.random.PRNGKey(6), 4)
    dist = jax.vmap(lambda k: stjax.random_cosine_disturbance(k, 4))(keys)
    x_ref = stjax.montecarlo.default_initial_state(plant, task)
    x0 = jax.vmap(lambda k: stjax.sample_initial_state(k, x_ref, q_std=0.02))(keys)
    kw = dict(x0=x0, in_axes=(None, None, 0, 0), horizon=0.02, dt=1e-3)

    def f(gains, backend, **extra):
        k1, k2, slope = gains
        c = stjax.arm_super_twisting(arm, k1=k1, k2=k2, slope=slope)
        sol = stjax.simulate_batch(plant, c, task, dist, backend=backend, **kw, **extra)
        return jnp.mean(jnp.sum(sol.metrics["iae_integral"], -1))

    return f


G0 = jnp.array([63.0, 1980.0, 2.9])


def test_kernel_jvp_agrees_with_the_general_engine(mean_iae):
    d = jnp.array([0.3, 1.0, 0.05])
    v_k, t_k = jax.jvp(lambda g: mean_iae(g, "pallas", interpret=True, block=4), (G0,), (d,))
    v_g, t_g = jax.jvp(lambda g: mean_iae(g, "generic"), (G0,), (d,))
    np.testing.assert_allclose(v_k, v_g, rtol=1e-10)
    assert abs(float(t_g)) > 0
    np.testing.assert_allclose(t_k, t_g, rtol=1e-8)


def test_kernel_jacfwd_agrees_with_the_fast_path(mean_iae):
    """jax.jacfwd over the three gains (a vmap of the tangent rule: the primal stays unbatched)."""
    J_k = jax.jacfwd(lambda g: mean_iae(g, "pallas", interpret=True, block=4))(G0)
    J_f = jax.jacfwd(lambda g: mean_iae(g, "fast"))(G0)
    assert np.all(np.abs(np.asarray(J_f)) > 0)
    np.testing.assert_allclose(J_k, J_f, rtol=1e-8)
