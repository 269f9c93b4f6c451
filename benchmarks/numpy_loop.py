"""The baseline a user writes without JAX: plain NumPy, a loop over realisations and a loop over time steps.

The same closed loop as ``stjax.simulate`` (sampled super-twisting at Ts = dt, RK4 plant, the arm paper's
disturbance family, saturation, IAE accumulated online), with the arm's dynamics ported from
``stjax/plants/manipulator.py`` to NumPy: DH link transforms, ``M(q)`` from link Jacobians, ``C qd + G + B qd``
by recursive Newton-Euler, a Cholesky solve. The reference table (IK of the task and its derivatives) is computed
once with stjax and shared, as a NumPy user would precompute it.
"""

from __future__ import annotations

import numpy as np


def arm_to_numpy(arm):
    return {k: np.asarray(getattr(arm, k), np.float64) for k in
            ("d", "a", "alpha", "theta_offset", "mass", "com", "inertia", "friction", "gravity")}


def link_transforms(arm, q):
    T = np.eye(4)
    out = [T]
    for i in range(len(q)):
        th = q[i] + arm["theta_offset"][i]
        ct, st = np.cos(th), np.sin(th)
        ca, sa = np.cos(arm["alpha"][i]), np.sin(arm["alpha"][i])
        A = np.array([[ct, -st * ca, st * sa, arm["a"][i] * ct],
                      [st, ct * ca, -ct * sa, arm["a"][i] * st],
                      [0.0, sa, ca, arm["d"][i]],
                      [0.0, 0.0, 0.0, 1.0]])
        T = T @ A
        out.append(T)
    return out


def _geometry(arm, q):
    T = link_transforms(arm, q)
    n = len(q)
    z = [T[i][:3, 2] for i in range(n)]
    o = [T[i][:3, 3] for i in range(n + 1)]
    R = [T[i + 1][:3, :3] for i in range(n)]
    pc = [R[i] @ arm["com"][i] + o[i + 1] for i in range(n)]
    Iw = [R[i] @ arm["inertia"][i] @ R[i].T for i in range(n)]
    return z, o, R, pc, Iw


def mass_matrix(arm, q, geom=None):
    z, o, R, pc, Iw = geom or _geometry(arm, q)
    n = len(q)
    M = np.zeros((n, n))
    for i in range(n):
        jv = np.zeros((3, n))
        jw = np.zeros((3, n))
        for j in range(i + 1):
            jv[:, j] = np.cross(z[j], pc[i] - o[j])
            jw[:, j] = z[j]
        M += arm["mass"][i] * jv.T @ jv + jw.T @ Iw[i] @ jw
    return 0.5 * (M + M.T)


def rnea(arm, q, qd, qdd, geom=None):
    z, o, R, pc, Iw = geom or _geometry(arm, q)
    n = len(q)
    w = np.zeros(3)
    dw = np.zeros(3)
    a_o = -arm["gravity"]
    forces, moments = [], []
    for i in range(n):
        w_new = w + z[i] * qd[i]
        dw = dw + z[i] * qdd[i] + np.cross(w, z[i] * qd[i])
        w = w_new
        r_c = pc[i] - o[i]
        a_c = a_o + np.cross(dw, r_c) + np.cross(w, np.cross(w, r_c))
        r_o = o[i + 1] - o[i]
        a_o = a_o + np.cross(dw, r_o) + np.cross(w, np.cross(w, r_o))
        f = arm["mass"][i] * a_c
        m = Iw[i] @ dw + np.cross(w, Iw[i] @ w) + np.cross(r_c, f)
        forces.append(f)
        moments.append(m)
    tau = np.zeros(n)
    f_next = np.zeros(3)
    n_next = np.zeros(3)
    for i in reversed(range(n)):
        n_i = moments[i] + n_next + np.cross(o[i + 1] - o[i], f_next)
        f_next = forces[i] + f_next
        n_next = n_i
        tau[i] = z[i] @ n_i
    return tau + arm["friction"] * qd


def forward_dynamics(arm, q, qd, tau):
    geom = _geometry(arm, q)
    M = mass_matrix(arm, q, geom)
    rhs = tau - rnea(arm, q, qd, np.zeros_like(q), geom)
    L = np.linalg.cholesky(M)
    return np.linalg.solve(L.T, np.linalg.solve(L, rhs))


def rk4_step(f, x, t, dt, tau):
    """One classical RK4 step of ``x' = f(x, t, tau)`` with ``tau`` held (the baselines' integrator)."""
    a = f(x, t, tau)
    b = f(x + 0.5 * dt * a, t + 0.5 * dt, tau)
    c = f(x + 0.5 * dt * b, t + 0.5 * dt, tau)
    d = f(x + dt * c, t + dt, tau)
    return x + (dt / 6.0) * (a + 2.0 * b + 2.0 * c + d)


def closed_loop(inverse_dynamics, forward_dynamics, refs, dist, x0, *, dt, k1=63.0, k2=1980.0, slope=2.9,
                tau_max=2.5):
    """One realisation of the super-twisting loop (sampled at dt, RK4, the cosine disturbance), with the rigid-body
    algorithms passed in: ``inverse_dynamics(q, qd, qdd) -> tau`` (friction included) and
    ``forward_dynamics(q, qd, tau) -> qdd``. ``refs``: (n_steps, 3, n) reference table; ``dist``: dict of (n,)
    arrays amplitude, omega, q_gain, qd_gain, phase. Returns the final state, the ST integrator state and the IAE
    sum per joint."""
    n = x0.shape[0] // 2
    x = x0.copy()
    z = np.zeros(n)
    iae = np.zeros(n)
    amp, om, qg, qdg, ph = (dist[k] for k in ("amplitude", "omega", "q_gain", "qd_gain", "phase"))

    def f(x_, t_, tau):
        q, qd = x_[:n], x_[n:]
        F = -amp * np.cos(om * t_ + qg * q + qdg * qd + ph)
        return np.concatenate([qd, forward_dynamics(q, qd, tau - F)])

    for k in range(refs.shape[0]):
        t = k * dt
        q, qd = x[:n], x[n:]
        e, ed = refs[k, 0] - q, refs[k, 1] - qd
        s = ed + slope * e
        u = -k1 * np.sign(s) * np.sqrt(np.abs(s)) + z
        zdot = -k2 * np.sign(s)
        tau = np.clip(inverse_dynamics(q, qd, refs[k, 2] + slope * ed - u), -tau_max, tau_max)
        iae += np.abs(e)
        x = rk4_step(f, x, t, dt, tau)
        z = z + dt * zdot
    return x, z, iae


def simulate_one(arm, refs, dist, x0, **kw):
    """One realisation with this module's NumPy Newton–Euler and Cholesky forward dynamics (see
    :func:`closed_loop`)."""
    return closed_loop(lambda q, qd, qdd: rnea(arm, q, qd, qdd), lambda q, qd, tau: forward_dynamics(arm, q, qd, tau),
                       refs, dist, x0, **kw)


def simulate_batch(arm, refs, dists, x0s, *, dt, **kw):
    """The user's outer loop over realisations."""
    out = [simulate_one(arm, refs, {k: v[i] for k, v in dists.items()}, x0s[i], dt=dt, **kw)
           for i in range(x0s.shape[0])]
    return tuple(np.stack(a) for a in zip(*out))
