"""The exoskeleton's baseline a user writes without JAX: plain NumPy, a loop over realisations and a loop over time
steps.

The same closed loop as ``stjax.simulate`` for the benchmark suite's exo configuration (``benchmarks/loops.py``'s
``exo_loop`` and ``EXO_OPTS``): the exoskeleton paper's ISTSMC (``stjax.exo_super_twisting()`` defaults: the
fourth-order surface ``c = (125, 75, 15)``, ``k1 = 40``, ``k2 = 200``, ``lam = -0.3``, exact law) sampled with
zero-order hold at ``Ts = 10 dt`` (its integrator state advanced by ``Ts * z_dot`` per sample), the flexible-joint
plant integrated by RK4 at ``dt``, the sum-of-sines disturbance on the link side (``w1``) and the motor side
(``w2``), saturation at ``tau_max`` (``inf`` by default, as the plant's), IAE accumulated online at the control
instants. The dynamics are ported from ``stjax/plants/exoskeleton.py`` to NumPy (the paper's point-mass ``M``,
``C``, ``G``, a 2x2 solve); the flat-output derivatives that stjax takes by nested ``jax.jvp``
(``exo_flat_derivatives``, ``exo_a_b``) are written out by hand: differentiating ``M qdd = K (theta - q) - C qd - G``
twice along the nominal vector field gives ``q^(3)`` and ``q^(4) = a(x) + b(x) tau`` in closed form. The reference
table (the task and its four derivatives at the control instants) is computed once with stjax and shared, as a
NumPy user would precompute it.
"""

from __future__ import annotations

import numpy as np

from .numpy_loop import rk4_step

_S = np.array([[2.0, 1.0], [1.0, 0.0]])  # dM/dq2 = -m2 l1 l2 sin(q2) _S


def params_to_numpy(params):
    """``stjax.ExoskeletonParams`` as a dict of float64 NumPy arrays (``use_link_inertia`` as a bool)."""
    out = {k: np.asarray(getattr(params, k), np.float64) for k in ("k", "J", "B", "m", "l", "link_inertia", "gravity")}
    out["use_link_inertia"] = bool(params.use_link_inertia)
    return out


def disturbance_to_numpy(dist):
    """A (batched) ``stjax.SumOfSinesExoDisturbance`` as a dict of arrays ``amplitude``, ``omega``, ``phase``, each
    ``(..., 2 channels, n_terms, 2 joints)``."""
    return {k: np.asarray(getattr(dist, k), np.float64) for k in ("amplitude", "omega", "phase")}


def reference_table(task, n_samples, Ts):
    """``(n_samples, 5, 2)``: ``[q_r, q_r', q_r'', q_r''', q_r'''']`` at the control instants ``k Ts``, by stjax
    (exact derivatives), as ``stjax.simulate`` tabulates them. Needs JAX with x64 enabled for float64."""
    import jax
    import jax.numpy as jnp

    import stjax

    ts = jnp.arange(n_samples, dtype=jnp.result_type(float)) * Ts
    return np.asarray(jax.jit(jax.vmap(lambda t: stjax.time_derivatives(task, t, 4)))(ts), np.float64)


# --------------------------------------------------------------------------------------------------------------
# The plant (exoskeleton paper eq. 3, §2.2)


def mass_matrix(p, q):
    m1, m2 = p["m"]
    l1, l2 = p["l"]
    c2 = np.cos(q[1])
    m22 = m2 * l2**2
    m12 = m22 + m2 * l1 * l2 * c2
    m11 = (m1 + m2) * l1**2 + m22 + 2.0 * m2 * l1 * l2 * c2
    M = np.array([[m11, m12], [m12, m22]])
    if p["use_link_inertia"]:
        I1, I2 = p["link_inertia"]
        M = M + np.array([[I1 + I2, I2], [I2, I2]])
    return M


def coriolis(p, q, qd):
    h = p["m"][1] * p["l"][0] * p["l"][1] * np.sin(q[1])
    return np.array([[-h * qd[1], -h * (qd[0] + qd[1])], [h * qd[0], 0.0]])


def gravity(p, q):
    m1, m2 = p["m"]
    l1, l2 = p["l"]
    g2 = m2 * l2 * p["gravity"] * np.cos(q[0] + q[1])
    return np.array([(m1 + m2) * l1 * p["gravity"] * np.cos(q[0]) + g2, g2])


def dynamics(p, x, tau, w1, w2):
    """``x_dot`` for ``x = (q, qd, theta, thetad)`` ``(8,)``; ``tau`` the torque that acts, ``w1``/``w2`` the link-
    and motor-side disturbance torques."""
    q, qd, th, thd = x[0:2], x[2:4], x[4:6], x[6:8]
    spring = p["k"] * (th - q)
    qdd = np.linalg.solve(mass_matrix(p, q), spring + w1 - coriolis(p, q, qd) @ qd - gravity(p, q))
    thdd = (tau + w2 - p["B"] * thd - spring) / p["J"]
    return np.concatenate([qd, qdd, thd, thdd])


# --------------------------------------------------------------------------------------------------------------
# The controller: flat-output derivatives of the nominal model by hand, the fourth-order surface, super-twisting


def flat_derivatives(p, x):
    """``(qdd, q3, a, b)`` of the nominal model (no disturbance): ``qdd``, ``q^(3)`` and ``q^(4) = a + b tau``.

    With ``R = K (theta - q) - n``, ``n = C(q, qd) qd + G(q)``, the link equation ``M qdd = R`` differentiated along
    the nominal flow gives ``M q3 = R' - M' qdd`` and ``M q4 = R'' - M'' qdd - 2 M' q3`` with
    ``R'' = K (thetadd - qdd) - n''``, ``thetadd = (tau - B thetad - K (theta - q)) / J``. ``C qd = h P(qd)`` with
    ``h = m2 l1 l2 sin q2`` and ``P = (-(2 qd1 qd2 + qd2^2), qd1^2)``; ``M`` depends on ``q2`` only, through
    ``cos q2`` times ``_S``.
    """
    q, qd, th, thd = x[0:2], x[2:4], x[4:6], x[6:8]
    k, J, B = p["k"], p["J"], p["B"]
    m1, m2 = p["m"]
    l1, l2 = p["l"]
    g = p["gravity"]
    beta = m2 * l1 * l2
    g1, g2 = (m1 + m2) * l1 * g, m2 * l2 * g
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    phi, phid = q[0] + q[1], qd[0] + qd[1]
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    sp, cp = np.sin(phi), np.cos(phi)
    M = mass_matrix(p, q)
    spring = k * (th - q)

    # order 2
    h = beta * s2
    P = np.array([-(2.0 * qd[0] * qd[1] + qd[1] ** 2), qd[0] ** 2])
    G = np.array([g1 * c1 + g2 * cp, g2 * cp])
    qdd = np.linalg.solve(M, spring - h * P - G)

    # order 3
    hd = beta * c2 * qd[1]
    Pd = np.array([-2.0 * (qdd[0] * qd[1] + qd[0] * qdd[1] + qd[1] * qdd[1]), 2.0 * qd[0] * qdd[0]])
    Gd2 = -g2 * sp * phid
    Gd = np.array([-g1 * s1 * qd[0] + Gd2, Gd2])
    Md = (-beta * s2 * qd[1]) * _S
    q3 = np.linalg.solve(M, k * (thd - qd) - (hd * P + h * Pd) - Gd - Md @ qdd)

    # order 4 (tau = 0 part; b tau separately)
    phidd = qdd[0] + qdd[1]
    hdd = beta * (c2 * qdd[1] - s2 * qd[1] ** 2)
    Pdd = np.array([-2.0 * (q3[0] * qd[1] + 2.0 * qdd[0] * qdd[1] + qd[0] * q3[1] + qdd[1] ** 2 + qd[1] * q3[1]),
                    2.0 * (qdd[0] ** 2 + qd[0] * q3[0])])
    Gdd2 = -g2 * (cp * phid**2 + sp * phidd)
    Gdd = np.array([-g1 * (c1 * qd[0] ** 2 + s1 * qdd[0]) + Gdd2, Gdd2])
    Mdd = (-beta * (c2 * qd[1] ** 2 + s2 * qdd[1])) * _S
    thdd0 = (-B * thd - spring) / J
    ndd = hdd * P + 2.0 * hd * Pd + h * Pdd + Gdd
    a = np.linalg.solve(M, k * (thdd0 - qdd) - ndd - Mdd @ qdd - 2.0 * Md @ q3)
    b = np.linalg.solve(M, np.diag(k / J))
    return qdd, q3, a, b


def sig(s, p):
    """``|s|^p sign(s)``, 0 at ``s = 0`` (``p = 0``: sign)."""
    return np.sign(s) * np.abs(s) ** p


def controller(p, x, refs, z, *, c, k1, k2, lam):
    """``(tau, z_dot, s)`` of the ISTSMC on the fourth-order surface (``stjax.exo_super_twisting``): ``refs`` is
    ``(5, 2)`` at the sample instant, ``c`` is ``(3,)`` or ``(3, 2)``."""
    qdd, q3, a, b = flat_derivatives(p, x)
    e, e1, e2, e3 = refs[0] - x[0:2], refs[1] - x[2:4], refs[2] - qdd, refs[3] - q3
    s = c[0] * e + c[1] * e1 + c[2] * e2 + e3
    u = -k1 * sig(s, 1.0 + lam) + z
    zdot = -k2 * sig(s, 1.0 + 2.0 * lam)
    tau = np.linalg.solve(b, c[0] * e1 + c[1] * e2 + c[2] * e3 + refs[4] - a - u)
    return tau, zdot, s


def closed_loop(p, refs, dist, x0, *, dt, Ts, c=(125.0, 75.0, 15.0), k1=40.0, k2=200.0, lam=-0.3, tau_max=np.inf,
                nominal=None):
    """One realisation: the controller sampled every ``Ts`` (a whole multiple of ``dt``) with zero-order hold, the
    plant by RK4 at ``dt``. ``refs``: ``(n_samples, 5, 2)`` reference table at ``k Ts`` (the horizon is
    ``n_samples Ts``); ``dist``: dict of ``(2, n_terms, 2)`` arrays amplitude, omega, phase; ``nominal``: the
    controller's model (default ``p``). Returns the final state ``(8,)``, the ST integrator state ``z`` ``(2,)`` and
    the IAE sum over the control instants per joint ``(2,)`` (``stjax.simulate``'s ``metrics["iae_sum"]``)."""
    pn = p if nominal is None else nominal
    n_sub = int(round(Ts / dt))
    h = dt * n_sub  # as stjax.simulate: sample k at t = k * (dt * n_sub)
    c = np.asarray(c, np.float64)
    k1, k2, lam = (np.asarray(v, np.float64) for v in (k1, k2, lam))
    tau_max = np.asarray(tau_max, np.float64)
    amp, om, ph = dist["amplitude"], dist["omega"], dist["phase"]
    x = np.array(x0, np.float64)
    z = np.zeros(2)
    iae = np.zeros(2)

    def f(x_, t_, tau):
        w = np.sum(amp * np.sin(om * t_ + ph), axis=1)  # (2 channels, 2 joints)
        return dynamics(p, x_, tau, w[0], w[1])

    for k in range(refs.shape[0]):
        t = k * h
        iae += np.abs(refs[k, 0] - x[0:2])
        tau, zdot, _ = controller(pn, x, refs[k], z, c=c, k1=k1, k2=k2, lam=lam)
        tau = np.clip(tau, -tau_max, tau_max)
        for i in range(n_sub):
            x = rk4_step(f, x, t + i * dt, dt, tau)
        z = z + h * zdot
    return x, z, iae


def simulate_one(params_np, refs, dist, x0, **kw):
    """One realisation (see :func:`closed_loop`)."""
    return closed_loop(params_np, refs, dist, x0, **kw)


def simulate_batch(params_np, refs, dists, x0s, *, dt, Ts, **gains):
    """The user's outer loop over realisations: ``dists`` holds ``(B, 2, n_terms, 2)`` arrays, ``x0s`` is
    ``(B, 8)``; ``gains`` are :func:`closed_loop`'s keywords (``c``, ``k1``, ``k2``, ``lam``, ``tau_max``,
    ``nominal``). Returns ``(final_states (B, 8), final_z (B, 2), iae_sum (B, 2))``, the IAE per joint as
    ``stjax.simulate_batch``'s ``metrics["iae_sum"]`` (sum over joints with ``.sum(-1)``)."""
    out = [simulate_one(params_np, refs, {k: v[i] for k, v in dists.items()}, x0s[i], dt=dt, Ts=Ts, **gains)
           for i in range(x0s.shape[0])]
    return tuple(np.stack(a) for a in zip(*out))
