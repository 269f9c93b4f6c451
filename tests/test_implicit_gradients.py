"""Pathwise gradients through the exact proper implicit super-twisting law against central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import implicit_st_step
from stjax.tune.params import arm_st_to_raw

L4 = np.array([104.8, 1725.9, 3819.3, 2337.6])


def test_scalar_implicit_loop_gradient_matches_central_differences():
    """The scalar channel x[k+1] = x + T (u + w) under stjax.implicit_st_step, with a Lipschitz disturbance: the
    forward-mode derivative of sum |x| + the input's total variation wrt (log k1, log k2) equals central differences
    of the same function (the law's input is continuous in x, so the loop is piecewise smooth in the gains, and the
    cost has no relay step to hide)."""
    T, n = 1e-3, 400
    t = jnp.arange(n) * T
    w = 0.8 * jnp.sin(7.0 * t) + 0.3 * jnp.cos(23.0 * t + 0.4)

    def cost(theta):
        k1, k2 = jnp.exp(theta[0]), jnp.exp(theta[1])

        def step(c, wk):
            x, v = c
            u, v1 = implicit_st_step(x, v, k1, k2, T)
            return (x + T * (u + wk), v1), (x, u)

        _, (xs, us) = jax.lax.scan(step, (jnp.asarray(0.05), jnp.asarray(0.0)), w)
        return jnp.sum(jnp.abs(xs)) * T + jnp.sum(jnp.abs(jnp.diff(us))) * 1e-3

    theta = jnp.log(jnp.array([12.0, 40.0]))
    g = np.asarray(jax.jit(jax.jacfwd(cost))(theta))
    h = 1e-6
    E = h * jnp.eye(2)
    f = np.asarray(jax.jit(jax.vmap(cost))(jnp.concatenate([theta + E, theta - E])))
    fd = (f[:2] - f[2:]) / (2 * h)
    assert np.all(np.abs(fd) > 1e-4)  # both gains move the cost
    np.testing.assert_allclose(g, fd, rtol=1e-4)


@pytest.mark.slow
def test_arm_ist_pathwise_is_the_exact_law_gradient():
    """On the arm, the tuner's pathwise estimate for the implicit law: the smoothing width the tuner passes is ignored
    (the same gradient as with none), and it equals central differences of the exact loop's objective on the same
    realisations (short horizon, 2 realisations, certified raw coordinates)."""
    from stjax.tune import FunctionParameterisation, Objective, TuningProblem
    from stjax.tune.objective import _controller
    from stjax.tune.params import arm_st_from_raw
    from stjax.tune.tuner import pathwise_objective_grad

    arm = stjax.anthropomorphic_arm()
    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, 2.5))
    L = jnp.asarray(L4)
    param = FunctionParameterisation(("k1", "k2", "surface_slope"), lambda r: arm_st_from_raw(r, L),
                                     lambda p: arm_st_to_raw(p["k1"], p["k2"], p["surface_slope"], L4))
    raw = jnp.asarray(arm_st_to_raw(1.5 * np.sqrt(2 * L4), 2.2 * L4, np.array([20.0, 30.0, 40.0, 50.0]), L4))
    prob = TuningProblem(plant, task, lambda k: stjax.random_phase_disturbance(k, 4),
                         lambda p, smooth_width=None: _controller(arm, p, "ist", plant.tau_max, smooth_width),
                         param.from_raw(raw), horizon=0.05, dt=1e-3, parameterisation=param, transient_s=0.025,
                         objective=Objective(saturation=0.0))
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    exact = jax.jit(lambda r: pathwise_objective_grad(prob, r, keys, None))
    g, _, info = exact(raw)
    g_w, _, _ = jax.jit(lambda r: pathwise_objective_grad(prob, r, keys, jnp.asarray(0.05)))(raw)
    np.testing.assert_array_equal(np.asarray(g_w), np.asarray(g))
    h = 1e-5
    fd = np.array([(float(exact(raw + e)[2]["objective"]) - float(exact(raw - e)[2]["objective"])) / (2 * h)
                   for e in np.eye(raw.shape[0]) * h])
    assert float(info["dropped"]) == 0.0
    assert np.linalg.norm(fd) > 1e-3
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-4, atol=1e-6 * np.linalg.norm(fd))
