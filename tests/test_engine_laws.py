"""Every arm law on every engine, through the one protocol the engines query (stjax.control.arm.arm_law): the plain
and the conditioned super-twisting controllers on the CPU fast path and the (interpreted) GPU kernel against the
general engine, float64, with the torque limit active; the law's own sample is what stjax.simulate runs.

Kept short (20 RK4 samples, 4 realisations, blocks of 4): the general engine's compile dominates.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import engines
from stjax.control.arm import arm_law

LIM = 1.2  # N m: the paper's gains saturate at this limit in the first samples
KW = dict(horizon=0.02, dt=1e-3, transient_s=0.01)


def _family(key):
    from stjax.tune.family import random_phase_disturbance

    return random_phase_disturbance(key, 4)


@pytest.fixture(scope="module")
def setting(arm):
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, LIM))
    task = stjax.arm_paper_task(arm)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    dist = jax.vmap(_family)(keys)
    laws = {"plain": stjax.arm_super_twisting(arm),
            "conditioned": stjax.arm_conditioned_st(arm, tau_max=np.full(4, LIM))}
    return plant, task, dist, laws


@pytest.fixture(scope="module")
def runs(setting):
    plant, task, dist, laws = setting
    return {(law, be): stjax.simulate_batch(plant, c, task, dist, backend=be, **KW, **extra)
            for law, c in laws.items()
            for be, extra in (("generic", {}), ("fast", {}), ("pallas", dict(interpret=True, block=4)))}


@pytest.mark.parametrize("law", ["plain", "conditioned"])
def test_both_batch_engines_support_the_law(setting, law):
    plant, task, dist, laws = setting
    p = engines.make_problem(plant, laws[law], task, dist, batch_size=4, **KW)
    for name in ("fast", "pallas"):
        assert engines.ENGINES[name].supported(p) == (True, ""), name


@pytest.mark.parametrize("law", ["plain", "conditioned"])
def test_engines_agree_with_the_general_engine(runs, law):
    """Final state and IAE to 1e-9 relative (and every other metric), statuses equal, with the limit active."""
    ref = runs[(law, "generic")]
    assert np.asarray(ref.metrics["saturation_fraction"]).max() > 0.1  # the limit acts
    for be in ("fast", "pallas"):
        out = runs[(law, be)]
        np.testing.assert_allclose(out.final_state, ref.final_state, rtol=1e-9, atol=0, err_msg=be)
        for k in ("iae_integral", "iae_sum"):
            np.testing.assert_allclose(out.metrics[k], ref.metrics[k], rtol=1e-9, atol=0, err_msg=(be, k))
        for k in ref.metrics:
            np.testing.assert_allclose(out.metrics[k], ref.metrics[k], rtol=1e-9, atol=1e-12, err_msg=(be, k))
        np.testing.assert_allclose(out.final_cstate, ref.final_cstate, rtol=1e-9, atol=1e-9, err_msg=be)
        np.testing.assert_array_equal(out.status, ref.status)


def test_conditioning_acts(runs):
    """The conditioned integrator is not the plain one here (so the agreement above is of the conditioned law)."""
    for be in ("generic", "fast", "pallas"):
        d = np.abs(np.asarray(runs[("plain", be)].final_cstate - runs[("conditioned", be)].final_cstate)).max()
        assert d > 1.0, be


def test_conditioned_kernel_without_the_shared_stage(setting):
    """The kernel's other route (the controller's own kinematics pass, not the first RK4 stage's mass matrix:
    same_arm=False) and a zero-order hold over 2 steps, against the fast path (Euler: a short compile)."""
    plant, task, dist, laws = setting
    kw = dict(horizon=0.02, dt=1e-3, Ts=2e-3, integrator="euler", transient_s=0.01)
    c = laws["conditioned"]
    ker = stjax.simulate_batch(plant, c, task, dist, backend="pallas", interpret=True, block=4, same_arm=False, **kw)
    fast = stjax.simulate_batch(plant, c, task, dist, backend="fast", **kw)
    assert np.asarray(fast.metrics["saturation_fraction"]).max() > 0.1
    np.testing.assert_allclose(ker.final_state, fast.final_state, rtol=1e-11, atol=0)
    np.testing.assert_allclose(ker.final_cstate, fast.final_cstate, rtol=1e-11, atol=1e-11)
    for k in fast.metrics:
        np.testing.assert_allclose(ker.metrics[k], fast.metrics[k], rtol=1e-11, atol=1e-13, err_msg=k)


def test_the_protocol(loop, arm):
    """What the engines ask of a controller: an ArmLaw (its nominal model, its per-joint parameters, its exponent or
    None where the law fixes it at -1/2) or a reason; the conditioned law no longer pretends to have an exponent."""
    plant, ctrl, task = loop
    law, why = arm_law(ctrl)
    assert why == "" and law.nominal is ctrl.surface.nominal and set(law.gains) == {"k1", "k2", "lam", "slope"}
    assert law.lam is ctrl.reaching_law.lam
    cst = stjax.arm_conditioned_st(arm)
    law, _ = arm_law(cst)
    assert law.lam is None and set(law.gains) == {"k1", "k2", "slope", "tau_max"}
    assert not hasattr(cst, "lam")
    assert engines.exponent_form(cst) is engines.Exponent.CLASSIC
    none, why = arm_law(stjax.arm_pd_plus(arm))
    assert none is None and "PDPlus" in why
    smc = stjax.SlidingModeController(ctrl.surface, stjax.FirstOrderSMC(k=1.0))
    none, why = arm_law(smc)
    assert none is None and "FirstOrderSMC" in why
    p = engines.make_problem(plant, smc, task, None, batch_size=2, horizon=0.01, dt=1e-3)
    assert engines.select_engine(p) == "generic"


def test_simulate_runs_the_laws_own_sample(arm):
    """stjax.simulate calls the conditioned controller, which is the law's reach and command over one realisation's
    joints: the same values as the protocol's vector form, and the plain law's where the limit is far."""
    from stjax.control.arm import vector_sample

    task = stjax.arm_paper_task(arm)
    refs = stjax.time_derivatives(task, 0.0, 2)
    y = jnp.concatenate([refs[0] + jnp.array([0.0, 0.05, -0.05, 0.1]), refs[1]])
    z = jnp.array([0.0, 50.0, -80.0, 300.0])
    far = stjax.arm_conditioned_st(arm, tau_max=np.full(4, 1e6))
    out = far(z, 0.0, y, refs)
    law, _ = arm_law(far)
    np.testing.assert_array_equal(out.tau, vector_sample(law, z, y, refs).tau)
    plain = stjax.arm_super_twisting(arm)(z, 0.0, y, refs)
    np.testing.assert_allclose(out.tau, plain.tau, rtol=1e-14)
    np.testing.assert_array_equal(out.cstate_dot, plain.cstate_dot)
