"""Tuning: parameterisations, estimators, the conditioned super-twisting law, the family's L (short horizons)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax.tune.estimators import robust_rows, zeroth_order_grad
from stjax.tune.params import (arm_st_from_raw, arm_st_to_raw, exponent_in_range, seeber_region,
                               seeber_region_inv)

L4 = np.array([104.8, 1725.9, 3819.3, 2337.6])


def test_seeber_region_holds_for_any_raw():
    raw = 30.0 * jax.random.normal(jax.random.PRNGKey(0), (2, 1000, 4))
    k1, k2 = seeber_region(raw[0], raw[1], L4)
    ok = np.asarray(stjax.seeber_horn_2017(k1, k2, L4))
    assert ok.all()
    lam = exponent_in_range(30 * raw[0])
    assert np.all((np.asarray(lam) > -0.5) & (np.asarray(lam) < 0))


def test_raw_round_trip_and_rejection():
    L = L4
    k1, k2, s = 1.5 * np.sqrt(2 * L), 2.2 * L, np.array([3.0, 6.0, 10.0, 20.0])
    d = arm_st_from_raw(arm_st_to_raw(k1, k2, s, L), jnp.asarray(L))
    np.testing.assert_allclose(d["k1"], k1, rtol=1e-10)
    np.testing.assert_allclose(d["k2"], k2, rtol=1e-10)
    np.testing.assert_allclose(d["surface_slope"], s, rtol=1e-10)
    with pytest.raises(ValueError, match="outside the Seeber-Horn region"):
        seeber_region_inv(63.0, 1980.0, 3819.3)  # the paper's k2 is below joint 3's family L


@pytest.mark.parametrize("kind", ["gaussian", "orthogonal"])
def test_zeroth_order_unbiased_on_quadratic(kind):
    A = jnp.array([[3.0, 0.5, 0.0], [0.5, 1.0, -0.2], [0.0, -0.2, 2.0]])
    b = jnp.array([1.0, -2.0, 0.5])
    f = lambda th: 0.5 * jnp.einsum("mi,ij,mj->m", th, A, th) + th @ b  # noqa: E731
    theta = jnp.array([0.3, -0.7, 1.1])
    keys = jax.random.split(jax.random.PRNGKey(1), 20000)
    gs = jax.vmap(lambda k: zeroth_order_grad(f, theta, k, sigma=0.5, n_pairs=4, kind=kind)[0])(keys)
    true = A @ theta + b
    se = gs.std(0) / np.sqrt(gs.shape[0])
    assert np.all(np.abs(gs.mean(0) - true) < 4 * se + 1e-12)
    # the standard error is small enough that a 5 % bias would have been seen
    assert np.all(4 * se < 0.05 * np.abs(true))
    if kind == "orthogonal":
        # one full orthogonal block (n_pairs = dim) on a quadratic: the exact gradient from every draw
        g3 = jax.vmap(lambda k: zeroth_order_grad(f, theta, k, sigma=0.5, n_pairs=3, kind=kind)[0])(keys[:64])
        np.testing.assert_allclose(g3, np.broadcast_to(true, g3.shape), rtol=1e-9, atol=1e-9)
        gauss = jax.vmap(lambda k: zeroth_order_grad(f, theta, k, sigma=0.5, n_pairs=4)[0])(keys)
        assert np.all(gs.std(0) < gauss.std(0))


def test_robust_rows_drops_exploding_rows():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(16, 3))
    J[3] = 1e30
    J[7, 1] = np.nan
    w = np.full(16, 1 / 16)
    g, _, dropped = robust_rows(jnp.asarray(J), jnp.asarray(w))
    keep = np.ones(16, bool)
    keep[[3, 7]] = False
    np.testing.assert_allclose(g, J[keep].mean(0), rtol=1e-12)
    assert float(dropped) == pytest.approx(2 / 16)


def test_random_phase_family_ranges():
    d = jax.vmap(lambda k: stjax.random_phase_disturbance(k, 4))(jax.random.split(jax.random.PRNGKey(0), 512))
    a, ph = np.asarray(d.amplitude), np.asarray(d.phase)
    assert a.min() >= 0 and a.max() <= 0.8 and a.max() > 0.75
    assert ph.min() >= 0 and ph.max() < 2 * np.pi and ph.max() > 6.0
    assert np.all(np.asarray(d.omega) == 2.0) and np.all(np.asarray(d.q_gain) == 0.5)
    assert np.all(np.asarray(d.qd_gain) == 0.2)


def test_family_L_worst_bounds_sampled_and_nominal(arm):
    task = stjax.arm_paper_task(arm)
    r = stjax.family_rate_bound(arm, task, n_times=191, n_samples=64)
    assert np.all(r["worst"] >= r["sampled"] * (1 - 1e-9))
    assert np.all(r["worst"] >= r["nominal"] * (1 - 1e-9))
    # the paper's own F: the largest per-joint rate along the reference, by an independent path (jvp of M^-1 F)
    F = stjax.arm_paper_disturbance(4)
    ts = jnp.linspace(0.0, 19.0, 191)
    refs = jax.vmap(lambda t: stjax.time_derivatives(task, t, 2))(ts)
    rates = jax.vmap(lambda t, x: stjax.arm_perturbation_derivative(arm, F, t, x[0], x[1], x[2]))(ts, refs)
    np.testing.assert_allclose(r["nominal"], np.abs(np.asarray(rates)).max(0), rtol=1e-10)


def _st_pair(arm, tau_max):
    plain = stjax.arm_super_twisting(arm)
    cond = stjax.arm_conditioned_st(arm, tau_max=np.full(4, tau_max))
    return plain, cond


def test_conditioned_st_is_plain_st_when_limit_far(arm):
    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, 1e6))
    F = stjax.arm_paper_disturbance(4)
    plain, cond = _st_pair(arm, 1e6)
    a = stjax.simulate(plant, plain, task, F, horizon=0.3, dt=1e-3)
    b = stjax.simulate(plant, cond, task, F, horizon=0.3, dt=1e-3)
    np.testing.assert_allclose(b.final_state, a.final_state, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b.final_cstate, a.final_cstate, rtol=1e-12, atol=1e-12)


def test_conditioned_st_integrator_follows_admissible_control(arm):
    task = stjax.arm_paper_task(arm)
    lim = 0.9
    _, cond = _st_pair(arm, lim)
    refs = stjax.time_derivatives(task, 0.0, 2)
    y = jnp.concatenate([refs[0] + jnp.array([0.0, 0.05, -0.05, 0.1]), refs[1]])
    z = jnp.array([0.0, 50.0, -80.0, 300.0])
    out = cond(z, 0.0, y, refs)
    assert np.any(np.abs(out.tau) > lim)  # the request saturates here
    surf = cond.surface
    s = surf.value(0.0, y, refs)
    u = -cond.k1 * stjax.sig(s, 0.5) + z
    tau_sat = jnp.clip(surf.torque(u, 0.0, y, refs), -lim, lim)
    M = stjax.mass_matrix(arm, y[:4])
    h = stjax.inverse_dynamics(arm, y[:4], y[4:], jnp.zeros(4))
    a = refs[2] + surf.slope * (refs[1] - y[4:])
    u_r = a - jnp.linalg.solve(M, tau_sat - h)
    np.testing.assert_allclose(surf.torque(u_r, 0.0, y, refs), tau_sat, atol=1e-9)  # u_r realises sat(tau)
    np.testing.assert_array_equal(np.sign(out.cstate_dot), -np.sign(np.asarray(z - u_r)))
    lo, hi = stjax.admissible_u_range(surf, u, y, refs, lim)
    assert np.all(np.asarray(lo) < np.asarray(hi))


@pytest.mark.slow  # 0.4 s horizon, 3 compiles; tests/test_engine_laws.py checks the same at 20 samples by default
def test_conditioned_st_fast_path_agrees_with_general_engine(arm):
    """The conditioned law on the CPU fast path (batch-minor, Cholesky) against vmap(simulate) (LU solve) at a
    limit where the conditioning acts: same states to rounding, and not the plain law's."""
    from stjax.tune.family import random_phase_disturbance

    lim = 1.2
    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, lim))
    dist = jax.vmap(lambda k: random_phase_disturbance(k, 4))(jax.random.split(jax.random.PRNGKey(3), 4))
    _, cond = _st_pair(arm, lim)
    run = lambda c, be: stjax.simulate_batch(plant, c, task, dist, horizon=0.4, dt=1e-3, backend=be,  # noqa: E731
                                             transient_s=0.2)
    gen, fast, plain = run(cond, "generic"), run(cond, "fast"), run(stjax.arm_super_twisting(arm), "fast")
    assert np.asarray(gen.metrics["saturation_fraction"]).max() > 0.01  # the limit is active
    np.testing.assert_allclose(fast.final_state, gen.final_state, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.final_cstate, gen.final_cstate, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast.metrics["iae_integral"], gen.metrics["iae_integral"], rtol=1e-9, atol=1e-12)
    assert np.abs(np.asarray(plain.final_cstate - fast.final_cstate)).max() > 1.0  # conditioning changed z


def test_pathwise_gradient_matches_central_differences(arm):
    """The forward-mode pathwise gradient of the tuning objective (smoothed law, robust row aggregation) against
    central finite differences of the same objective on the same realisations, at a short horizon where no
    realisation has left the sliding mode (no row dropped). The differences are of the objective's *values*, taken
    from the same compiled function's primal output at raw +- h e_i (one compile for both)."""
    from stjax.tune import FunctionParameterisation, Objective, TuningProblem
    from stjax.tune.objective import _controller
    from stjax.tune.tuner import pathwise_objective_grad

    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, 2.5))
    L = jnp.asarray(L4)
    param = FunctionParameterisation(("k1", "k2", "surface_slope"), lambda r: arm_st_from_raw(r, L),
                                     lambda p: arm_st_to_raw(p["k1"], p["k2"], p["surface_slope"], L4))
    raw = arm_st_to_raw(1.5 * np.sqrt(2 * L4), 2.2 * L4, np.array([20.0, 30.0, 40.0, 50.0]), L4)
    prob = TuningProblem(plant, task, lambda k: stjax.random_phase_disturbance(k, 4),
                         lambda p, smooth_width=None: _controller(arm, p, "st", plant.tau_max, smooth_width),
                         param.from_raw(raw), horizon=0.05, dt=1e-3, parameterisation=param, transient_s=0.025,
                         objective=Objective(saturation=0.0))
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    fn = jax.jit(lambda r: pathwise_objective_grad(prob, r, keys, jnp.asarray(0.05), 100.0))
    g, _, info = fn(raw)
    h = 1e-5
    E = np.eye(raw.shape[0]) * h
    fd = np.array([(float(fn(raw + e)[2]["objective"]) - float(fn(raw - e)[2]["objective"])) / (2 * h) for e in E])
    g = np.asarray(g)
    assert float(info["dropped"]) == 0.0
    assert np.all(np.abs(fd) > 0) and np.linalg.norm(fd) > 1e-3  # every coordinate moves the objective
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * np.linalg.norm(fd))
