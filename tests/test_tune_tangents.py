"""The engine the tuner's pathwise and mixed estimators differentiate (TuningProblem.tangent_backend): the CPU fast
path here, the GPU kernel (forward-mode tangents through its custom_jvp) on a GPU or where the problem names it,
the general engine where neither runs the loop; and the pathwise gradient through each agrees with the general
engine's."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax.tune import TuningProblem
from stjax.tune.tuner import pathwise_objective_grad


def _problem(arm, **sim):
    """A tiny tuning problem of the plain law (scalar gains, 3 raw parameters) at a design that tracks."""
    plant = stjax.ManipulatorPlant(arm, tau_max=jnp.full(4, 2.5))
    return TuningProblem(
        plant, stjax.arm_paper_task(arm), lambda k: stjax.random_phase_disturbance(k, 4),
        lambda p, smooth_width=None: stjax.arm_super_twisting(arm, k1=p["k1"], k2=p["k2"], slope=p["slope"],
                                                              smooth_width=smooth_width),
        {"k1": 80.0, "k2": 3000.0, "slope": 20.0}, horizon=0.03, dt=1e-3, transient_s=0.015, **sim)


def test_tangent_backend_picks_the_fastest_engine_with_tangents(arm, monkeypatch):
    prob = _problem(arm)
    assert prob.tangent_backend(0.05) == "fast"  # CPU: the fast path
    assert prob.replace(backend="pallas", interpret=True).tangent_backend(0.05) == "pallas"
    assert prob.replace(backend="generic").tangent_backend(0.05) == "generic"
    assert prob.replace(integrator="sdirk2").tangent_backend(0.05) == "generic"  # no batch engine runs it
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert prob.tangent_backend(0.05) == "pallas"  # a GPU: the kernel
    assert prob.replace(integrator="sdirk2").tangent_backend(0.05) == "generic"


@pytest.mark.slow  # the pathwise Jacobian compiled for three engines, one of them the interpreted kernel
def test_pathwise_gradient_through_each_engine_agrees_with_the_general_engine(arm):
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    width = jnp.asarray(0.05)
    prob = _problem(arm)

    def grad(p):
        g, _, info = jax.jit(lambda r: pathwise_objective_grad(p, r, keys, width))(p.raw0)
        return np.asarray(g), float(info["objective"]), float(info["dropped"])

    g_gen, f_gen, _ = grad(prob.replace(backend="generic"))
    assert np.all(np.abs(g_gen) > 0)
    for p in (prob, prob.replace(backend="pallas", interpret=True, block=2)):
        g, f, dropped = grad(p)
        assert dropped == 0.0
        np.testing.assert_allclose(f, f_gen, rtol=1e-10)
        np.testing.assert_allclose(g, g_gen, rtol=1e-8, atol=1e-8 * np.abs(g_gen).max())
