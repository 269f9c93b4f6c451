"""The closed-loop simulator: finite-time convergence, integrator order, sampling, metrics, failures, transforms."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax

# ---------------------------------------------------------------------------------------------------------------
# A unit-mass double integrator (cheap to compile) and a linear surface on it.


class DoubleIntegrator(stjax.Plant):
    tau_max: object = eqx.field(default_factory=lambda: np.array([np.inf]))

    @property
    def n_dof(self):
        return 1

    def dynamics(self, x, tau, t, disturbance):
        return jnp.stack([x[1], tau[0] + disturbance(t, x[:1], x[1:])[0]])


class LinearSurface(stjax.SlidingSurface):
    """s = e' + c e on the unit double integrator; torque(u) makes s' = u exactly."""

    c: object = 1.0

    def value(self, t, y, refs):
        return (refs[1] - y[1:]) + self.c * (refs[0] - y[:1])

    def torque(self, u, t, y, refs):
        return refs[2] + self.c * (refs[1] - y[1:]) - u


class LinearFeedback(stjax.Controller):
    """tau = kp e + kv e' (any sign: used to make loops diverge on purpose)."""

    kp: object
    kv: object

    def init(self, y0, refs0):
        return jnp.zeros((0,))

    def __call__(self, c, t, y, refs):
        e, ed = refs[0] - y[:1], refs[1] - y[1:]
        return stjax.ControlOutput(self.kp * e + self.kv * ed, c, jnp.zeros(1))


STEP = stjax.StepJointTask(np.array([0.0]))


def st_controller(k1, k2, c=1.0):
    return stjax.SlidingModeController(LinearSurface(c), stjax.SuperTwisting(k1=k1, k2=k2))


# ---------------------------------------------------------------------------------------------------------------


def moreno_osorio_reaching_time_bound(k1, k2, sigma0, z0=0.0):
    """T <= 2 V(x0)^(1/2) / gamma for the unperturbed super-twisting (Moreno & Osorio 2012, IEEE TAC 57(4),
    "Strict Lyapunov functions for the super-twisting algorithm", with V = zeta^T P zeta, zeta = (sig(x1, 1/2), x2),
    A^T P + P A = -Q, gamma = lambda_min(Q) lambda_min(P)^(1/2) / lambda_max(P))."""
    A = np.array([[-k1 / 2, 0.5], [-k2, 0.0]])
    Q = np.eye(2)
    # Solve the Lyapunov equation by vectorisation: (I ⊗ A^T + A^T ⊗ I) vec(P) = -vec(Q).
    K = np.kron(np.eye(2), A.T) + np.kron(A.T, np.eye(2))
    P = np.linalg.solve(K, -Q.reshape(-1)).reshape(2, 2)
    P = 0.5 * (P + P.T)
    lp = np.linalg.eigvalsh(P)
    assert lp[0] > 0
    zeta = np.array([np.sign(sigma0) * np.sqrt(abs(sigma0)), z0])
    gamma = 1.0 * np.sqrt(lp[0]) / lp[1]
    return 2 * np.sqrt(zeta @ P @ zeta) / gamma


def test_super_twisting_reaches_sigma_zero_in_finite_time_within_the_published_bound():
    k1, k2 = 3.0, 4.0
    x0 = jnp.array([-0.5, 0.0])  # e = 0.5, e' = 0: sigma0 = 0.5
    sol = stjax.simulate(DoubleIntegrator(), st_controller(k1, k2), STEP, horizon=6.0, dt=1e-4, x0=x0,
                         sigma_tol=1e-5, record_every=10)
    assert int(sol.status) == 0
    t_reach = float(sol.metrics["reaching_time"][0])
    bound = moreno_osorio_reaching_time_bound(k1, k2, 0.5)
    assert 0.1 < t_reach < bound, (t_reach, bound)
    sigma = np.asarray(sol.trajectory["sigma"])[:, 0]
    t = np.asarray(sol.trajectory["t"])
    assert np.all(np.abs(sigma[t > t_reach]) <= 1e-5)  # stays on the surface (up to the O(dt^2) band)
    # On s = 0 the error decays like exp(-c t): finite-time sigma, asymptotic e.
    e_final = abs(float(sol.final_state[0]))
    assert e_final < 0.5 * np.exp(-(6.0 - t_reach)) * 3


@pytest.mark.parametrize("name,order", [("euler", 1), ("semi_implicit_euler", 1), ("rk4", 4), ("sdirk2", 2)])
def test_integrator_order_by_log_log_slope(name, order):
    def f(x, t, stage=0):  # damped, forced pendulum
        return jnp.stack([x[1], -jnp.sin(x[0]) - 0.1 * x[1] + jnp.sin(t)]), None

    split = (np.array([0]), np.array([1]))
    step = stjax.integrator_step(name)
    T = 1.0

    @jax.jit
    def solve(dt_and_n):
        dt, n = dt_and_n
        return jax.lax.fori_loop(0, n, lambda i, x: step(f, x, i * dt, dt, split)[0], jnp.array([1.0, 0.0]))

    ref = np.asarray(jax.jit(lambda: jax.lax.fori_loop(
        0, 4096, lambda i, x: stjax.integrator_step("rk4")(f, x, i * T / 4096, T / 4096, split)[0],
        jnp.array([1.0, 0.0])))())
    ns = [8, 16, 32, 64] if order == 4 else [32, 64, 128, 256]
    errs = [np.linalg.norm(np.asarray(solve((T / n, n))) - ref) for n in ns]
    slope = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert abs(slope - order) < 0.25, (name, slope, errs)


def test_sampled_zero_order_hold_matches_exact_discretisation():
    """Ts = 5 dt: the torque is held; for a double integrator RK4 is exact over the hold, so the closed loop must
    equal the exact ZOH recursion computed here in NumPy."""
    kp, kv, Ts = 4.0, 1.5, 0.05
    ctrl = LinearFeedback(kp, kv)
    x0 = np.array([0.3, -0.2])
    sol = stjax.simulate(DoubleIntegrator(), ctrl, STEP, horizon=2.0, dt=Ts / 5, Ts=Ts, x0=x0, record_every=1)
    x = x0.copy()
    xs = []
    for _ in range(40):
        xs.append(x.copy())
        u = -kp * x[0] - kv * x[1]
        x = np.array([x[0] + Ts * x[1] + 0.5 * Ts**2 * u, x[1] + Ts * u])
    np.testing.assert_allclose(np.asarray(sol.trajectory["x"]), np.array(xs), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(sol.final_state), x, rtol=1e-12, atol=1e-14)


def test_online_metrics_equal_those_recomputed_from_the_trajectory():
    dist = stjax.CosineStateDisturbance(*(np.array([v]) for v in (0.8, 2.0, 0.5, 0.2, 0.1)))
    plant = DoubleIntegrator(tau_max=np.array([0.9]))
    sol = stjax.simulate(plant, st_controller(3.0, 4.0), STEP, dist, horizon=3.0, dt=1e-3, x0=jnp.array([-0.4, 0.3]),
                         transient_s=1.0, record_every=1)
    tr = {k: np.asarray(v) for k, v in sol.trajectory.items()}
    e = tr["q_ref"] - tr["q"]
    m = {k: np.asarray(v) for k, v in sol.metrics.items()}
    h = 1e-3
    np.testing.assert_allclose(m["ie_sum"], e.sum(0), rtol=1e-12)
    np.testing.assert_allclose(m["iae_sum"], np.abs(e).sum(0), rtol=1e-12)
    np.testing.assert_allclose(m["mse"], (e**2).mean(0), rtol=1e-12)
    np.testing.assert_allclose(m["iae_integral"], np.abs(e).sum(0) * h, rtol=1e-12)
    np.testing.assert_allclose(m["itae_integral"], (tr["t"][:, None] * np.abs(e)).sum(0) * h, rtol=1e-12)
    np.testing.assert_allclose(m["max_abs_error_after_transient"], np.abs(e[tr["t"] >= 1.0]).max(0), rtol=1e-12)
    np.testing.assert_allclose(m["peak_torque"], np.abs(tr["tau"]).max(0), rtol=1e-12)
    assert np.all(np.abs(tr["tau"]) <= 0.9 + 1e-15)
    np.testing.assert_allclose(m["saturation_fraction"], (np.abs(tr["tau_cmd"]) > 0.9).mean(0), rtol=1e-12)
    assert m["saturation_fraction"][0] > 0  # the test exercises saturation
    np.testing.assert_allclose(m["chattering_index"], np.abs(np.diff(tr["tau"], axis=0)).sum(0) / 3.0, rtol=1e-10)
    np.testing.assert_allclose(m["rms_torque"], np.sqrt((tr["tau"] ** 2).mean(0)), rtol=1e-12)


def test_diverging_realisation_is_flagged_and_excluded_not_nan():
    plant = DoubleIntegrator()
    gains = jnp.array([4.0, -50.0, 2.0])  # the middle one is positive feedback: it diverges

    def run(kp):
        # transient_s inside the horizon (an empty after-transient window makes those metrics NaN by design);
        # no tracking bound: this test is about the divergence.
        return stjax.simulate(plant, LinearFeedback(kp, 1.0), STEP, horizon=2.0, dt=1e-2, x0=jnp.array([0.1, 0.0]),
                              state_bound=1e3, transient_s=1.0, lost_tracking_bound=np.inf)

    sols = jax.jit(jax.vmap(run))(gains)
    assert np.asarray(sols.status).tolist() == [0, 2, 0]
    assert np.isfinite(float(sols.fail_time[1])) and np.isinf(float(sols.fail_time[0]))
    for v in jax.tree_util.tree_leaves(sols.metrics):
        assert np.all(np.isfinite(np.asarray(v)))
    summary = stjax.summarize(sols)
    assert summary["n"] == 3 and summary["n_failed"] == 1
    assert summary["failures"]["state left the bound"] == 1
    good = np.asarray(sols.metrics["iae_sum"])[[0, 2], 0]
    np.testing.assert_allclose(summary["metrics"]["iae_sum"]["mean"], [good.mean()], rtol=1e-12)
    with pytest.raises(stjax.SimulationError, match="state left the bound"):
        run_throw = stjax.simulate(plant, LinearFeedback(-50.0, 1.0), STEP, horizon=2.0, dt=1e-2,
                                   x0=jnp.array([0.1, 0.0]), throw=True)
        del run_throw


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int32])
@np.errstate(invalid="ignore")  # NumPy's own quantile and std of the inf component compute inf - inf
def test_summary_statistics_match_numpy(dtype):
    """summarize's statistics (sorted rows, quantiles read off them) against NumPy's np.quantile, mean, std, max
    and a brute-force CVaR in float64, over the realisations that did not fail; infinite entries (a reaching time
    never reached) stay infinite."""
    rng = np.random.default_rng(0)
    n = 1001
    v = (rng.normal(size=(n, 3)) * 100).astype(dtype)
    w = rng.random(n).astype(np.float64)
    if dtype != np.int32:
        v[rng.random(n) < 0.97, 2] = np.inf  # q05 .. q95 of that component are inf
    from stjax.simulate import STATUS_BOUND, STATUS_OK

    status = np.where(rng.random(n) < 0.1, STATUS_BOUND, STATUS_OK).astype(np.int32)
    s = stjax.summarize(stjax.Solution({"v": v, "w": w}, status, np.zeros(n), None, None), cvar_alpha=0.9)
    ok = status == STATUS_OK
    for name, x in (("v", v[ok]), ("w", w[ok])):
        st = s["metrics"][name]
        x64 = x.astype(np.float64)
        finite = np.all(np.isfinite(x64), axis=0)  # (np.quantile makes inf - inf = nan where we keep inf)
        for q in (0.05, 0.5, 0.95):
            np.testing.assert_allclose(np.asarray(st[f"q{round(q * 100):02d}"])[finite],
                                       np.quantile(x64, q, axis=0)[finite], rtol=1e-12)
        np.testing.assert_array_equal(st["max"], x.max(0))
        tol = dict(rtol=1e-6, atol=1e-6 * np.max(np.abs(x64[:, finite])))  # float32 sums: relative to the scale
        np.testing.assert_allclose(np.asarray(st["mean"])[finite], x64.mean(0)[finite], **tol)
        np.testing.assert_allclose(np.asarray(st["std"])[finite], x64.std(0)[finite], **tol)
        srt = np.sort(x64, axis=0)
        tail = srt[int(np.floor(0.9 * x.shape[0])):]
        np.testing.assert_allclose(np.asarray(st["cvar90"])[finite], tail.mean(0)[finite], **tol)
    if dtype != np.int32:
        assert np.isinf(s["metrics"]["v"]["q50"][2]) and np.isinf(s["metrics"]["v"]["q05"][2])


def test_non_finite_state_is_flagged():
    class Explode(DoubleIntegrator):  # a NaN acceleration from t = 0.5 s
        def dynamics(self, x, tau, t, disturbance):
            return jnp.stack([x[1], jnp.where(t > 0.5, jnp.nan, 0.0)])

    sol = stjax.simulate(Explode(), LinearFeedback(1.0, 1.0), STEP, horizon=1.0, dt=0.1)
    assert stjax.STATUS_NAMES[int(sol.status)] == "non-finite state"
    assert np.all(np.isfinite(np.asarray(sol.final_state)))


def test_no_recompilation_with_new_gains_and_vmap_over_gains():
    traces = []

    class CountingSMC(stjax.SlidingModeController):
        def __call__(self, cstate, t, y, refs):
            traces.append(1)
            return super().__call__(cstate, t, y, refs)

    def ctrl(k1, k2):
        return CountingSMC(LinearSurface(1.0), stjax.SuperTwisting(k1=k1, k2=k2))

    kw = dict(horizon=0.5, dt=1e-3, x0=jnp.array([0.2, 0.0]))
    a = stjax.simulate(DoubleIntegrator(), ctrl(3.0, 4.0), STEP, **kw)
    n_traces = len(traces)
    assert n_traces > 0
    b = stjax.simulate(DoubleIntegrator(), ctrl(5.0, 6.0), STEP, **kw)
    assert len(traces) == n_traces, "a second call with new gains recompiled"
    assert float(a.metrics["iae_sum"][0]) != float(b.metrics["iae_sum"][0])
    # vmap over gains equals the individual runs
    ks = jnp.array([[3.0, 4.0], [5.0, 6.0]])
    batch = jax.vmap(lambda k: stjax.simulate(DoubleIntegrator(), ctrl(k[0], k[1]), STEP, **kw).metrics["iae_sum"])(ks)
    np.testing.assert_allclose(batch[:, 0], [a.metrics["iae_sum"][0], b.metrics["iae_sum"][0]], rtol=1e-12)


def test_gradient_wrt_gains_is_finite_and_matches_finite_differences():
    dist = stjax.CosineStateDisturbance(*(np.array([v]) for v in (0.8, 2.0, 0.5, 0.2, 0.1)))

    def loss(p):
        c = stjax.SlidingModeController(
            LinearSurface(p[2]), stjax.SuperTwisting(k1=p[0], k2=p[1], smooth_width=jnp.asarray(0.05)))
        sol = stjax.simulate(DoubleIntegrator(), c, STEP, dist, horizon=1.0, dt=1e-3, x0=jnp.array([-0.3, 0.0]))
        return jnp.sum(sol.metrics["iae_integral"])

    p0 = jnp.array([3.0, 4.0, 1.5])
    g = jax.jit(jax.grad(loss))(p0)
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)
    f = jax.jit(loss)
    h = 1e-5
    fd = np.array([(f(p0 + h * e) - f(p0 - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-9)
    gf = jax.jit(jax.jacfwd(loss))(p0)  # forward mode agrees
    np.testing.assert_allclose(gf, g, rtol=1e-9)


def test_gradient_through_the_exact_nonsmooth_law_is_finite():
    def loss(k):
        c = st_controller(k[0], k[1])
        return jnp.sum(stjax.simulate(DoubleIntegrator(), c, STEP, horizon=0.5, dt=1e-3,
                                      x0=jnp.array([-0.3, 0.0])).metrics["iae_integral"])

    g = jax.grad(loss)(jnp.array([3.0, 4.0]))
    assert np.all(np.isfinite(np.asarray(g)))


def test_measurement_noise_is_keyed_and_reproducible():
    kw = dict(horizon=0.5, dt=1e-3, x0=jnp.array([0.2, 0.0]), noise_std=1e-3)
    c = LinearFeedback(4.0, 2.0)
    a = stjax.simulate(DoubleIntegrator(), c, STEP, key=jax.random.PRNGKey(1), **kw)
    b = stjax.simulate(DoubleIntegrator(), c, STEP, key=jax.random.PRNGKey(1), **kw)
    d = stjax.simulate(DoubleIntegrator(), c, STEP, key=jax.random.PRNGKey(2), **kw)
    assert float(a.metrics["iae_sum"][0]) == float(b.metrics["iae_sum"][0])
    assert float(a.metrics["iae_sum"][0]) != float(d.metrics["iae_sum"][0])
    with pytest.raises(ValueError, match="needs a PRNG `key`"):
        stjax.simulate(DoubleIntegrator(), c, STEP, horizon=0.5, dt=1e-3, noise_std=1e-3)


# ---------------------------------------------------------------------------------------------------------------
# Bad input gets a clear error


def test_clear_errors_for_bad_options(arm):
    plant = DoubleIntegrator()
    c = LinearFeedback(1.0, 1.0)
    with pytest.raises(ValueError, match=r"whole multiple of dt.*use e\.g\. Ts"):
        stjax.simulate(plant, c, STEP, horizon=1.0, dt=1e-3, Ts=2.5e-3)
    with pytest.raises(ValueError, match="leave it out"):
        stjax.simulate(plant, c, STEP, horizon=1.0, dt=1e-3, Ts=1e-3, controller_mode="continuous")
    with pytest.raises(ValueError, match="whole number of"):
        stjax.simulate(plant, c, STEP, horizon=1.0005, dt=1e-3)
    with pytest.raises(ValueError, match="integrator must be one of"):
        stjax.simulate(plant, c, STEP, horizon=1.0, dt=1e-3, integrator="rk45")
    with pytest.raises(ValueError, match="must divide the number of samples"):
        stjax.simulate(plant, c, STEP, horizon=1.0, dt=1e-3, record_every=7)
    with pytest.raises(ValueError, match=r"`x0` must have shape \(2,\)"):
        stjax.simulate(plant, c, STEP, horizon=1.0, dt=1e-3, x0=jnp.zeros(3))


def test_clear_errors_for_bad_gains(arm):
    with pytest.raises(ValueError, match="`k1` must be positive"):
        stjax.SuperTwisting(k1=-1.0, k2=2.0)
    with pytest.raises(ValueError, match="`k2` must be positive"):
        stjax.arm_super_twisting(arm, k2=0.0)
    with pytest.raises(ValueError, match=r"exponent `lam`.*\(-0\.5, 0\)"):
        stjax.SuperTwisting(k1=1.0, k2=1.0, lam=0.2)
    with pytest.raises(ValueError, match=r"exponent `lam`"):
        stjax.SuperTwisting(k1=1.0, k2=1.0, lam=-0.7)
    with pytest.raises(ValueError, match="`slope` must be positive"):
        stjax.arm_super_twisting(arm, slope=-2.9)
    with pytest.raises(ValueError, match="`kv` must be positive"):
        stjax.arm_pd_plus(arm, kv=np.array([7.28, -1.0, 5.6, 4.9]))
    with pytest.raises(ValueError, match=r"`kp` must be a scalar or have shape \(4,\)"):
        stjax.arm_pd_plus(arm, kp=np.ones(3))
    with pytest.raises(ValueError, match="`ki` must be non-negative"):
        stjax.PID(kp=np.ones(2), ki=-np.ones(2), kd=np.ones(2))


def test_sampled_pd_plus_at_1ms_is_diagnosed_not_simulated(arm):
    plant = stjax.ManipulatorPlant(arm)
    task = stjax.arm_paper_task(arm)
    pd = stjax.arm_pd_plus(arm)
    with pytest.raises(ValueError, match=r"UNSTABLE at Ts = 0\.001 s.*kv\*Ts/m_min = 7\.28\*0\.001/.* = 5\.99.*Use Ts <"):
        stjax.simulate(plant, pd, task, horizon=1.0, dt=1e-3)
    with pytest.raises(ValueError, match=r"explicit RK4 at dt = 0\.001 s is unstable.*integrator='sdirk2'"):
        stjax.simulate(plant, pd, task, horizon=1.0, dt=1e-3, controller_mode="continuous")


# ---------------------------------------------------------------------------------------------------------------
# The arm: one compiled batch exercising vmap over disturbance keys and plant parameters.


@pytest.fixture(scope="module")
def arm_batch(arm):
    plant0 = stjax.ManipulatorPlant(arm)
    task = stjax.arm_paper_task(arm)
    ctrl = stjax.arm_super_twisting(arm)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)

    def one(key):
        k1, k2 = jax.random.split(key)
        # Near the paper's F (0.8, 2, 0.5, 0.2): within what the paper's L = 1800 design covers.
        dist = stjax.random_cosine_disturbance(k1, 4, amplitude=(0.6, 0.9), omega=(1.5, 2.5), q_gain=(0.4, 0.6),
                                               qd_gain=(0.1, 0.3))
        plant = stjax.ManipulatorPlant(stjax.perturb_arm(k2, arm, mass_rel=0.05, inertia_rel=0.05))
        return stjax.simulate(plant, ctrl, task, dist, horizon=2.0, dt=1e-3, transient_s=1.5)

    sols = jax.jit(jax.vmap(one))(keys)
    single = jax.jit(one)(keys[2])
    return sols, single, plant0


def test_arm_super_twisting_batch_over_keys_and_parameters(arm_batch):
    sols, single, _ = arm_batch
    assert np.asarray(sols.status).tolist() == [0, 0, 0, 0]
    iae = np.asarray(sols.metrics["iae_sum"])
    assert iae.shape == (4, 4) and np.all(np.isfinite(iae))
    assert len({tuple(r) for r in iae.round(12)}) == 4  # realisations differ
    # a vmapped realisation equals the same realisation run alone
    np.testing.assert_allclose(iae[2], np.asarray(single.metrics["iae_sum"]), rtol=1e-10)
    # Bounded tracking under 5 % parameter error (the reaching phase of joints 3-4 can last ~2 s; the 1e-3 rad
    # accuracy of the paper's case is checked on the full task by experiments/reproduce_arm.py).
    assert np.all(np.asarray(sols.metrics["max_abs_error_after_transient"]) < 5e-2)


def test_first_order_smc_sign_and_boundary_layer():
    dist = stjax.CosineStateDisturbance(*(np.array([v]) for v in (0.5, 2.0, 0.0, 0.0, 0.0)))
    kw = dict(horizon=3.0, dt=1e-3, x0=jnp.array([-0.3, 0.0]), transient_s=2.0, sigma_tol=5e-2)

    def run(width):
        law = stjax.FirstOrderSMC(k=3.0, width=width)
        return stjax.simulate(DoubleIntegrator(), stjax.SlidingModeController(LinearSurface(5.0), law), STEP, dist,
                              **kw)

    hard, layer = run(None), run(jnp.asarray(0.05))
    for sol in (hard, layer):
        assert int(sol.status) == 0 and float(sol.metrics["reaching_time"][0]) < 1.0
    # k = 3 > sup|F| = 0.5: the discontinuous law keeps sigma at the O(k dt) band; the boundary layer trades a
    # small residual (|sigma| ~ width * sup|F| / k) for far less chattering.
    assert float(hard.metrics["max_abs_error_after_transient"][0]) < 5e-4
    assert float(layer.metrics["max_abs_error_after_transient"][0]) < 5e-3
    assert float(layer.metrics["chattering_index"][0]) < 0.1 * float(hard.metrics["chattering_index"][0])
    with pytest.raises(ValueError, match="`k` must be positive"):
        stjax.FirstOrderSMC(k=0.0)


def test_quantiles_between_a_finite_entry_and_inf_are_not_nan():
    """Where the linear rule lands exactly on a finite entry whose neighbour is inf it returns that entry, and
    between them inf (np.quantile returns nan for both: 0 * inf and inf - inf); the tuner's held-out p50/p95 and
    summarize's quantiles go through the same rule. Finite rows agree with np.quantile."""
    from stjax.metrics import quantile_sorted
    from stjax.tune.report import design_metrics

    rows = np.array([0.0, 1.0, 2.0, np.inf, np.inf])  # q = 0.5: h = 2 exactly; q = 0.6: between 2 and inf
    assert quantile_sorted(rows, 0.5) == 2.0 and quantile_sorted(rows, 0.6) == np.inf
    assert quantile_sorted(rows, 1.0) == np.inf and quantile_sorted(rows, 0.0) == 0.0
    x = np.sort(np.random.default_rng(1).normal(size=(3, 41)), axis=-1)
    for q in (0.05, 0.5, 0.95):
        np.testing.assert_allclose(quantile_sorted(x, q), np.quantile(x, q, axis=-1), rtol=1e-13, atol=1e-15)
    n = 21  # p95: h = 0.95 * 20 = 19 exactly, the 20th of 21 sorted; the one failed realisation is inf
    metrics = {"iae_integral": np.r_[np.arange(1.0, 21.0), 0.0][:, None], "chattering_index": np.zeros((n, 1)),
               "peak_torque": np.zeros((n, 1)), "saturation_fraction": np.zeros((n, 1)),
               "max_abs_error_after_transient": np.zeros((n, 1))}
    status = np.r_[np.zeros(20), int(stjax.metrics.Status.NONFINITE)].astype(np.int32)
    met = design_metrics(metrics, status)
    assert met["iae_p95"] == 20.0 and met["iae_max"] == np.inf and met["n_failed"] == 1, met
