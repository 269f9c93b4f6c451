"""The implicit and conditioned-implicit super-twisting arm laws on every engine, through the one protocol the engines
query (stjax.control.arm.arm_law): the CPU fast path and the (interpreted) GPU kernel against the general engine,
float64, with the torque limit active (as tests/test_engine_laws.py does for the explicit laws).

Kept short (20 RK4 samples, 4 realisations, blocks of 4, a joint-space sine task started off the reference): the
general engine's compile dominates.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import engines
from stjax.control.arm import arm_law
from stjax.engines import cpu_fast

LIM = 1.2  # N m: the start 0.05 rad off the reference saturates joints in the first samples
KW = dict(horizon=0.02, dt=1e-3, transient_s=0.01)
ENGINE_RUNS = (("generic", {}), ("fast", {}), ("pallas", dict(interpret=True, block=4)))


def _task():
    return stjax.SineJointTask(amplitude=np.full(4, 0.3), omega=np.array([1.0, 1.3, 1.6, 1.9]), phase=np.zeros(4),
                               offset=np.array([0.0, 0.6, -0.9, 0.4]))


def _family(key):
    from stjax.tune.family import random_phase_disturbance

    return random_phase_disturbance(key, 4)


@pytest.fixture(scope="module")
def setting(arm):
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, LIM))
    task = _task()
    dist = jax.vmap(_family)(jax.random.split(jax.random.PRNGKey(3), 4))
    refs0 = stjax.time_derivatives(task, 0.0, 2)
    x0 = jnp.concatenate([refs0[0] + jnp.array([0.05, -0.05, 0.05, -0.05]), refs0[1]])
    laws = {"implicit": stjax.arm_implicit_st(arm),
            "conditioned_implicit": stjax.arm_conditioned_implicit_st(arm, tau_max=np.full(4, LIM))}
    return plant, task, dist, x0, laws


@pytest.fixture(scope="module")
def runs(setting):
    plant, task, dist, x0, laws = setting
    return {(law, be): stjax.simulate_batch(plant, c, task, dist, x0=x0, backend=be, **KW, **extra)
            for law, c in laws.items() for be, extra in ENGINE_RUNS}


@pytest.mark.parametrize("law", ["implicit", "conditioned_implicit"])
def test_both_batch_engines_support_the_law(setting, law):
    plant, task, dist, x0, laws = setting
    p = engines.make_problem(plant, laws[law], task, dist, x0=x0, batch_size=4, **KW)
    for name in ("fast", "pallas"):
        assert engines.ENGINES[name].supported(p) == (True, ""), name
    assert engines.select_engine(p) == "fast"
    assert engines.select_engine(p, prefer_kernel=True) == "pallas"
    assert engines.exponent_form(laws[law]) is engines.Exponent.CLASSIC


def _agree(out, ref, rtol, label):
    np.testing.assert_allclose(out.final_state, ref.final_state, rtol=rtol, atol=0, err_msg=label)
    for k in ("iae_integral", "iae_sum"):
        np.testing.assert_allclose(out.metrics[k], ref.metrics[k], rtol=rtol, atol=0, err_msg=(label, k))
    for k in ref.metrics:
        np.testing.assert_allclose(out.metrics[k], ref.metrics[k], rtol=rtol, atol=1e-12, err_msg=(label, k))
    np.testing.assert_allclose(out.final_cstate, ref.final_cstate, rtol=rtol, atol=1e-9, err_msg=label)
    np.testing.assert_array_equal(out.status, ref.status)


@pytest.mark.parametrize("law", ["implicit", "conditioned_implicit"])
def test_engines_agree_with_the_general_engine(runs, law):
    """Final state and IAE to 1e-9 relative (and every other metric), statuses equal, with the limit active
    (measured: 1.4e-14 relative in the final state, 1.0e-15 in the IAE)."""
    ref = runs[(law, "generic")]
    assert np.asarray(ref.metrics["saturation_fraction"]).max() > 0.1  # the limit acts
    for be in ("fast", "pallas"):
        _agree(runs[(law, be)], ref, 1e-9, be)


def test_conditioning_acts(runs):
    """The conditioned implicit integrator is not the plain one here (so the agreement above is of the conditioned
    law's eq. 18 branch), on every engine."""
    for be, _ in ENGINE_RUNS:
        d = np.abs(np.asarray(runs[("implicit", be)].final_cstate - runs[("conditioned_implicit", be)].final_cstate))
        assert d.max() > 0.5, be


@pytest.mark.slow  # three engines at Ts = 2 ms (~31 s of CPU): `pytest -m slow`
def test_batched_conditioned_implicit_with_a_hold_of_two_steps(setting, arm):
    """A batched controller (gains and limit per realisation, as the tuner's populations are), the kernel's other
    route (the controller's own kinematics pass) and a zero-order hold over 2 steps with the law built for Ts = 2 ms:
    fast path and kernel against the general engine (Euler: a short compile)."""
    plant, task, dist, x0, _ = setting
    kw = dict(horizon=0.02, dt=1e-3, Ts=2e-3, integrator="euler", transient_s=0.01)
    k1 = jnp.array([40.0, 63.0, 80.0, 63.0])
    ctrl = jax.vmap(lambda a: stjax.arm_conditioned_implicit_st(arm, k1=a, k2=1980.0, tau_max=np.full(4, LIM),
                                                                 Ts=2e-3))(k1)
    axes = (None, 0, 0, None)
    out = {be: stjax.simulate_batch(plant, ctrl, task, dist, x0=x0, in_axes=axes, backend=be, **kw, **extra)
           for be, extra in (("generic", {}), ("fast", {}), ("pallas", dict(interpret=True, block=4,
                                                                             same_arm=False)))}
    ref = out["generic"]
    assert np.asarray(ref.metrics["saturation_fraction"]).max() > 0.1
    assert len({tuple(r) for r in np.asarray(ref.final_cstate).round(9)}) == 4  # the gains differ
    for be in ("fast", "pallas"):
        _agree(out[be], ref, 1e-9, be)


def test_the_protocol(arm):
    """What the engines get from the implicit laws: an ArmLaw with the surface's nominal model, the per-joint gains
    they pack (no exponent: -1/2 by construction) and the law's own Ts bound into reach/command; the exoskeleton's
    implicit STSMC states none (its surface has no per-joint arm form)."""
    ist = stjax.arm_implicit_st(arm, k1=50.0, k2=1500.0, Ts=2e-3)
    law, why = arm_law(ist)
    assert why == "" and law.nominal is ist.surface.nominal and law.lam is None
    assert set(law.gains) == {"k1", "k2", "slope"} and law.reach.keywords == {"Ts": 2e-3}
    cist = stjax.arm_conditioned_implicit_st(arm, tau_max=2.0)
    law, _ = arm_law(cist)
    assert law.lam is None and set(law.gains) == {"k1", "k2", "slope", "tau_max"}
    assert law.reach.keywords == law.command.keywords == {"Ts": 1e-3}
    none, why = arm_law(stjax.exo_implicit_st())
    assert none is None and "FourthOrderSurface" in why


def test_simulate_runs_the_laws_own_sample(arm):
    """stjax.simulate's sample of the conditioned implicit controller is the law's protocol form over one
    realisation's joints; with the limit far it is the plain implicit law (torque to rounding, integrator exactly)."""
    from stjax.control.arm import vector_sample

    task = _task()
    refs = stjax.time_derivatives(task, 0.3, 2)
    y = jnp.concatenate([refs[0] + jnp.array([0.0, 0.05, -0.05, 0.1]), refs[1]])
    z = jnp.array([0.0, 5.0, -8.0, 3.0])
    far = stjax.arm_conditioned_implicit_st(arm, tau_max=np.full(4, 1e6))
    out = far(z, 0.3, y, refs)
    np.testing.assert_array_equal(out.tau, vector_sample(arm_law(far)[0], z, y, refs).tau)
    plain = stjax.arm_implicit_st(arm)
    p_out = plain(z, 0.3, y, refs)
    np.testing.assert_allclose(out.tau, p_out.tau, rtol=1e-13)
    np.testing.assert_array_equal(out.cstate_dot, p_out.cstate_dot)
    np.testing.assert_allclose(vector_sample(arm_law(plain)[0], z, y, refs).tau, p_out.tau, rtol=1e-13)


def test_batch_engines_check_the_laws_period_for_a_batched_controller(setting, arm):
    """A batched population of implicit laws built for 1 ms in a loop sampled at 2 ms: every engine refuses it with
    the law's own one-line error (the batch engines trace validate per design, as the general engine's vmap does);
    the same population at its own period, and with check=False (as stjax.simulate's), passes the checks."""
    plant, task, dist, x0, _ = setting
    k1 = jnp.array([40.0, 63.0, 80.0, 63.0])
    for build in (lambda a: stjax.arm_implicit_st(arm, k1=a),
                  lambda a: stjax.arm_conditioned_implicit_st(arm, k1=a, tau_max=np.full(4, LIM))):
        ctrl = jax.vmap(build)(k1)
        errors = set()
        for be, extra in ENGINE_RUNS:
            with pytest.raises(ValueError, match="built for Ts = 0.001 s but the loop samples at Ts = 0.002 s") as e:
                stjax.simulate_batch(plant, ctrl, task, dist, x0=x0, in_axes=(None, 0, 0, None), backend=be,
                                     horizon=0.01, dt=1e-3, Ts=2e-3, **extra)
            errors.add(str(e.value))
        assert len(errors) == 1 and "\n" not in errors.pop()
        for check, Ts in ((True, 1e-3), (False, 2e-3)):
            p = engines.make_problem(plant, ctrl, task, dist, x0=x0, in_axes=(None, 0, 0, None), horizon=0.01,
                                     dt=1e-3, Ts=Ts, check=check)
            cpu_fast.batch_checks("fast path", p)


def test_batch_engines_check_the_laws_period_for_a_shared_controller(setting):
    plant, task, dist, x0, laws = setting
    for ctrl in laws.values():
        p = engines.make_problem(plant, ctrl, task, dist, x0=x0, horizon=0.01, dt=1e-3, Ts=2e-3)
        with pytest.raises(ValueError, match="built for Ts = 0.001 s but the loop samples at Ts = 0.002 s"):
            cpu_fast.batch_checks("fast path", p)
