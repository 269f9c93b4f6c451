"""The random-phase training family of the arm paper's disturbance and its per-joint perturbation-rate bound.

The arm paper (Ibarra et al. 2022, eq. 11 and its simulations) uses ``F = -0.8 cos(2t + 0.5 q + 0.2 qd)`` N m per
joint. The *random-phase family* keeps the paper's frequency and state coupling and draws, per joint and
independently, a phase ``phi ~ U[0, 2 pi)`` and an amplitude ``A ~ U[0, A_max]`` (``A_max = 0.8`` N m):

    F_i = -A_i cos(2 t + 0.5 q_i + 0.2 qd_i + phi_i).

:func:`stjax.random_cosine_disturbance` expresses exactly this family when its frequency and couplings are given
as degenerate ranges; :func:`random_phase_disturbance` is that call, named, so that recipes and reports refer to
one definition.

Perturbation rate. With the arm's super-twisting torque the sliding variable obeys the canonical form with the
matched perturbation ``M(q)^-1 F`` whose time derivative ``phi = d/dt (M^-1 F)`` must be bounded by ``L`` (per joint
``L_i``) for the Seeber-Horn certificate. Along the reference ``(q*, qd*, qdd*)``:

    phi_i = sum_j [ -(d/dt M^-1)_ij A_j cos(theta_j) + (M^-1)_ij A_j theta_j' sin(theta_j) ],
    theta_j = 2 t + 0.5 q_j + 0.2 qd_j + phi_j,  theta_j' = 2 + 0.5 qd_j + 0.2 qdd_j.

The phases are independent per joint, so the supremum over the family is attained term by term:
``sup |phi_i| = sum_j A_max sqrt((d/dt M^-1)_ij^2 + ((M^-1)_ij theta_j')^2)`` — exact, not sampled
(:func:`family_rate_bound`, ``"worst"``). A sampled maximum over drawn realisations is given beside it
(``"sampled"``). Both are *along the reference*: off the reference (once tracking degrades) the coupling raises
the rate further, which no bound along the reference covers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..disturbances.arm import random_phase_disturbance
from ..plants.manipulator import mass_matrix
from ..stability import arm_perturbation_derivative
from ..tasks import time_derivatives

__all__ = ["random_phase_disturbance", "family_rate_bound", "RANDOM_PHASE_FAMILY"]

# Parameters of the training family, in words and numbers (written into reports).
RANDOM_PHASE_FAMILY = {
    "name": "random-phase arm-paper disturbance",
    "formula": "F_i = -A_i cos(omega t + q_gain q_i + qd_gain qd_i + phi_i), per joint, independent draws",
    "omega": 2.0,
    "q_gain": 0.5,
    "qd_gain": 0.2,
    "phase": [0.0, 2 * np.pi],
    "amplitude": [0.0, 0.8],
}


def _minv_and_rate(arm, q, qd):
    minv = lambda q: jnp.linalg.inv(mass_matrix(arm, q))  # noqa: E731
    return jax.jvp(minv, (q,), (qd,))


def family_rate_bound(arm, task, *, horizon=19.0, n_times=1901, max_amplitude=0.8, omega=2.0, q_gain=0.5,
                      qd_gain=0.2, n_samples=1024, key=None) -> dict:
    """Per-joint perturbation-rate bound ``L_i`` of the random-phase family along the task's reference.

    Returns ``{"worst": (n,), "sampled": (n,), "nominal": (n,), "t_worst": (n,), "n_times", "n_samples"}`` (NumPy):
    ``worst`` is the exact supremum over phases and amplitudes at the sampled times (module docstring),
    ``sampled`` the maximum over ``n_samples`` drawn realisations (key ``key``, default ``PRNGKey(0)``) of
    ``|d/dt (M^-1 F)|`` by :func:`stjax.arm_perturbation_derivative` (``None`` for ``n_samples=0``), ``nominal``
    the same for the paper's own
    ``F = -0.8 cos(2t + 0.5 q + 0.2 qd)`` (phase 0, amplitude ``max_amplitude``).
    """
    ts = jnp.linspace(0.0, horizon, n_times)
    # Compiled, every step: op by op, this set-up dispatched about 120 small XLA compilations (12.7 s of a GPU run's
    # 15 s set-up, results/tuning/gpu_check_h100).
    refs = jax.jit(jax.vmap(lambda t: time_derivatives(task, t, 2)))(ts)
    q, qd, qdd = refs[:, 0], refs[:, 1], refs[:, 2]

    def worst_at(q, qd, qdd):
        minv, dminv = _minv_and_rate(arm, q, qd)
        theta_dot = omega + q_gain * qd + qd_gain * qdd
        return jnp.sum(max_amplitude * jnp.sqrt(dminv**2 + (minv * theta_dot[None, :]) ** 2), axis=1)

    worst_t = jax.jit(jax.vmap(worst_at))(q, qd, qdd)
    key = jax.random.PRNGKey(0) if key is None else key
    dists = jax.jit(jax.vmap(lambda k: random_phase_disturbance(k, arm.n_dof, max_amplitude=max_amplitude, omega=omega,
                                                                q_gain=q_gain, qd_gain=qd_gain)))(
        jax.random.split(key, max(n_samples, 1)))

    def one(F):
        rates = jax.vmap(lambda t, a, b, c: arm_perturbation_derivative(arm, F, t, a, b, c))(ts, q, qd, qdd)
        return jnp.abs(rates).max(0)

    sampled = jax.jit(lambda d: jax.lax.map(one, d, batch_size=64))(dists).max(0) if n_samples > 0 else None
    nominal_F = random_phase_disturbance(jax.random.PRNGKey(0), arm.n_dof, max_amplitude=max_amplitude)
    nominal_F = type(nominal_F)(jnp.full(arm.n_dof, max_amplitude), jnp.full(arm.n_dof, omega),
                                jnp.full(arm.n_dof, q_gain), jnp.full(arm.n_dof, qd_gain), jnp.zeros(arm.n_dof))
    nominal = jax.jit(one)(nominal_F)
    w = np.asarray(worst_t)
    return {
        "worst": w.max(0), "t_worst": np.asarray(ts)[w.argmax(0)],
        "sampled": None if sampled is None else np.asarray(sampled),
        "nominal": np.asarray(nominal), "n_times": int(n_times), "n_samples": int(n_samples),
        "along": "reference (q*, qd*, qdd*) of the task",
    }
