"""The proper implicit super-twisting law and its conditioned form (Seeber & Andritsch, Automatica 173 (2025) 112027):
the closed form against the implicit equations solved independently, the sampled-loop accuracy claims on the scalar
channel, gradients, the arm and exoskeleton controllers on the general engine, the engines' routing, the certificate
and the tuner's parameterisation."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import implicit_st_step
from stjax.simulate import default_initial_state

# ---------------------------------------------------------------------------------------------------------------------
# the scalar channel x[k+1] = x[k] + T sat(u[k]) + T w[k]


def explicit_euler_step(x, v, k1, k2, T):
    """Explicit Euler super-twisting (the literature's section 1; what stjax's sampled ST computes)."""
    return v - k1 * jnp.sign(x) * jnp.sqrt(jnp.abs(x)), v - T * k2 * jnp.sign(x)


def plain_saturated_step(x, v, k1, k2, T, U):
    """The implicit law with its input clipped but its integrator unaware of the clip (what winds up)."""
    u, v_next = implicit_st_step(x, v, k1, k2, T)
    return jnp.clip(u, -U, U), v_next


@jax.jit
def _rollout_all(x0, w, k1, k2, T, U):
    """Rollouts of the implicit, explicit, conditioned-implicit and plain-saturated laws: ``(x, v)`` per step."""

    def run(law):
        def body(c, wk):
            x, v = c
            u, v_next = law(x, v)
            return (x + T * u + T * wk, v_next), (x, v)

        return jax.lax.scan(body, (jnp.asarray(x0, w.dtype), jnp.zeros((), w.dtype)), w)[1]

    return {
        "implicit": run(lambda x, v: implicit_st_step(x, v, k1, k2, T)),
        "explicit": run(lambda x, v: explicit_euler_step(x, v, k1, k2, T)),
        "conditioned": run(lambda x, v: implicit_st_step(x, v, k1, k2, T, U)),
        "plain_saturated": run(lambda x, v: plain_saturated_step(x, v, k1, k2, T, U)),
    }


def rollouts(w, x0=0.5, k1=1.5, k2=1.1, T=0.01, U=1e9):
    out = _rollout_all(x0, jnp.asarray(w, jnp.float64), k1, k2, T, U)
    return {k: (np.asarray(x), np.asarray(v)) for k, (x, v) in out.items()}


# Gains of the arm paper's rule for L = 1 (k1 = 1.5 sqrt(L), k2 = 1.1 L): inside eq. 15's region.
L1, K1, K2, T1, N1 = 1.0, 1.5, 1.1, 0.01, 3000


def bisect_implicit(x, v, k1, k2, T, iters=200):
    """The implicit equations (eqs. 11a/12) solved in NumPy without the closed form: ``z = x - T k1 |z|^(1/2) xi -
    T^2 k2 xi`` with ``xi in Sgn(z)``. For ``|x| <= k2 T^2`` the solution is ``z = 0``, ``xi = x / (k2 T^2)``;
    otherwise ``xi = sign(x)`` and ``r = |z|^(1/2)`` solves ``r^2 + T k1 r + T^2 k2 = |x|`` (bisection on
    ``[0, sqrt|x|]``). Returns ``(u, v_next, z)``."""
    x, v, k1, k2, T = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (x, v, k1, k2, T)))
    ax = np.abs(x)
    lo, hi = np.zeros_like(ax), np.sqrt(ax)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        f = mid * mid + T * k1 * mid + T * T * k2 - ax
        lo, hi = np.where(f > 0, lo, mid), np.where(f > 0, mid, hi)
    r = 0.5 * (lo + hi)
    inner = ax <= k2 * T * T
    xi = np.where(inner, x / (k2 * T * T), np.sign(x))
    z = np.where(inner, 0.0, np.sign(x) * r * r)
    v_next = v - T * k2 * xi
    u = -k1 * np.sqrt(np.abs(z)) * xi + 2 * v_next - v
    return u, v_next, z


def random_channel_inputs(rng, n=4000):
    x = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-9, 1, n)
    x[:5] = 0.0
    v = rng.normal(size=n) * 3
    k1 = rng.uniform(0.3, 6.0, n)  # Lam = k2 - k1^2 / 4 of both signs
    k2 = rng.uniform(0.3, 6.0, n)
    T = 10.0 ** rng.uniform(-3.5, -0.5, n)
    return x, v, k1, k2, T


def test_closed_form_satisfies_the_implicit_equations(rng):
    x, v, k1, k2, T = random_channel_inputs(rng)
    u, v_next = (np.asarray(a) for a in jax.jit(implicit_st_step)(x, v, k1, k2, T))
    assert np.mean(np.abs(x) <= k2 * T * T) > 0.2 and np.mean(np.abs(x) > k2 * T * T) > 0.2  # both branches
    # The implicit equations evaluated at the closed form's (u, v_next): xi and z recovered from them.
    xi = (v - v_next) / (T * k2)
    z = x + T * (u - v_next)
    scale = np.abs(x) + T * (np.abs(u) + np.abs(v_next)) + 1e-300
    tol_xi = 1e-12 + 1e-15 * (np.abs(v) + np.abs(v_next)) / (T * k2)  # the rounding of v - v_next
    assert np.all(np.abs(xi) <= 1 + tol_xi)
    big = np.abs(z) > 1e-9 * scale
    assert np.all(np.abs(xi - np.sign(z))[big] <= tol_xi[big])  # xi in Sgn(z)
    # u = -k1 |z|^(1/2) xi + 2 v_next - v; where |z| is tiny its square root amplifies the rounding of z, so the
    # residual is taken where that is well conditioned (everywhere else the bisection comparison below applies).
    ok = np.abs(z) > 1e-6 * scale
    resid = u - (-k1 * np.sqrt(np.abs(z)) * xi + 2 * v_next - v)
    assert ok.mean() > 0.2
    assert np.max((np.abs(resid) / (np.abs(u) + np.abs(v) + k1 * np.sqrt(np.abs(x))))[ok]) < 1e-10
    # Against the independent bisection solution.
    ub, vb, zb = bisect_implicit(x, v, k1, k2, T)
    np.testing.assert_allclose(v_next, vb, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(u, ub, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(z, zb, rtol=0, atol=1e-9 * np.max(scale))


def test_outer_branch_is_explicit_euler_at_k1_two_sqrt_k2(rng):
    n = 2000
    k2 = rng.uniform(0.3, 6.0, n)
    T = 10.0 ** rng.uniform(-3.5, -0.5, n)
    x = rng.choice([-1.0, 1.0], n) * k2 * T * T * 10.0 ** rng.uniform(0.01, 6, n)  # |x| > k2 T^2: outer
    v = rng.normal(size=n)
    k1 = 2 * np.sqrt(k2)  # Lam = 0
    ui, vi = (np.asarray(a) for a in implicit_st_step(x, v, k1, k2, T))
    ue, ve = (np.asarray(a) for a in explicit_euler_step(x, v, k1, k2, T))
    np.testing.assert_allclose(ui, ue, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vi, ve, rtol=1e-13, atol=1e-13)
    # ... and only there: with another k1 (Lam != 0) the outer input differs by about 2 |Lam| T; in the inner branch
    # the law is deadbeat, not a relay step.
    ui2, _ = (np.asarray(a) for a in implicit_st_step(x, v, 1.5 * np.sqrt(k2), k2, T))
    ue2, _ = (np.asarray(a) for a in explicit_euler_step(x, v, 1.5 * np.sqrt(k2), k2, T))
    assert np.median(np.abs(ui2 - ue2) / (2 * np.abs(k2 - 2.25 * k2 / 4) * T)) > 0.5
    xin = 0.5 * k2 * T * T
    _, vin = (np.asarray(a) for a in implicit_st_step(xin, v, k1, k2, T))
    np.testing.assert_allclose(vin, v - xin / T, rtol=1e-12, atol=1e-15)
    assert np.all(np.abs(vin - (v - T * k2)) > 0.4 * T * k2)


def test_constant_disturbance_gives_sigma_zero_after_finitely_many_steps():
    runs = rollouts(np.full(N1, 0.7), k1=K1, k2=K2, T=T1)
    x, v = runs["implicit"]
    off = np.nonzero(np.abs(x) > 1e-15)[0]
    assert off.max() < 500, off.max()  # measured: |x| <= 1e-15 from step 134 on (x0 = 0.5, w = 0.7)
    np.testing.assert_allclose(v[-100:], -0.7, rtol=1e-14)  # v[k] = -w
    # The explicit law chatters at the scale of its relay step T k2, whatever sigma (measured 9.8e-5 late).
    xe, _ = runs["explicit"]
    assert np.max(np.abs(xe[-500:])) > 0.3 * K2 * T1 * T1


def test_ramp_disturbance_gives_rho_T_squared():
    rho = 0.8  # |w'| = rho <= L
    w = rho * T1 * (np.arange(N1) + 0.5)  # the sample averages of w(t) = rho t
    x, v = rollouts(w, k1=K1, k2=K2, T=T1)["implicit"]
    np.testing.assert_allclose(x[-1000:], rho * T1**2, rtol=1e-9)  # measured: within 1.1e-12 relative
    np.testing.assert_allclose(v[-1000:], -w[-1002:-2], rtol=1e-12)  # v[k] = -w[k-2]


def test_random_lipschitz_disturbance_stays_within_L_T_squared_late(rng):
    w = np.cumsum(L1 * T1 * rng.uniform(-1.0, 1.0, N1))  # |w[k+1] - w[k]| <= L T
    runs = rollouts(w, k1=K1, k2=K2, T=T1)
    x, v = runs["implicit"]
    late = np.abs(x[-2000:]).max()
    assert late <= L1 * T1**2 * (1 + 1e-9)
    assert late > 0.5 * L1 * T1**2  # the bound is attained (measured 0.9995 L T^2): the check is not vacuous
    np.testing.assert_allclose(x[-2000:], T1 * (w[-2001:-1] - w[-2002:-2]), atol=1e-14)  # x[k] = T (w[k-1] - w[k-2])
    xe, _ = runs["explicit"]
    assert np.abs(xe[-2000:]).max() > 2 * L1 * T1**2  # the explicit law does not meet it (measured 3.2 L T^2)


def test_conditioned_form_without_saturation_equals_the_plain_law(rng):
    x, v, k1, k2, T = random_channel_inputs(rng)
    u, vn = (np.asarray(a) for a in implicit_st_step(x, v, k1, k2, T))
    uc, vc = (np.asarray(a) for a in implicit_st_step(x, v, k1, k2, T, U=1e9))
    np.testing.assert_array_equal(uc, u)
    np.testing.assert_allclose(vc, vn, rtol=1e-12, atol=1e-12)
    # With saturation: the applied input is clipped and the integrator moves at most T k2 towards it (eq. 18).
    U = 0.5
    uc, vc = (np.asarray(a) for a in implicit_st_step(x, v, k1, k2, T, U=U))
    np.testing.assert_array_equal(uc, np.clip(u, -U, U))
    np.testing.assert_allclose(vc, v + T * k2 * np.clip((uc - v) / (2 * T * k2), -1, 1), rtol=1e-14, atol=1e-15)
    assert np.all(np.abs(vc - v) <= T * k2 * (1 + 1e-12) + 1e-15 * (np.abs(v) + np.abs(vc)))


def test_conditioned_form_does_not_wind_up_through_an_infeasible_pulse():
    # |u| <= U = 1; w = 0.5, then 1.5 (no admissible input covers it) for 2 s, then 0.5 again.
    t = np.arange(N1) * T1
    w = np.where((t >= 5) & (t < 7), 1.5, 0.5)
    runs = rollouts(w, k1=K1, k2=K2, T=T1, U=1.0)
    xc, vc = runs["conditioned"]
    xp, vp = runs["plain_saturated"]
    during = (t >= 5) & (t < 7)
    assert np.max(np.abs(vc)) <= 1.0 + K2 * T1 + 1e-12  # v follows the applied input: bounded by U + T k2
    assert np.min(vp[during]) < -2.0  # the unconditioned integrator winds up (measured min -4.9)
    # After the pulse (x has drifted to +1.02 in both): the wound-up integrator overshoots to the other side.
    after = t >= 7
    over_c, over_p = -xc[after].min(), -xp[after].min()
    assert over_c < 0.1 * over_p, (over_c, over_p)  # measured 0.034 against 1.17
    rec_c = t[after][np.nonzero(np.abs(xc[after]) > 1e-3)[0].max()] - 7
    rec_p = t[after][np.nonzero(np.abs(xp[after]) > 1e-3)[0].max()] - 7
    assert rec_c < 0.5 * rec_p, (rec_c, rec_p)  # measured 2.5 s against 7.0 s to |x| <= 1e-3 for good
    assert np.abs(xc[-200:]).max() <= 1e-12  # and, w = 0.5 inside the limit again, exactly 0 (to rounding)


# ---------------------------------------------------------------------------------------------------------------------
# gradients


def test_gradient_is_finite_at_sigma_zero():
    args = (0.0, 0.3, 1.5, 1.1, 0.01)
    for U in (None, 1.0):
        for out in (0, 1):
            g = jax.grad(lambda *a: implicit_st_step(*a, U=U)[out], argnums=(0, 1, 2, 3, 4))(*args)
            assert all(np.isfinite(float(gi)) for gi in g), (U, out, g)
        # d u / d x = -2 / T on the deadbeat branch
        assert float(jax.grad(lambda x: implicit_st_step(x, 0.3, 1.5, 1.1, 0.01)[0])(0.0)) == pytest.approx(-200.0)


def test_rollout_gradient_wrt_gains_matches_central_differences():
    T, n = 0.01, 400
    w = jnp.asarray(0.6 * np.sin(2.0 * T * np.arange(n)) + 0.2)

    def cost(p):
        k1, k2 = p

        def body(c, wk):
            x, v = c
            u, v_next = implicit_st_step(x, v, k1, k2, T)
            return (x + T * u + T * wk, v_next), x

        xs = jax.lax.scan(body, (jnp.asarray(0.3), jnp.asarray(0.0)), w)[1]
        return T * jnp.sum(xs * xs)

    p = jnp.array([1.5, 1.1])
    f, g = jax.jit(jax.value_and_grad(cost))(p)
    fj = jax.jit(cost)
    h = 1e-6
    fd = np.array([(fj(p + h * e) - fj(p - h * e)) / (2 * h) for e in np.eye(2)])
    assert np.all(np.isfinite(np.asarray(g))) and np.isfinite(float(f))
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-5)
    assert np.all(np.abs(fd) > 1e-6)  # a nontrivial derivative


# ---------------------------------------------------------------------------------------------------------------------
# the arm and the exoskeleton on the general engine

ARM_OPTS = dict(horizon=0.3, dt=1e-3, transient_s=0.2)
N_MC = 16  # one chunk of the Monte Carlo driver on one device


def arm_task():
    """A joint-space sine task (cheaper to trace than the arm paper's inverse-kinematics task) [rad]."""
    return stjax.SineJointTask(amplitude=np.full(4, 0.3), omega=np.array([1.0, 1.3, 1.6, 1.9]), phase=np.zeros(4),
                               offset=np.array([0.0, 0.6, -0.9, 0.4]))


def _dist_fn(key):
    return stjax.random_cosine_disturbance(key, 4, amplitude=(0.4, 0.8))


@pytest.fixture(scope="module")
def arm_runs(arm):
    """Two compiled arm loops: the plain implicit law through stjax.monte_carlo (general engine) on the random
    cosine family, and jax.vmap(stjax.simulate) of the conditioned implicit law at a 1.5 N m limit over two starts,
    on the reference and with every joint 0.4 rad off it (no disturbance), recorded. Both with euler (the cheaper
    compile; the law and the engine are the same for every integrator)."""
    task = arm_task()
    mc = stjax.monte_carlo(stjax.ManipulatorPlant(arm), stjax.arm_implicit_st(arm), task, _dist_fn, N_MC,
                           jax.random.PRNGKey(23), devices=[jax.devices()[0]], chunk_size=N_MC, progress=False,
                           integrator="euler", backend="generic", **ARM_OPTS)  # euler: the cheaper compile
    lim = 1.5
    plant_lim = stjax.ManipulatorPlant(arm, tau_max=lim)
    x_ref = default_initial_state(plant_lim, task)
    x0s = jnp.stack([x_ref, x_ref.at[:4].add(0.4)])
    cist = stjax.arm_conditioned_implicit_st(arm, tau_max=lim)
    sat = jax.jit(jax.vmap(lambda x0: stjax.simulate(plant_lim, cist, task, None, x0=x0, horizon=0.5, dt=1e-3,
                                                     integrator="euler", transient_s=0.4, record_every=1)))(x0s)
    return dict(mc=mc, sat=sat, lim=lim)


def test_arm_implicit_st_runs_in_monte_carlo_on_the_general_engine(arm_runs):
    mc = arm_runs["mc"]
    assert mc.backend == "generic"
    iae = np.asarray(mc.metrics["iae_sum"])
    assert iae.shape == (N_MC, 4) and np.all(np.isfinite(iae))
    assert np.all(np.isin(np.asarray(mc.status), [0, 3]))  # ok or lost_tracking (joint 4's reaching transient)
    assert len({tuple(r) for r in iae.round(12)}) == N_MC  # the realisations differ


def test_conditioned_implicit_arm_in_vmap_simulate_respects_tau_max_and_recovers(arm_runs):
    sat, lim = arm_runs["sat"], arm_runs["lim"]
    tau, cmd, sigma = (np.asarray(sat.trajectory[k]) for k in ("tau", "tau_cmd", "sigma"))
    assert tau.shape == (2, 500, 4)
    assert np.max(np.abs(tau)) <= lim + 1e-12
    frac = np.asarray(sat.metrics["saturation_fraction"])
    assert np.all(frac[0] == 0) and np.max(frac[1]) > 0  # only the start off the reference saturates
    assert np.max(np.abs(cmd[1])) > 1.5 * lim  # measured 2.48 N m commanded at the start
    assert np.all(np.isfinite(np.asarray(sat.final_state)))
    # Back on the surface after the saturated transient (measured max |sigma| 5.4e-10 at 0.5 s with euler, 3.5e-8 with
    # rk4; saturated on 0.6 % and 0.2 % of the samples of joints 2 and 3). With a 1 N m limit the
    # same start is infeasible (joints 2-3 saturated half the time, tracking lost): no law recovers there.
    assert np.max(np.abs(sigma[:, -1])) < 1e-6


def test_conditioned_implicit_arm_sample_is_eq_18_when_saturated(arm, rng):
    # One controller evaluation: saturated -> the integrator moves towards the control the saturated torque realises
    # (eq. 18); unsaturated -> exactly the plain implicit update.
    task = arm_task()
    refs = stjax.time_derivatives(task, 0.7, 2)
    y = jnp.concatenate([refs[0] + jnp.asarray(rng.normal(size=4)) * 0.2, refs[1] + jnp.asarray(rng.normal(size=4))])
    z = jnp.asarray(rng.normal(size=4))
    plain = stjax.arm_implicit_st(arm)
    out_p = plain(z, 0.7, y, refs)
    for lim, expect_sat in ((1e6, False), (0.05, True)):
        c = stjax.arm_conditioned_implicit_st(arm, tau_max=lim)
        out = c(z, 0.7, y, refs)
        np.testing.assert_allclose(np.asarray(out.tau), np.asarray(out_p.tau), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.asarray(out.sigma), np.asarray(out_p.sigma), rtol=0, atol=0)
        v_next = np.asarray(z + 1e-3 * out.cstate_dot)
        if not expect_sat:
            np.testing.assert_array_equal(np.asarray(out.cstate_dot), np.asarray(out_p.cstate_dot))
            continue
        assert np.any(np.abs(np.asarray(out.tau)) > lim)
        M = np.asarray(stjax.mass_matrix(arm, y[:4]))
        h = np.asarray(stjax.inverse_dynamics(arm, y[:4], y[4:], jnp.zeros(4)))
        a = np.asarray(refs[2] + 2.9 * (refs[1] - y[4:]))
        u_r = a - np.linalg.solve(M, np.clip(np.asarray(out.tau), -lim, lim) - h)
        k2T = 1980.0 * 1e-3
        np.testing.assert_allclose(v_next, np.asarray(z) + k2T * np.clip((u_r - np.asarray(z)) / (2 * k2T), -1, 1),
                                   rtol=1e-9, atol=1e-9)
        assert not np.allclose(np.asarray(out.cstate_dot), np.asarray(out_p.cstate_dot))


def test_exo_implicit_stsmc_tracks_case_4_at_10_ms():
    task = stjax.SineJointTask(amplitude=np.deg2rad([-15.0, 20.0]), omega=np.array([0.5, 0.5]), phase=np.zeros(2),
                               offset=np.zeros(2))
    ctrl = stjax.exo_implicit_st()  # c = (125, 75, 15), k1 = 40, k2 = 200, Ts = 0.01
    sol = stjax.simulate(stjax.ExoskeletonPlant(), ctrl, task, None, horizon=2.0, dt=1e-3, Ts=0.01, transient_s=1.5)
    assert int(sol.status) == 0
    err = np.asarray(sol.metrics["max_abs_error_after_transient"])
    assert np.all(np.isfinite(err)) and np.all(err < 5e-3), err


def test_sampling_period_is_checked(arm):
    plant, task, x0 = stjax.ManipulatorPlant(arm), arm_task(), jnp.zeros(8)
    for ctrl in (stjax.arm_implicit_st(arm), stjax.arm_conditioned_implicit_st(arm)):
        with pytest.raises(ValueError, match=r"built for Ts = 0.001 s but the loop samples at Ts = 0.002 s"):
            stjax.simulate(plant, ctrl, task, x0=x0, horizon=0.01, dt=1e-3, Ts=2e-3)
        with pytest.raises(ValueError, match="discrete-time"):
            stjax.simulate(plant, ctrl, task, x0=x0, horizon=0.01, dt=1e-3, controller_mode="continuous")
    with pytest.raises(ValueError, match=r"built for Ts = 0.01 s but the loop samples at Ts = 0.001 s"):
        stjax.simulate(stjax.ExoskeletonPlant(), stjax.exo_implicit_st(), stjax.SineJointTask(
            amplitude=np.ones(2), omega=np.ones(2), phase=np.zeros(2), offset=np.zeros(2)), x0=jnp.zeros(8),
            horizon=0.01, dt=1e-3)
    with pytest.raises(ValueError, match="`Ts`"):
        stjax.arm_implicit_st(arm, Ts=0.0)
    with pytest.raises(ValueError, match="`k2` must be positive"):
        stjax.arm_implicit_st(arm, k2=-1.0)


def test_auto_backend_routes_the_implicit_laws_like_the_explicit_one(arm):
    """Both arm laws state their per-joint form (ArmLaw), so "auto" routes them as the explicit law: the fast path,
    or the kernel where preferred (the engines' agreement: tests/test_implicit_engines.py); the exoskeleton's
    implicit STSMC stays on the general engine."""
    plant, task = stjax.ManipulatorPlant(arm), arm_task()
    dists = jax.vmap(_dist_fn)(jax.random.split(jax.random.PRNGKey(1), 2))
    for ctrl in (stjax.arm_implicit_st(arm), stjax.arm_conditioned_implicit_st(arm), stjax.arm_super_twisting(arm)):
        prob = stjax.make_problem(plant, ctrl, task, dists, **ARM_OPTS)
        assert stjax.engines.select_engine(prob, "auto") == "fast"
        assert stjax.engines.select_engine(prob, "auto", prefer_kernel=True) == "pallas"
    # the continuous-mode loop is not one the batch engines run: the routing check can fail
    prob = stjax.make_problem(plant, stjax.arm_implicit_st(arm), task, dists, controller_mode="continuous",
                              **ARM_OPTS)
    assert stjax.engines.select_engine(prob, "auto") == "generic"
    exo = stjax.make_problem(stjax.ExoskeletonPlant(), stjax.exo_implicit_st(), stjax.SineJointTask(
        amplitude=np.ones(2), omega=np.ones(2), phase=np.zeros(2), offset=np.zeros(2)), None, x0=jnp.zeros((2, 8)),
        in_axes=(None, None, None, 0), horizon=0.02, dt=1e-3, Ts=0.01)
    assert stjax.engines.select_engine(exo, "auto") == "generic"
    with pytest.raises(ValueError, match="not available"):
        stjax.engines.select_engine(exo, "fast")


# ---------------------------------------------------------------------------------------------------------------------
# the certificate and the tuner's parameterisation


def test_report_lists_the_implicit_condition():
    rep = stjax.st_stability_report(63, 1980, 1800, implicit=True, T=1e-3)
    c = rep.condition("seeber_andritsch_2025_implicit")
    assert c.holds and c.kind == "sufficient" and "Automatica 173 (2025) 112027" in c.reference
    assert "L T^2 = 0.0018" in c.margin and rep.certified and rep.implicit
    d = rep.as_dict()
    assert d["seeber_andritsch_2025_implicit"] is True and d["implicit"] is True and d["T"] == 1e-3
    assert "seeber_andritsch_2025_implicit" in str(rep)
    # k1 below sqrt(k2 + L) = 61.5: not certified; k2 <= L: not certified
    assert not stjax.st_stability_report(61.0, 1980, 1800, implicit=True).certified
    assert not stjax.st_stability_report(100.0, 1700, 1800, implicit=True).certified
    # the explicit (continuous-time) report is unchanged: no such condition
    with pytest.raises(KeyError):
        stjax.st_stability_report(63, 1980, 1800).condition("seeber_andritsch_2025_implicit")
    with pytest.raises(ValueError, match="implicit law .* classic"):
        stjax.st_stability_report(63, 1980, 1800, lam=-0.3, implicit=True)
    with pytest.raises(ValueError, match="`T` is the implicit law's sampling period"):
        stjax.st_stability_report(63, 1980, 1800, T=1e-3)


def test_certified_parameterisation(rng):
    from stjax.tune.params import seeber_region

    a, b = rng.normal(size=50) * 5, rng.normal(size=50) * 5
    L = 10.0 ** rng.uniform(-1, 4, 50)
    k1, k2 = (np.asarray(v) for v in stjax.implicit_st_region(a, b, L))
    assert np.all(np.asarray(stjax.seeber_andritsch_2025_implicit(k1, k2, L)))
    a2, b2 = stjax.implicit_st_region_inv(k1, k2, L)
    np.testing.assert_allclose(a2, a, atol=1e-9)
    np.testing.assert_allclose(b2, b, atol=1e-9)
    s1, s2 = seeber_region(a, b, L)  # the same region as the tuner's explicit-law map
    np.testing.assert_allclose(k1, np.asarray(s1), rtol=1e-15)
    np.testing.assert_allclose(k2, np.asarray(s2), rtol=1e-15)
    with pytest.raises(ValueError, match="outside eq. 15's region"):
        stjax.implicit_st_region_inv(40.0, 1980.0, 1800.0)
    assert math.isclose(float(stjax.implicit_st_accuracy(1800.0, 1e-3)), 1.8e-3)
