"""The overload family (stjax.random_overload_disturbance, stjax.LoadPulse) and windup through a load pulse."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax

LIM = 1.6


_family = jax.jit(jax.vmap(lambda k: stjax.random_overload_disturbance(k, 4, tau_max=LIM)))


def _batch(n=128, seed=3):
    return _family(jax.random.split(jax.random.PRNGKey(seed), n))


def test_overload_family_is_a_function_of_the_key_and_draws_in_its_ranges():
    d1, d2, other = _batch(), _batch(), _batch(seed=4)
    for a, b in zip(jax.tree_util.tree_leaves(d1), jax.tree_util.tree_leaves(d2)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.array_equal(np.asarray(d1.t_start), np.asarray(other.t_start))
    amp = np.abs(np.asarray(d1.amplitude))
    assert ((amp > 0).sum(1) == 1).all()  # one joint per realisation
    assert len(set(np.argmax(amp, 1))) == 4 and {-1.0, 1.0} <= set(np.sign(np.asarray(d1.amplitude)).ravel())
    excess = amp.max(1) - LIM
    assert (excess >= 0.05).all() and (excess <= 0.25).all()
    for x, (lo, hi) in ((d1.t_start, (1.0, 2.0)), (d1.duration, (0.3, 1.0))):
        assert (np.asarray(x) >= lo).all() and (np.asarray(x) <= hi).all()
    with pytest.raises(ValueError, match="a step has no rate bound"):
        stjax.random_overload_disturbance(jax.random.PRNGKey(0), tau_max=LIM, ramp=0.0)


def test_overload_samples_respect_their_bounds_and_exceed_the_limit_on_the_plateau():
    d = _batch()
    n = d.t_start.shape[0]
    u = jnp.linspace(0.0, 1.0, 2001)
    w0, w1 = d.window
    ts = w0[:, None] - 0.05 + u[None, :] * (w1 - w0 + 0.1)[:, None]  # (n, 2001): the window and 50 ms either side
    q, qd = jax.random.normal(jax.random.PRNGKey(1), (2, n, 4)) * jnp.array([2.0, 10.0])[:, None, None]

    def at(di, t, qi, qdi):
        return jax.vmap(lambda s: di(s, qi, qdi))(t), jax.vmap(di.pulse)(t), jax.vmap(di.profile)(t)

    F, P, p = jax.jit(jax.vmap(at))(d, ts, q, qd)
    assert (np.abs(np.asarray(F)) <= np.asarray(d.bound)[:, None, :] + 1e-12).all()
    plateau = (ts >= d.t_start[:, None]) & (ts <= d.t_end[:, None])
    outside = (ts <= w0[:, None]) | (ts >= w1[:, None])
    peak = np.abs(np.asarray(P)).max(-1)
    assert (peak[np.asarray(plateau)] > LIM + 0.05 - 1e-12).all()  # beyond the limit for the whole duration
    assert (np.asarray(p)[np.asarray(outside)] == 0.0).all() and (np.asarray(p)[np.asarray(plateau)] == 1.0).all()
    # The rate bound of the ramped edges: finite differences stay below it and reach it (tight, not loose).
    rate = np.abs(np.diff(np.asarray(P), axis=1)) / np.diff(np.asarray(ts), axis=1)[:, :, None]
    bound = np.asarray(jax.vmap(lambda di: di.rate_bound)(d)).max(-1)
    assert (rate.max((1, 2)) <= bound * (1 + 1e-9)).all() and (rate.max((1, 2)) >= 0.99 * bound).all()


@pytest.mark.slow
def test_conditioned_integrator_stays_bounded_through_a_pulse_while_the_plain_one_winds_up():
    # One realisation on the arm: 1.8 N m on joint 1 (no gravity there) against a 1.6 N m limit from 0.2 s to 0.7 s,
    # the paper's gains; the integrators at the end of the plateau.
    arm = stjax.anthropomorphic_arm()
    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, LIM))
    z4 = np.zeros(4)
    base = stjax.CosineStateDisturbance(z4, z4, z4, z4, z4)
    d = stjax.LoadPulse(base, jnp.array([LIM + 0.2, 0.0, 0.0, 0.0]), jnp.asarray(0.2), jnp.asarray(0.5),
                        jnp.asarray(0.02))
    z = {}
    laws = (("plain", stjax.arm_super_twisting(arm)), ("conditioned", stjax.arm_conditioned_st(arm, tau_max=LIM)))
    for name, c in laws:
        sol = stjax.simulate(plant, c, task, d, horizon=0.7, dt=1e-3, transient_s=0.1)
        assert float(sol.metrics["saturation_fraction"][0]) > 0.6  # the actuator is overloaded on joint 1
        z[name] = abs(float(sol.final_cstate[0]))
    k2, T = 1980.0, 0.5
    assert z["plain"] > 0.9 * k2 * T  # winds up at almost the relay's full rate
    assert z["conditioned"] < 0.2 * z["plain"]


@pytest.mark.slow
def test_fast_path_and_kernel_run_the_overload_family_as_the_general_engine():
    # The fast path evaluates a LoadPulse through its per-realisation call of the disturbance; the GPU kernel (here
    # interpreted) by its closed form (PulseForm), with the window metrics in its registers.
    arm = stjax.anthropomorphic_arm()
    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, LIM))
    keys = jax.random.split(jax.random.PRNGKey(5), 4)
    d = jax.vmap(lambda k: stjax.random_overload_disturbance(k, tau_max=LIM, start=(0.05, 0.1), duration=(0.1, 0.2)))(
        keys)
    c = stjax.arm_super_twisting(arm)
    sols = [stjax.simulate_batch(plant, c, task, d, horizon=0.3, dt=1e-3, backend=b, transient_s=0.1,
                                 **({"interpret": True} if b == "pallas" else {})) for b in ("generic", "fast", "pallas")]
    assert float(np.asarray(sols[0].metrics["saturation_fraction"]).max()) > 0.3  # the pulse overloads
    x0 = np.asarray(sols[0].final_state)
    for sol in sols[1:]:
        np.testing.assert_allclose(np.asarray(sol.final_state), x0, rtol=0, atol=1e-9 * np.abs(x0).max())
        np.testing.assert_allclose(np.asarray(sol.metrics["iae_integral"]),
                                   np.asarray(sols[0].metrics["iae_integral"]), rtol=1e-9)
        # The window metrics (stjax.metrics, window_*) and the excused loss of track agree as well.
        for k in ("window_peak_error_after", "window_peak_error_during", "window_iae_from",
                  "window_saturation_fraction", "window_recovery_time", "window_recovery_time_to_bound"):
            np.testing.assert_allclose(np.asarray(sol.metrics[k]), np.asarray(sols[0].metrics[k]), rtol=1e-9,
                                       atol=1e-12, err_msg=k)
        np.testing.assert_array_equal(np.asarray(sol.status), np.asarray(sols[0].status))


@pytest.mark.slow
def test_kernel_tangents_through_a_pulse_from_the_default_start_match_the_general_engine():
    # From the default start (on the reference: sigma = 0 exactly at t0) the kernel's sqrt form of sig(s, 1/2) once
    # gave NaN tangents; with the pulse's closed form and window metrics in the kernel, jvp wrt k2 against the
    # general engine's.
    arm = stjax.anthropomorphic_arm()
    task = stjax.arm_paper_task(arm)
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, LIM))
    d = jax.vmap(lambda k: stjax.random_overload_disturbance(k, tau_max=LIM, start=(0.05, 0.1), duration=(0.05, 0.1)))(
        jax.random.split(jax.random.PRNGKey(5), 2))
    k1, slope = np.array([23.4, 79.9, 103.7, 118.2]), np.array([718.3, 497.4, 505.0, 543.1])

    def f(k2, backend):
        c = stjax.arm_conditioned_st(arm, k1=k1, k2=k2, slope=slope, tau_max=LIM)
        s = stjax.simulate_batch(plant, c, task, d, horizon=0.2, dt=1e-3, backend=backend, transient_s=0.05,
                                 **({"interpret": True} if backend == "pallas" else {}))
        return jnp.stack([s.metrics["window_iae_from"].sum(-1).mean(), s.metrics["iae_integral"].sum(-1).mean()])

    k2 = jnp.array([258.5, 2351.7, 4317.9, 5449.3])
    (v_g, t_g), (v_k, t_k) = (jax.jvp(lambda k: f(k, b), (k2,), (jnp.ones(4),)) for b in ("generic", "pallas"))
    np.testing.assert_allclose(v_k, v_g, rtol=1e-10)
    assert np.all(np.abs(np.asarray(t_g)) > 0)
    np.testing.assert_allclose(t_k, t_g, rtol=1e-8)
