"""The flexible-joint exoskeleton: model identities, flat-output derivatives, the fourth-order surface and its
controller, disturbances, the MuJoCo twin, and the JAX transformations."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import (
    ActuatorGainFault,
    CombinedExoDisturbance,
    ExoskeletonParams,
    ExoskeletonPlant,
    FourthOrderSurface,
    NoExoDisturbance,
    SumOfSinesExoDisturbance,
    exo_a_b,
    exo_coriolis,
    exo_dynamics,
    exo_flat_derivatives,
    exo_gravity,
    exo_kinetic_energy,
    exo_mass_matrix,
    exo_potential_energy,
    exo_super_twisting,
    hurwitz_coefficients_from_raw,
    hurwitz_raw_from_poles,
)
from stjax.tasks import SineJointTask, time_derivatives

BOTH_MODELS = [ExoskeletonParams(), ExoskeletonParams(use_link_inertia=True)]


def _rk4_step(p, x, tau, dt):
    """One classical RK4 step of ``exo_dynamics`` under a constant torque, written out here (independent of stjax's
    integrators)."""
    k1 = exo_dynamics(p, x, tau)
    k2 = exo_dynamics(p, x + dt / 2 * k1, tau)
    k3 = exo_dynamics(p, x + dt / 2 * k2, tau)
    k4 = exo_dynamics(p, x + dt * k3, tau)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def random_state(rng):
    return np.concatenate(
        [rng.uniform(-np.pi, np.pi, 2), rng.normal(size=2), rng.uniform(-8, 8, 2), rng.normal(size=2)]
    )


def paper_case4_task():
    """The exoskeleton paper's case 4: qr1 = -15 sin(0.5 t) deg, qr2 = 20 sin(0.5 t) deg."""
    return SineJointTask(
        amplitude=np.deg2rad([-15.0, 20.0]), omega=np.array([0.5, 0.5]), phase=np.zeros(2), offset=np.zeros(2)
    )


# --- the model -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("p", BOTH_MODELS, ids=["point_mass", "with_link_inertia"])
def test_printed_M_C_G_match_lagrangian_derivation(p, rng):
    @jax.jit
    @jax.vmap
    def printed_and_derived(q, qd):
        M_lag = jax.hessian(lambda v: exo_kinetic_energy(p, q, v))(qd)
        # Christoffel symbols of the first kind: C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k.
        dM = jax.jacfwd(lambda v: exo_mass_matrix(p, v))(q)  # dM[i, j, k] = dM_ij / dq_k
        C_lag = 0.5 * jnp.einsum("ijk,k->ij", dM + dM.transpose(0, 2, 1) - dM.transpose(2, 1, 0), qd)
        G_lag = jax.grad(lambda v: exo_potential_energy(p, v))(q)
        Mdot = jnp.einsum("ijk,k->ij", dM, qd)
        printed = (exo_mass_matrix(p, q), exo_coriolis(p, q, qd), exo_gravity(p, q))
        return printed, (M_lag, C_lag, G_lag), Mdot

    qs, qds = rng.uniform(-np.pi, np.pi, (20, 2)), rng.normal(size=(20, 2))
    (M, C, G), (M_lag, C_lag, G_lag), Mdot = printed_and_derived(qs, qds)
    np.testing.assert_allclose(M, M_lag, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(C, C_lag, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(G, G_lag, rtol=1e-13, atol=1e-14)
    np.testing.assert_array_equal(M, np.swapaxes(M, 1, 2))
    assert np.all(np.linalg.eigvalsh(M) > 0)
    N = Mdot - 2 * C
    np.testing.assert_allclose(N, -np.swapaxes(N, 1, 2), atol=1e-14)


def test_static_equilibrium_start(rng):
    plant = ExoskeletonPlant()
    p = plant.params
    # With k = 2 N m/rad the spring deflection at q = 0 is G1(0) / k = ((m1 + m2) l1 + m2 l2) g / k ~ 6.2 rad.
    x0 = plant.initial_state(jnp.zeros(2))
    np.testing.assert_allclose(x0[4], (2.9 * 0.35 + 1.1 * 0.23) * 9.81 / 2.0, rtol=1e-14)
    for q0 in [np.zeros(2), rng.uniform(-1, 1, 2)]:
        x0 = plant.initial_state(q0)
        tau_hold = exo_gravity(p, q0)
        np.testing.assert_allclose(plant.dynamics(x0, tau_hold, 0.0, None), 0.0, atol=1e-13)
        np.testing.assert_allclose(plant.spring_torque(x0), tau_hold, rtol=1e-14)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        plant.initial_state(jnp.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        exo_dynamics(p, jnp.zeros(6), jnp.zeros(2))


P0 = ExoskeletonParams()


@jax.jit
@jax.vmap
def nominal_jet(x):
    """Everything the flat-output tests need at a batch of states (one compilation shared by those tests)."""
    q, qd, qdd, q3 = exo_flat_derivatives(P0, x)
    a, b = exo_a_b(P0, x)
    return q, qd, qdd, q3, a, b, exo_mass_matrix(P0, x[:2])


def test_flat_output_derivatives_against_finite_differences_of_a_trajectory(rng):
    # Points at t = -h, -h/2, 0, h/2, h on a trajectory under a random constant torque, integrated with RK4 at
    # h/20 (local error ~1e-25); Richardson-extrapolated central differences, error ~h^4/480 times the fifth
    # derivative of the differenced quantity. The random states are violent (spring deflections up to 16 rad,
    # q^(5) ~ 1e5 rad/s^5), which is why plain central differences would need a loose tolerance.
    h, n = 1e-3, 10

    @jax.jit
    @jax.vmap
    def trajectory_points(x, tau):
        def rk4(x, dt):
            def step(_, x):
                return _rk4_step(P0, x, tau, dt)

            return jax.lax.fori_loop(0, n, step, x)

        xm1 = rk4(x, -h / (2 * n))
        xp1 = rk4(x, h / (2 * n))
        return jnp.stack([rk4(xm1, -h / (2 * n)), xm1, x, xp1, rk4(xp1, h / (2 * n))])

    xs = np.stack([random_state(rng) for _ in range(3)])
    taus = rng.normal(size=(3, 2))
    pts = trajectory_points(xs, taus)  # (3, 5, 8)
    q, qd, qdd, q3, a, b, _ = (v.reshape(3, 5, *v.shape[1:]) for v in nominal_jet(pts.reshape(15, 8)))

    def d1(F):  # Richardson-extrapolated first derivative at the middle point
        return (4 * (F[:, 3] - F[:, 1]) / h - (F[:, 4] - F[:, 0]) / (2 * h)) / 3

    def d2(F):
        return (4 * (F[:, 3] - 2 * F[:, 2] + F[:, 1]) / (h / 2) ** 2 - (F[:, 4] - 2 * F[:, 2] + F[:, 0]) / h**2) / 3

    q4 = a[:, 2] + np.einsum("nij,nj->ni", b[:, 2], taus)
    np.testing.assert_array_equal(q[:, 2], xs[:, :2])
    for fd, exact in [(d1(q), qd[:, 2]), (d2(q), qdd[:, 2]), (d1(qdd), q3[:, 2]), (d1(q3), q4)]:
        np.testing.assert_allclose(fd, exact, rtol=0, atol=1e-7 * np.abs(exact).max())


def test_b_is_Minv_K_Jinv(rng):
    # b(x) from the Lie derivatives against the known structure of the flexible-joint model: the torque reaches q
    # only through thetadd = J^-1 tau, and q^(3) depends on thetad through M^-1 K thetad. (That q^(3) has no torque
    # term is checked above: it is computed without one and matches trajectories under random torques.)
    xs = np.stack([random_state(rng) for _ in range(15)])
    _, _, _, _, _, b, M = nominal_jet(xs)
    np.testing.assert_allclose(b, np.linalg.inv(M) @ np.diag(P0.k) @ np.diag(1 / P0.J), rtol=1e-11)


# --- the surface and the controller ----------------------------------------------------------------------------


def test_equivalent_control_gives_sdot_equal_u(rng):
    p = ExoskeletonParams()
    surface = FourthOrderSurface(params=p, c=np.array([125.0, 75.0, 15.0]))
    task = paper_case4_task()

    @jax.jit
    @jax.vmap
    def sdot(t, x, u):
        tau = surface.torque(u, t, x, time_derivatives(task, t, 4))

        def s_of(t_, x_):
            return surface.value(t_, x_, time_derivatives(task, t_, 4))

        return jax.jvp(s_of, (t, x), (jnp.ones_like(t), exo_dynamics(p, x, tau)))[1]

    ts = rng.uniform(0, 8, 5)
    xs = np.stack([random_state(rng) for _ in range(5)])
    us = rng.normal(size=(5, 2))
    np.testing.assert_allclose(sdot(ts, xs, us), us, rtol=1e-9, atol=1e-9)
    assert surface.ref_order == 4 and exo_super_twisting().ref_order == 4


def test_paper_surface_coefficients_are_refused_with_roots():
    with pytest.raises(ValueError, match=r"not Hurwitz.*roots \[.*\+[0-9.]+\+[0-9.]+j"):
        exo_super_twisting(c=(50.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="not Hurwitz"):
        FourthOrderSurface(params=ExoskeletonParams(), c=np.array([[125.0, 50.0], [75.0, 1.0], [15.0, 1.0]]))
    with pytest.raises(ValueError, match="shape"):
        FourthOrderSurface(params=ExoskeletonParams(), c=np.ones(4))
    FourthOrderSurface(params=ExoskeletonParams(), c=np.array([[125.0, 8.0], [75.0, 12.0], [15.0, 6.0]]))


@pytest.mark.parametrize("lam", [-0.7, 0.0, 0.2])
def test_reaching_exponent_is_validated(lam):
    with pytest.raises(ValueError, match=r"lam.*-0\.5.*ISTSMC"):
        exo_super_twisting(lam=lam)
    exo_super_twisting(lam=-0.5)
    exo_super_twisting(lam=-0.1)


def test_controller_validate_rejects_other_plants(arm):
    ctrl = exo_super_twisting()
    ctrl.validate(ExoskeletonPlant(), dt=1e-3, Ts=1e-2, y0=np.zeros(8))
    with pytest.raises(ValueError, match="ExoskeletonPlant"):
        ctrl.validate(stjax.ManipulatorPlant(arm=arm), dt=1e-3, Ts=1e-2)


def test_hurwitz_parameterisation():
    raw = hurwitz_raw_from_poles(jnp.array([-5.0, -5.0, -5.0]))
    np.testing.assert_allclose(hurwitz_coefficients_from_raw(raw), [125.0, 75.0, 15.0], rtol=1e-12)
    raw = jnp.array([-3.0, 0.4, 2.5])
    c = np.asarray(hurwitz_coefficients_from_raw(raw))
    stjax.hurwitz_check(c)
    np.testing.assert_allclose(np.sort(np.roots([1.0, c[2], c[1], c[0]]).real), np.sort(-jax.nn.softplus(raw)))
    np.testing.assert_allclose(hurwitz_raw_from_poles(-jax.nn.softplus(raw)), raw, rtol=1e-10)
    g = jax.jacfwd(hurwitz_coefficients_from_raw)(raw)
    assert g.shape == (3, 3) and np.all(np.isfinite(g))
    assert hurwitz_coefficients_from_raw(jnp.zeros((3, 2))).shape == (3, 2)


# --- disturbances ----------------------------------------------------------------------------------------------


def test_disturbances():
    x = jnp.zeros(8)
    fault = ActuatorGainFault()
    np.testing.assert_array_equal(fault(5.8, x)[2], [1.0, 1.0])
    np.testing.assert_array_equal(fault(5.9, x)[2], [1.0, 1.5])
    w = SumOfSinesExoDisturbance.sample(jax.random.key(0), n_terms=4, amplitude=(0.2, 0.05))
    ts = np.linspace(0, 20, 2001)
    w1, w2, g = jax.vmap(lambda t: w(t, x))(ts)
    bound, rate = w.bound()
    assert np.all(np.abs(w1).max(0) <= bound[0]) and np.all(np.abs(w2).max(0) <= bound[1])
    assert np.all(bound[0] <= 0.2) and np.all(bound[1] <= 0.05) and np.all(rate > 0)
    np.testing.assert_array_equal(g, 1.0)
    both = CombinedExoDisturbance((w, fault))
    b1, b2, bg = both(6.0, x)
    np.testing.assert_allclose(b1, w(6.0, x)[0])
    np.testing.assert_array_equal(bg, [1.0, 1.5])
    # The fault acts on the commanded torque only.
    plant, x0, tau = ExoskeletonPlant(), ExoskeletonPlant().initial_state(jnp.zeros(2)), jnp.array([1.0, 2.0])
    np.testing.assert_allclose(
        plant.dynamics(x0, tau, 6.0, fault), plant.dynamics(x0, jnp.array([1.0, 3.0]), 6.0, NoExoDisturbance())
    )
    np.testing.assert_array_equal(plant.dynamics(x0, tau, 0.0, stjax.NoDisturbance()), plant.dynamics(x0, tau, 0.0))
    with pytest.raises(ValueError, match="joint"):
        ActuatorGainFault(joint=2)


# --- MuJoCo ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("p", BOTH_MODELS, ids=["point_mass", "with_link_inertia"])
def test_mujoco_twin_accelerations(p, rng):
    mujoco = pytest.importorskip("mujoco")
    from stjax import exo_mujoco_dynamics, exo_mujoco_model, exo_state_to_mujoco

    model = exo_mujoco_model(p)
    data = mujoco.MjData(model)
    dyn = jax.jit(lambda x, tau: exo_dynamics(p, x, tau))
    worst = 0.0
    for _ in range(100):
        x, tau = random_state(rng), 3 * rng.normal(size=2)
        xd_mj = exo_mujoco_dynamics(model, data, x, tau)
        xd = np.asarray(dyn(x, tau))
        worst = max(worst, float(np.max(np.abs(xd_mj - xd) / np.abs(xd))))
        # Structure: the rotors do not couple inertially to the links; M, bias and passive forces match.
        M_full = np.zeros((4, 4))
        mujoco.mj_fullM(model, data, M_full)
        np.testing.assert_array_equal(M_full[:2, 2:], 0.0)
        np.testing.assert_allclose(np.diag(M_full)[2:], p.J, rtol=1e-14)
        np.testing.assert_allclose(M_full[:2, :2], exo_mass_matrix(p, x[:2]), rtol=0, atol=1e-13)
        q, qd, th, thd = x[:2], x[2:4], x[4:6], x[6:8]
        np.testing.assert_allclose(
            data.qfrc_bias[:2], exo_coriolis(p, q, qd) @ qd + exo_gravity(p, q), rtol=1e-12, atol=1e-13
        )
        np.testing.assert_allclose(data.qfrc_bias[2:], 0.0, atol=1e-13)
        spring = p.k * (th - q)
        np.testing.assert_allclose(data.qfrc_passive, np.concatenate([spring, -spring - p.B * thd]), rtol=1e-12)
    assert worst < 1e-8, worst
    qpos, qvel = exo_state_to_mujoco(np.arange(8.0))
    np.testing.assert_array_equal(qpos, [0, 1, 4, 5])
    np.testing.assert_array_equal(qvel, [2, 3, 6, 7])


def test_mujoco_twin_trajectory():
    # Open loop, constant torque, 2 s at dt = 1e-3: MuJoCo's RK4 (mj_step) against RK4 on exo_dynamics. The arm
    # tumbles (q1 sweeps ~22 rad), so this exercises the whole state space; measured max |dq| ~3e-12 rad.
    mujoco = pytest.importorskip("mujoco")
    from stjax import exo_mujoco_model, exo_state_to_mujoco

    p, dt, n = ExoskeletonParams(), 1e-3, 2000
    q0 = jnp.array([0.2, -0.3])
    x0 = ExoskeletonPlant(params=p).initial_state(q0)
    tau = exo_gravity(p, q0) + jnp.array([0.5, -0.2])
    model = exo_mujoco_model(p, timestep=dt)
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = exo_state_to_mujoco(x0)
    data.qfrc_applied[2:] = np.asarray(tau)
    q_mj = []
    for _ in range(n):
        mujoco.mj_step(model, data)
        q_mj.append(data.qpos[:2].copy())

    def step(x, _):
        x = _rk4_step(p, x, tau, dt)
        return x, x[:2]

    _, q = jax.jit(lambda x: jax.lax.scan(step, x, None, length=n))(x0)
    assert np.ptp(np.asarray(q)[:, 0]) > 10.0
    np.testing.assert_allclose(np.array(q_mj), q, rtol=0, atol=1e-9)


# --- transformations and the closed loop -----------------------------------------------------------------------


def test_jit_vmap_over_params_without_recompiling():
    plant = ExoskeletonPlant()
    x0 = plant.initial_state(jnp.array([0.1, -0.2]))
    ks = jnp.linspace(1.5, 2.5, 7)
    params = jax.vmap(lambda k: eqx.tree_at(lambda p: p.k, ExoskeletonParams(), jnp.stack([k, k])))(ks)

    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def batch(params, x):
        return jax.vmap(lambda p: ExoskeletonPlant(params=p).dynamics(x, jnp.zeros(2), 0.0))(params)

    xd = batch(params, x0)
    assert xd.shape == (7, 8)
    for i in (0, 6):
        p_i = jax.tree_util.tree_map(lambda v: v[i], params)
        np.testing.assert_allclose(xd[i], exo_dynamics(p_i, x0, jnp.zeros(2)), rtol=1e-13)
    batch(jax.tree_util.tree_map(lambda v: 1.1 * v, params), x0)  # new values, same trace


def closed_loop(ctrl, plant, disturbance, task, T, Ts=1e-2, dt=1e-3):
    """A tiny sampled-data loop: ZOH controller at Ts, RK4 plant at dt, z_{k+1} = z_k + Ts z_dot_k.

    Returns (t_k, e_k, tau_k) at the sample instants.
    """
    n_sub, n = int(round(Ts / dt)), int(round(T / Ts))
    x0 = plant.initial_state(task(0.0))
    z0 = ctrl.init(x0, time_derivatives(task, 0.0, ctrl.ref_order))

    def f(x, tau, t):
        return plant.dynamics(x, tau, t, disturbance)

    def step(carry, k):
        x, z = carry
        t = k * Ts
        refs = time_derivatives(task, t, ctrl.ref_order)
        out = ctrl(z, t, x, refs)

        def rk4(j, x):
            s = t + j * dt
            k1 = f(x, out.tau, s)
            k2 = f(x + dt / 2 * k1, out.tau, s + dt / 2)
            k3 = f(x + dt / 2 * k2, out.tau, s + dt / 2)
            k4 = f(x + dt * k3, out.tau, s + dt)
            return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

        x_next = jax.lax.fori_loop(0, n_sub, rk4, x)
        return (x_next, z + Ts * out.cstate_dot), (t, refs[0] - plant.joint_positions(x), out.tau)

    _, (t, e, tau) = jax.lax.scan(step, (x0, z0), jnp.arange(n))
    return t, e, tau


def test_closed_loop_istsmc_tracks_the_paper_sine_and_is_differentiable_in_k1():
    # Case 4 of the paper from rest at the static equilibrium, c = triple pole at -5, k1 = 40, k2 = 200, lam = -0.3;
    # controller sampled at Ts = 0.01 s (ZOH), plant RK4 at dt = 1e-3 s. The forward-mode derivative of the IAE
    # with respect to k1 rides along in the same compiled run (forward mode: one parameter, memory flat in time).
    task = paper_case4_task()

    def run(k1):
        ctrl = exo_super_twisting(c=(125.0, 75.0, 15.0), k1=k1, k2=200.0, lam=-0.3)
        t, e, tau = closed_loop(ctrl, ExoskeletonPlant(), None, task, T=8.0)
        return (t, e, tau), jnp.sum(jnp.abs(e)) * 1e-2

    ((t, e, tau), iae), (_, diae_dk1) = jax.jit(lambda k1: jax.jvp(run, (k1,), (jnp.ones_like(k1),)))(40.0)
    e_ss = np.abs(np.asarray(e)[np.asarray(t) >= 4.0]).max(axis=0)
    assert np.all(np.isfinite(np.asarray(tau)))
    assert np.all(e_ss < 5e-3), e_ss  # measured ~[6e-6, 1.4e-5] rad
    assert np.isfinite(iae) and np.isfinite(diae_dk1)


def test_reverse_mode_gradient_of_the_torque_wrt_k1(rng):
    # tau = b^-1 (... - u) with u = -k1 sig(s, 1 + lam) + z, so d tau / d k1 = b^-1 sig(s, 1 + lam).
    p, lam = ExoskeletonParams(), -0.3
    task = paper_case4_task()
    x, z, t = jnp.asarray(random_state(rng)), jnp.asarray(rng.normal(size=2)), 1.3
    refs = time_derivatives(task, t, 4)

    @jax.jit
    def dtau_and_expected(k1):
        ctrl = exo_super_twisting(p, k1=k1, lam=lam)
        dtau = jax.jacrev(lambda k: exo_super_twisting(p, k1=k, lam=lam)(z, t, x, refs).tau)(k1)
        s = ctrl.surface.value(t, x, refs)
        return dtau, jnp.linalg.solve(exo_a_b(p, x)[1], stjax.sig(s, 1 + lam))

    dtau, expected = dtau_and_expected(40.0)
    assert np.all(np.isfinite(dtau))
    np.testing.assert_allclose(dtau, expected, rtol=1e-10)
