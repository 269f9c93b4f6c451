"""stjax.implicit_st_perturbation: the lumped perturbation a recorded run of the implicit law implies, recovered on
the scalar channel where it is known."""

import jax
import jax.numpy as jnp
import numpy as np

import stjax


def _channel(w, k1, k2, T, x0):
    """The sampled channel x[k+1] = x[k] + T (u[k] + w[k]) under the implicit law: x[0..N]."""

    def body(c, wk):
        x, v = c
        u, v_next = stjax.implicit_st_step(x, v, k1, k2, T)
        return (x + T * (u + wk), v_next), x

    (xN, _), xs = jax.lax.scan(body, (jnp.asarray(x0), jnp.zeros_like(jnp.asarray(x0))), w)
    return jnp.concatenate([xs, xN[None]])


def test_recovers_a_known_lipschitz_perturbation(rng):
    T, L, N = 1e-3, 1.0, 2000
    k1, k2 = np.array([1.5, 3.0]), np.array([1.1, 2.5])
    # two channels (a trailing axis, as the arm's joints), w with |w[k+1] - w[k]| <= L T
    w = np.cumsum(rng.uniform(-L * T, L * T, (N, 2)), axis=0) + np.array([0.3, -0.7])
    x = _channel(jnp.asarray(w), k1, k2, T, np.array([0.2, -0.05]))
    w_hat, u, v = stjax.implicit_st_perturbation(x, k1, k2, T)
    assert w_hat.shape == (N, 2) and u.shape == v.shape == (N + 1, 2)
    np.testing.assert_allclose(np.asarray(w_hat), w, rtol=0, atol=1e-9)
    # the realised rate and eq. 15's late bound |x| <= L_hat T^2, which the random w nearly attains
    L_hat = np.abs(np.diff(np.asarray(w_hat), axis=0)).max(0) / T
    assert np.all(L_hat <= L * (1 + 1e-6)) and np.all(L_hat > 0.99 * L)
    late = np.abs(np.asarray(x)[N // 2:]).max(0)
    assert np.all(late <= L_hat * T * T * (1 + 1e-9)) and np.all(late > 0.9 * L_hat * T * T)
    # the replay needs the law's own gains: others give another u, so another w (not a tautology of its inputs)
    w_bad, _, _ = stjax.implicit_st_perturbation(x, 2 * k1, k2, T)
    assert np.abs(np.asarray(w_bad) - w).max() > 1e-3
