"""Cross-checks of stjax's manipulator dynamics against MuJoCo (C) and MJX, in float64 (SPEC §9).

Field by field: ``M(q)`` vs ``mj_fullM``; ``C qd + G + B qd`` vs ``qfrc_bias - qfrc_passive`` (MuJoCo puts the
joint damping ``-B qd`` in ``qfrc_passive``); the tool frame vs the ``tool`` site; an open-loop RK4 trajectory vs
``mj_step`` with MuJoCo's RK4; ``MJXManipulatorPlant.dynamics`` vs ``ManipulatorPlant.dynamics`` under jit and vmap.
Errors are relative to the largest entry of the reference quantity (per state), except where a name says
"abs"; all must be <= 1e-9. The measured values are printed (``-s``) and attached to the test report
(``record_property``, e.g. ``--junitxml``).
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import stjax
from stjax.plants.mjcf import arm_body_inertias

N_STATES = 24
TOL = 1e-9
FRICTION = 0.01  # the paper's 0.1668e-9 would leave the damping term untested


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _max_rel(a, b):
    """Largest per-state error, each relative to the state's largest reference entry."""
    return max(_rel(ai, bi) for ai, bi in zip(np.asarray(a), np.asarray(b)))


def _report(record_property, name, value):
    print(f"\n[mujoco cross-check] {name}: max error {value:.3e}")
    record_property(name, np.asarray(value).tolist())  # plain floats: xdist's workers send it by execnet


def _check(record_property, errs):
    """Report every error of ``{name: error}`` (printed and recorded), asserting each is within TOL in turn."""
    for name, e in errs.items():
        _report(record_property, name, e)
        assert e <= TOL, name


def _trajectory_errors(name, traj, ref):
    """Relative errors of the joint positions and of the velocities of a trajectory ``(n_t, 8)`` against ``ref``."""
    return {f"{name}: q": _rel(traj[:, :4], ref[:, :4]), f"{name}: qd": _rel(traj[:, 4:], ref[:, 4:])}


@pytest.fixture(scope="module")
def arm_b():
    return stjax.anthropomorphic_arm(friction=FRICTION)


@pytest.fixture(scope="module")
def mj_model(arm_b):
    return stjax.arm_mujoco_model(arm_b)


def _states(rng, n_dof, n=N_STATES):
    q = rng.uniform(-np.pi, np.pi, (n, n_dof))
    qd = rng.normal(0.0, 3.0, (n, n_dof))
    return q, qd


def _mujoco_terms(model, q, qd):
    """``M``, ``qfrc_bias - qfrc_passive`` and ``qacc`` (zero control) for a batch of states."""
    data = mujoco.MjData(model)
    Ms, biases = [], []
    for qi, qdi in zip(q, qd):
        data.qpos[:] = qi
        data.qvel[:] = qdi
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        Ms.append(M)
        biases.append(data.qfrc_bias - data.qfrc_passive)
    return np.stack(Ms), np.stack(biases)


# Every jitted function here runs on one batch only, so compilation dominates the cost; XLA's backend -O0
# roughly halves it (float64 results change at the 1e-16 level at most).
_jit = functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})


class _Disturbance(eqx.Module):
    """A smooth state- and time-dependent F(t, q, qd) [N m]."""

    def __call__(self, t, q, qd):
        return 0.01 * jnp.sin(3.0 * t + jnp.arange(q.shape[0])) + 0.002 * qd - 0.003 * jnp.cos(q)


@_jit
@functools.partial(jax.vmap, in_axes=(None, 0, 0, 0, 0))
def _stjax_terms(arm, q, qd, tau, t):
    """All analytical quantities compared here, for a batch of states (one compilation for all the tests)."""
    x_dot = stjax.ManipulatorPlant(arm=arm).dynamics(jnp.concatenate([q, qd]), tau, t, _Disturbance())
    return dict(
        M=stjax.mass_matrix(arm, q),
        bias_rnea=stjax.bias_torque(arm, q, qd),
        bias_lagrange=stjax.coriolis_matrix(arm, q, qd) @ qd
        + stjax.gravity_torque(arm, q)
        + stjax.friction_torque(arm, qd),
        x_dot=x_dot,
        tool=stjax.forward_kinematics(arm, q),
    )


@pytest.fixture(scope="module")
def batch(arm_b):
    """Random states, torques and times, and stjax's quantities on them."""
    rng = np.random.default_rng(20260517)
    q, qd = _states(rng, 4)
    tau = rng.uniform(-1.0, 1.0, (N_STATES, 4))
    t = rng.uniform(0.0, 5.0, N_STATES)
    return dict(q=q, qd=qd, tau=tau, t=t, **_stjax_terms(arm_b, q, qd, tau, t))


def test_mass_matrix_and_bias_match_mujoco(mj_model, batch, record_property):
    M_mj, bias_mj = _mujoco_terms(mj_model, batch["q"], batch["qd"])
    assert batch["M"].dtype == jnp.float64
    errs = {
        "M vs mj_fullM": _max_rel(batch["M"], M_mj),
        "bias_torque (RNEA) vs qfrc_bias-qfrc_passive": _max_rel(batch["bias_rnea"], bias_mj),
        "C qd + G + B qd vs qfrc_bias-qfrc_passive": _max_rel(batch["bias_lagrange"], bias_mj),
    }
    _check(record_property, errs)


def _random_arm(rng, n_dof=5):
    """An arm with arbitrary DH parameters, angle offsets and full (rotated, some non-realisable) inertias."""
def _random_arm(rng, n_dof=4):
    """An arm with arbitrary DH parameters, angle offsets, centres of mass and full rotated inertia tensors
    (every other one violating the triangle inequality). Four joints, so that it reuses the compiled
    ``_stjax_terms``; nothing in the MJCF generator depends on the number of joints beyond a loop."""
    inertia = []
    for i in range(n_dof):
        moments = rng.uniform(1e-5, 1e-3, 3)
        if i % 2 == 0:
            moments[1] = 1.5 * (moments[0] + moments[2])
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        inertia.append(Q @ np.diag(moments) @ Q.T)
    return stjax.SerialManipulator(
        d=rng.uniform(-0.1, 0.2, n_dof),
        a=rng.uniform(0.0, 0.2, n_dof),
        alpha=rng.uniform(-np.pi, np.pi, n_dof),
        theta_offset=rng.uniform(-np.pi, np.pi, n_dof),
        mass=rng.uniform(0.05, 0.5, n_dof),
        com=rng.normal(0.0, 0.05, (n_dof, 3)),
        inertia=np.stack(inertia),
        friction=rng.uniform(0.0, 0.05, n_dof),
        gravity=rng.normal(0.0, 5.0, 3),
    )


def test_any_dh_arm_matches_mujoco(rng, record_property):
    arm = _random_arm(rng)
    model = stjax.arm_mujoco_model(arm)
    q, qd = _states(rng, arm.n_dof)
    M_mj, bias_mj = _mujoco_terms(model, q, qd)
    ours = _stjax_terms(arm, q, qd, np.zeros_like(q), np.zeros(N_STATES))
    data = mujoco.MjData(model)
    tool = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    e_fk = 0.0
    for qi, T in zip(q, np.asarray(ours["tool"])):
        data.qpos[:] = qi
        mujoco.mj_kinematics(model, data)
        e_fk = max(e_fk, np.max(np.abs(data.site_xpos[tool] - T[:3, 3])))
        e_fk = max(e_fk, np.max(np.abs(data.site_xmat[tool] - T[:3, :3].ravel())))
    errs = {
        "random DH arm: M vs mj_fullM": _max_rel(ours["M"], M_mj),
        "random DH arm: bias_torque vs qfrc_bias-qfrc_passive": _max_rel(ours["bias_rnea"], bias_mj),
        "random DH arm: C qd + G + B qd vs qfrc_bias-qfrc_passive": _max_rel(ours["bias_lagrange"], bias_mj),
        "random DH arm: tool frame (abs, m / rotation entries)": e_fk,
    }
    _check(record_property, errs)


def test_model_carries_exact_paper_inertia(arm_b, mj_model):
    com_b, inertia_b = arm_body_inertias(arm_b)
    for i in range(4):
        body = i + 1  # body 0 is the world
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, mj_model.body_iquat[body])
        R = R.reshape(3, 3)
        I_body = R @ np.diag(mj_model.body_inertia[body]) @ R.T
        atol = 1e-15 * np.max(inertia_b[i])
        np.testing.assert_allclose(I_body, inertia_b[i], rtol=0, atol=atol)
        # Back in DH frame i axes: the paper's Table 1 tensor.
        ca, sa = np.cos(arm_b.alpha[i]), np.sin(arm_b.alpha[i])
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
        np.testing.assert_allclose(Rx.T @ I_body @ Rx, arm_b.inertia[i], rtol=0, atol=atol)
        np.testing.assert_allclose(mj_model.body_ipos[body], com_b[i], rtol=0, atol=1e-15)
        assert mj_model.body_mass[body] == arm_b.mass[i]
    # Link 3 in particular carries Table 1 bit for bit, though Ixx + Izz < Iyy.
    np.testing.assert_array_equal(mj_model.body_inertia[3], np.diag(arm_b.inertia[2]))
    np.testing.assert_array_equal(mj_model.body_iquat[3], [1.0, 0.0, 0.0, 0.0])
    assert mj_model.body_inertia[3, 0] + mj_model.body_inertia[3, 2] < mj_model.body_inertia[3, 1]
    # The plain XML is MuJoCo's balanced approximation (all three moments set to their mean) ...
    balanced = mujoco.MjModel.from_xml_string(stjax.arm_to_mjcf(arm_b))
    np.testing.assert_allclose(balanced.body_inertia[3], np.full(3, np.trace(arm_b.inertia[2]) / 3))
    # ... which would fail the cross-check: the write-back is what makes MuJoCo and stjax comparable.
    q = np.array([0.3, -0.4, 1.1, 0.7])
    M_bal, _ = _mujoco_terms(balanced, q[None], np.zeros((1, 4)))
    M_exact, _ = _mujoco_terms(mj_model, q[None], np.zeros((1, 4)))
    assert _rel(M_bal[0], M_exact[0]) > 1e-3


def test_dh_frames_match_link_transforms(arm_b, mj_model, batch, record_property):
    data = mujoco.MjData(mj_model)
    tool = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    frames = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, f"frame{i}") for i in range(5)]
    e_pos = e_rot = e_tool = 0.0
    for qi, T_tool in zip(batch["q"], np.asarray(batch["tool"])):
        data.qpos[:] = qi
        mujoco.mj_kinematics(mj_model, data)
        e_tool = max(e_tool, np.max(np.abs(data.site_xpos[tool] - T_tool[:3, 3])))
        e_tool = max(e_tool, np.max(np.abs(data.site_xmat[tool] - T_tool[:3, :3].ravel())))
        T = np.asarray(stjax.link_transforms(arm_b, qi))
        for i, s in enumerate(frames):
            e_pos = max(e_pos, np.max(np.abs(data.site_xpos[s] - T[i, :3, 3])))
            e_rot = max(e_rot, np.max(np.abs(data.site_xmat[s] - T[i, :3, :3].ravel())))
    reach = float(np.sum(np.abs(arm_b.a)) + np.sum(np.abs(arm_b.d)))
    errs = {
        "tool site vs forward_kinematics (abs, m / rotation entries)": e_tool,
        "DH frame sites vs link_transforms, positions / reach": e_pos / reach,
        "DH frame sites vs link_transforms, rotation entries (abs)": e_rot,
    }
    _check(record_property, errs)


class _PD(eqx.Module):
    """``tau = tau0 + kp (q_ref - q) - kd qd`` [N m]; constant torque ``tau0`` when ``kp = kd = 0``."""

    tau0: jax.Array
    kp: jax.Array
    kd: jax.Array
    q_ref: jax.Array

    def __call__(self, x):
        n = self.tau0.shape[0]
        return self.tau0 + self.kp * (self.q_ref - x[:n]) - self.kd * x[n:]


_RK4_A = np.array([0.0, 0.5, 0.5, 1.0])
_RK4_B = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0


def _rk4_rollout(plant, policy, x0, dt, n_steps):
    """Classic RK4 with the torque re-evaluated at every stage; the stages are a ``scan`` so that the plant's
    dynamics is traced (and compiled) once rather than four times per step."""
    no_disturbance = stjax.NoDisturbance()

    def f(x):
        return plant.dynamics(x, policy(x), 0.0, no_disturbance)

    def step(x, _):
        def stage(carry, ab):
            k, acc = carry
            a, b = ab
            k = f(x + (a * dt) * k)
            return (k, acc + b * k), None

        zero = jnp.zeros_like(x)
        (_, acc), _ = jax.lax.scan(stage, (zero, zero), (_RK4_A, _RK4_B))
        x = x + dt * acc
        return x, x

    return jax.lax.scan(step, x0, None, length=n_steps)[1]


_rollout = _jit(_rk4_rollout, static_argnums=(3, 4))
DT, N_STEPS = 1e-3, 400
Q0 = np.array([0.2, -0.3, 1.2, -0.9])
QD0 = np.array([0.5, 0.0, -0.5, 1.0])


def test_open_loop_trajectory_matches_mj_step(arm_b, mj_model, record_property):
    assert mj_model.opt.timestep == DT and mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    tau = np.array([0.02, 0.5, 0.2, 0.05])
    data = mujoco.MjData(mj_model)
    data.qpos[:] = Q0
    data.qvel[:] = QD0
    data.ctrl[:] = tau  # unit-gear motors: qfrc_actuator = ctrl, held over the RK4 stages
    traj_mj = []
    for _ in range(N_STEPS):
        mujoco.mj_step(mj_model, data)
        traj_mj.append(np.concatenate([data.qpos, data.qvel]))
    traj_mj = np.stack(traj_mj)
    policy = _PD(jnp.asarray(tau), jnp.zeros(4), jnp.zeros(4), jnp.zeros(4))
    traj = np.asarray(_rollout(stjax.ManipulatorPlant(arm=arm_b), policy, jnp.concatenate([Q0, QD0]), DT, N_STEPS))
    assert np.max(np.abs(traj[-1, :4] - Q0)) > 0.5  # the arm really moves (falls and swings) in these 0.4 s
    errs = _trajectory_errors(f"open-loop RK4 trajectory vs mj_step ({N_STEPS} steps, dt={DT})", traj, traj_mj)
    _check(record_property, errs)


@pytest.fixture(scope="module")
def mjx_plant(arm_b):
    return stjax.MJXManipulatorPlant.from_arm(arm_b)


def test_mjx_plant_matches_analytical_plant_jit_vmap(mjx_plant, batch, record_property):
    assert mjx_plant.n_dof == 4
    x = jnp.concatenate([batch["q"], batch["qd"]], axis=1)

    @_jit
    def mjx_eval(plant, x, tau, t):
        dyn = jax.vmap(lambda x_, tau_, t_: plant.dynamics(x_, tau_, t_, _Disturbance()))(x, tau, t)
        return dyn, jax.vmap(plant.workspace_position)(x[:, :4])

    x_dot, tool = mjx_eval(mjx_plant, x, batch["tau"], batch["t"])
    assert x_dot.shape == (N_STATES, 8) and x_dot.dtype == jnp.float64
    np.testing.assert_array_equal(x_dot[:, :4], batch["qd"])
    errs = {
        "MJXManipulatorPlant.dynamics qdd vs ManipulatorPlant.dynamics (jit+vmap)": _max_rel(
            x_dot[:, 4:], batch["x_dot"][:, 4:]
        ),
        "MJXManipulatorPlant.workspace_position vs forward_kinematics (abs, m)": float(
            np.max(np.abs(tool - batch["tool"][:, :3, 3]))
        ),
    }
    _check(record_property, errs)


def test_mjx_closed_loop_trajectory_matches_analytical_plant(arm_b, mjx_plant, record_property):
    q_ref = jnp.array([0.5, 0.2, 0.9, -0.6])
    policy = _PD(jnp.array([0.0, 0.6, 0.25, 0.05]), jnp.full(4, 2.0), jnp.full(4, 0.1), q_ref)
    x0 = jnp.concatenate([Q0, QD0])
    traj_ref = np.asarray(_rollout(stjax.ManipulatorPlant(arm=arm_b), policy, x0, DT, N_STEPS))
    traj_mjx = np.asarray(_rollout(mjx_plant, policy, x0, DT, N_STEPS))
    assert np.max(np.abs(traj_ref[-1, :4] - Q0)) > 0.1
    errs = _trajectory_errors(f"MJX vs analytical closed-loop (PD) RK4 trajectory ({N_STEPS} steps)", traj_mjx,
                              traj_ref)
    _check(record_property, errs)


def test_errors(arm_b, mjx_plant):
    with pytest.raises(ValueError, match="timestep"):
        stjax.arm_to_mjcf(arm_b, timestep=0.0)
    with pytest.raises(ValueError, match="positive definite"):
        stjax.arm_to_mjcf(eqx.tree_at(lambda a: a.inertia, arm_b, -arm_b.inertia))
    with pytest.raises(ValueError, match="mass"):
        stjax.arm_mujoco_model(eqx.tree_at(lambda a: a.mass, arm_b, np.array([0.1, 0.0, 0.1, 0.1])))
    with pytest.raises(ValueError, match="damping"):
        stjax.arm_to_mjcf(eqx.tree_at(lambda a: a.friction, arm_b, -arm_b.friction))
    with pytest.raises(ValueError, match="not a concrete array"):
        jax.jit(lambda a: len(stjax.arm_to_mjcf(a)))(arm_b)
    with pytest.raises(ValueError, match="batched arm"):
        stjax.arm_to_mjcf(jax.tree_util.tree_map(lambda v: np.stack([v, v]), arm_b))
    with pytest.raises(ValueError, match=r"`x` must have shape \(8,\)"):
        mjx_plant.dynamics(jnp.zeros(4), jnp.zeros(4), 0.0, stjax.NoDisturbance())
    with pytest.raises(ValueError, match="tau_max"):
        stjax.MJXManipulatorPlant.from_arm(arm_b, tau_max=np.ones(3))
