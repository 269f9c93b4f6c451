"""The exoskeleton's NumPy baseline of the benchmarks (benchmarks/numpy_exo_loop.py) against stjax, float64.

Two independent implementations of the same loop: the hand-derived flat-output derivatives (``qdd``, ``q^(3)``,
``a``, ``b``) against stjax's nested-``jvp`` ``exo_flat_derivatives`` / ``exo_a_b`` and the NumPy dynamics against
``exo_dynamics`` at random states (relative to the largest entry, <= 1e-12), then a 0.3 s closed loop (30 controller
samples at Ts = 10 ms, 300 RK4 steps) of the benchmark's exo configuration on two realisations of the sum-of-sines
disturbance against ``stjax.simulate_batch(..., backend="generic")``: final state, ST integrator state and IAE sums.
"""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import stjax  # noqa: E402
from benchmarks import numpy_exo_loop as ne  # noqa: E402
from benchmarks.loops import exo_family, exo_loop  # noqa: E402
from stjax import montecarlo as mc  # noqa: E402

DT, TS = 1e-3, 0.01


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("use_link_inertia", [False, True])
def test_hand_derivatives_match_autodiff(use_link_inertia):
    P = stjax.ExoskeletonParams(use_link_inertia=use_link_inertia)
    P = eqx.tree_at(lambda p: p.B, P, np.array([0.03, 0.02]))  # B != default: the a-term's damping is tested
    p = ne.params_to_numpy(P)
    fn = jax.jit(lambda x, tau, w1, w2: (stjax.exo_flat_derivatives(P, x)[2:], stjax.exo_a_b(P, x),
                                          stjax.exo_dynamics(P, x, tau, w1, w2)))
    rng = np.random.default_rng(3)
    err = 0.0
    for _ in range(8):
        x = rng.uniform(-2.0, 2.0, 8)
        tau, w1, w2 = rng.normal(size=(3, 2))
        (qdd, q3), (a, b), xd = fn(jnp.asarray(x), tau, w1, w2)
        qdd_n, q3_n, a_n, b_n = ne.flat_derivatives(p, x)
        xd_n = ne.dynamics(p, x, tau, w1, w2)
        err = max(err, *(_rel(u, v) for u, v in [(qdd_n, qdd), (q3_n, q3), (a_n, a), (b_n, b), (xd_n, xd)]))
    assert err < 1e-12


def test_closed_loop_matches_stjax():
    n_samples, n_real = 30, 2
    _, plant, ctrl, task = exo_loop("float64")  # the benchmark's configuration
    keys = jax.random.split(jax.random.PRNGKey(1), n_real)
    dist = jax.vmap(exo_family)(keys)
    x0 = np.asarray(mc.default_initial_state(plant, task))
    x0s = np.stack([x0, x0 + np.array([0.02, -0.03, 0.1, 0.0, 0.05, 0.0, 0.0, -0.1])])  # the second off the reference
    sol = stjax.simulate_batch(plant, ctrl, task, dist, x0=jnp.asarray(x0s), in_axes=(None, None, 0, 0),
                               horizon=round(n_samples * TS, 9), dt=DT, Ts=TS, backend="generic")
    refs = ne.reference_table(task, n_samples, TS)
    xf, zf, iae = ne.simulate_batch(ne.params_to_numpy(plant.params), refs, ne.disturbance_to_numpy(dist), x0s,
                                    dt=DT, Ts=TS)
    x_ref, z_ref, iae_ref = (np.asarray(v) for v in (sol.final_state, sol.final_cstate, sol.metrics["iae_sum"]))
    assert np.all(np.asarray(sol.status) == 0)
    assert xf.shape == (n_real, 8) and zf.shape == (n_real, 2) and iae.shape == (n_real, 2)
    err_x, err_z, err_i = _rel(xf, x_ref), _rel(zf, z_ref), _rel(iae, iae_ref)
    print(f"\n[numpy-exo] {n_samples} samples x {n_real}: state rel {err_x:.2e}, z rel {err_z:.2e}, "
          f"IAE rel {err_i:.2e}")
    assert np.max(np.abs(zf)) > 1.0  # the loop did something: the integrator moved
    assert err_x < 1e-12
    assert err_z < 1e-12
    assert err_i < 1e-12
