"""What the batch engines ask of a plant and a disturbance: the forms they state (``plant.rigid_arm()``,
``disturbance.closed_form()``), not their classes. A user's plant or disturbance that states a form runs on the CPU
fast path and the GPU kernel; one that redefines what the form stands for without stating its own falls back to the
general engine (the plant) or to the fast path's ``vmap`` of its call (the disturbance), with the reason.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax import engines
from stjax.disturbances.base import CosineForm, ZeroForm
from stjax.plants.base import RigidArm

KW = dict(horizon=0.005, dt=1e-3, integrator="euler")


class StiffPlant(stjax.ManipulatorPlant):
    """Another plant (a joint spring added): the rigid-arm form no longer describes it."""

    def dynamics(self, x, tau, t, disturbance):
        return super().dynamics(x, tau - 0.1 * x[: self.n_dof], t, disturbance)


class VouchedPlant(StiffPlant):
    """A subclass that states the form itself (here wrongly, to show that the engines take its word)."""

    def rigid_arm(self):
        return RigidArm(self.arm, self.tau_max)


class PhaseDisturbance(stjax.Disturbance):
    """A user's disturbance of its own class: the arm paper's cosine with a phase per joint, stating its form (scalar
    fields shared by a batch)."""

    amplitude: jax.Array
    phase: jax.Array

    def __call__(self, t, q, qd):
        return -self.amplitude * jnp.cos(2.0 * t + 0.5 * q + 0.2 * qd + self.phase)

    def closed_form(self):
        return CosineForm(self.amplitude, 2.0, 0.5, 0.2, self.phase)


class DoubledCosine(stjax.CosineStateDisturbance):
    """Another formula on the cosine class's fields: its inherited form would be wrong, so it states none."""

    def __call__(self, t, q, qd):
        return 2.0 * super().__call__(t, q, qd)


class Silent(stjax.NoDisturbance):
    def __call__(self, t, q, qd=None):
        return jnp.ones_like(q)


def _support(plant, ctrl, task, dist):
    p = engines.make_problem(plant, ctrl, task, dist, batch_size=2, **KW)
    return {name: engines.ENGINES[name].supported(p) for name in ("fast", "pallas")}, engines.select_engine(p)


def _phase_pair(B=2):
    phase = jnp.asarray(np.random.default_rng(0).uniform(0.0, 2 * np.pi, (B, 4)))
    amp = jnp.full((B, 4), 0.8)
    full = lambda v: jnp.full((B, 4), v)  # noqa: E731
    return PhaseDisturbance(amp, phase), stjax.CosineStateDisturbance(amp, full(2.0), full(0.5), full(0.2), phase)


def test_a_plant_is_taken_by_its_rigid_arm_form(loop):
    plant, ctrl, task = loop
    stiff = StiffPlant(plant.arm)
    for p, ok in ((plant, True), (stiff, False), (VouchedPlant(plant.arm), True)):
        support, chosen = _support(p, ctrl, task, None)
        for name, (yes, why) in support.items():
            assert yes is ok, (type(p).__name__, name, why)
            assert ok or ("StiffPlant" in why and "rigid_arm()" in why)
        assert chosen == ("fast" if ok else "generic")
    assert stiff.rigid_arm() is None and plant.rigid_arm() == RigidArm(plant.arm, plant.tau_max)
    with pytest.raises(ValueError, match="backend='fast' is not available.*StiffPlant"):
        stjax.simulate_batch(stiff, ctrl, task, None, batch_size=2, backend="fast", **KW)


def test_a_disturbance_is_taken_by_its_closed_form(loop):
    plant, ctrl, task = loop
    user, cls = _phase_pair()
    assert isinstance(stjax.NoDisturbance().closed_form(), ZeroForm)
    assert cls.closed_form() == CosineForm(cls.amplitude, cls.omega, cls.q_gain, cls.qd_gain, cls.phase)
    for d in (None, user, cls):
        assert _support(plant, ctrl, task, d)[0] == {"fast": (True, ""), "pallas": (True, "")}
    doubled = DoubledCosine(*cls.closed_form())
    for d, name in ((doubled, "DoubledCosine"), (Silent(), "Silent"),
                    (stjax.SumOfSines(np.ones((4, 2)), np.ones((4, 2)), np.zeros((4, 2))), "SumOfSines")):
        assert d.closed_form() is None
        support, chosen = _support(plant, ctrl, task, d)
        assert support["fast"] == (True, "") and chosen == "fast"  # the fast path calls it under vmap
        ok, why = support["pallas"]
        assert not ok and name in why and "closed form" in why


@pytest.mark.slow  # four compiles of the fast path and the interpreted kernel (~2 min on 2 loaded cores)
def test_forms_run_as_the_classes_do(loop):
    """A user's disturbance stating the cosine form gives bit-for-bit the results of the cosine class on the fast
    path and the interpreted kernel; a cosine subclass with another formula runs on the fast path by its own call
    (agreeing with the general engine)."""
    plant, ctrl, task = loop
    user, cls = _phase_pair()
    for be, extra in (("fast", {}), ("pallas", dict(interpret=True, block=2))):
        a, b = (stjax.simulate_batch(plant, ctrl, task, d, backend=be, **KW, **extra) for d in (user, cls))
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
            np.testing.assert_array_equal(x, y, err_msg=be)
    doubled = DoubledCosine(*cls.closed_form())
    fast, gen, plain = (stjax.simulate_batch(plant, ctrl, task, d, backend=be, **KW)
                        for d, be in ((doubled, "fast"), (doubled, "generic"), (cls, "fast")))
    np.testing.assert_allclose(fast.final_state, gen.final_state, rtol=1e-12, atol=1e-14)
    assert np.abs(np.asarray(fast.final_state - plain.final_state)).max() > 1e-9


class ScaledPhase(PhaseDisturbance):
    """A form that computes with the fields (still a cosine)."""

    def closed_form(self):
        return CosineForm(0.5 * self.amplitude, 2.0, 0.5, 0.2, self.phase + 1.0)


def test_monte_carlos_question_is_answered_for_shapes_only(loop):
    """stjax.monte_carlo asks the engines about a disturbance of shapes only (jax.eval_shape of the family): a form
    that computes with its fields answers there too (traced abstractly), and the kernel is chosen."""
    from stjax import montecarlo as mc

    plant, ctrl, task = loop
    shapes = jax.eval_shape(lambda: ScaledPhase(jnp.full(4, 0.8), jnp.zeros(4)))
    assert mc.resolve_backend(plant, ctrl, disturbance=shapes, prefer_kernel=True, horizon=0.01, dt=1e-3) == "pallas"
