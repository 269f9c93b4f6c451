"""The overload window of a disturbance (``Disturbance.overload_window``, :class:`stjax.LoadPulse`): the engines
excuse lost tracking inside it and measure the recovery after it (``window_*`` metrics, stjax.metrics). Checked
against the same quantities computed in numpy from the recorded trajectory of the general engine."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax

LIM, H, GRACE, TOL = 1.6, 1e-3, 0.15, 1e-3
# arm-cst's tuned gains (results/tuning/arm_cst_default/tuned.json, rounded): designs that recover after a pulse.
GAINS = dict(k1=np.array([23.4, 79.9, 103.7, 118.2]), k2=np.array([258.5, 2351.7, 4317.9, 5449.3]),
             slope=np.array([718.3, 497.4, 505.0, 543.1]))


def _setting(n=6):
    arm = stjax.anthropomorphic_arm()
    keys = jax.random.split(jax.random.PRNGKey(11), n)
    d = jax.vmap(lambda k: stjax.random_overload_disturbance(k, tau_max=LIM, start=(0.15, 0.25), duration=(0.1, 0.2)))(
        keys)
    return (stjax.ManipulatorPlant(arm, tau_max=np.full(4, LIM)), stjax.arm_conditioned_st(arm, **GAINS, tau_max=LIM),
            stjax.arm_paper_task(arm), d)


def test_window_metrics_and_excused_loss_match_the_recorded_trajectory():
    plant, c, task, d = _setting()
    sol = stjax.simulate_batch(plant, c, task, d, horizon=0.9, dt=H, backend="generic", record_every=1,
                               transient_s=0.05, window_grace_s=GRACE, recovery_tol=TOL)
    tr = {k: np.asarray(v) for k, v in sol.trajectory.items()}
    t = tr["t"][0]
    e = np.abs(tr["q_ref"] - tr["q"])  # (B, T, n)
    w0, w1 = (np.asarray(w)[:, None, None] for w in d.window)
    tt = t[None, :, None]
    m = {k: np.asarray(v) for k, v in sol.metrics.items()}
    np.testing.assert_allclose(m["window_peak_error_after"], np.where(tt >= w1, e, 0).max(1), rtol=1e-12)
    np.testing.assert_allclose(m["window_peak_error_during"], np.where((tt >= w0) & (tt <= w1), e, 0).max(1),
                               rtol=1e-12)
    np.testing.assert_allclose(m["window_iae_from"], H * np.where(tt >= w0, e, 0).sum(1), rtol=1e-12)
    inside = (tt >= w0) & (tt <= w1)
    sat = inside & (np.abs(tr["tau_cmd"]) > LIM)
    np.testing.assert_allclose(m["window_saturation_fraction"], sat.sum(1) / inside.sum(1), rtol=1e-12)
    recs = {}
    for name, tol in (("window_recovery_time", TOL), ("window_recovery_time_to_bound", 0.1)):
        above = (tt >= w1) & (e > tol)
        idx = np.where(above.any(1), e.shape[1] - 1 - np.argmax(above[:, ::-1], 1), 0)
        last = np.where(above.any(1), t[idx], -np.inf)
        r = np.where(above[:, -1], np.inf, np.where(np.isfinite(last), last + H - w1[:, 0], 0.0))
        np.testing.assert_array_equal(np.isinf(m[name]), np.isinf(r), err_msg=name)
        fin = np.isfinite(r)
        np.testing.assert_allclose(m[name][fin], r[fin], atol=1e-12, err_msg=name)
        recs[name] = r
    # The pulse overloads (the test is not vacuous): some realisations saturate most of their window and recover.
    assert m["window_saturation_fraction"].max() > 0.5 and np.isfinite(recs["window_recovery_time"].max(-1)).any()
    # Lost tracking counts only outside [w0, w1 + grace] (after the transient): the first such crossing, or none.
    lost = (tt >= 0.05) & (e > 0.1) & ~((tt >= w0) & (tt <= w1 + GRACE))
    lost_any = lost.any(-1)
    first = np.where(lost_any.any(1), t[np.argmax(lost_any, 1)], np.inf)
    status = np.asarray(sol.status)
    np.testing.assert_array_equal(status, np.where(np.isfinite(first), stjax.Status.LOST_TRACKING.value, 0))
    np.testing.assert_allclose(np.asarray(sol.fail_time)[np.isfinite(first)], first[np.isfinite(first)], atol=1e-12)
    # ... and some realisation left the bound inside the excused span only (excusing changed something).
    raw = ((tt >= 0.05) & (e > 0.1)).any(-1).any(1)
    assert (raw & ~np.isfinite(first)).any()


class _Opaque(stjax.Disturbance):
    """A manipulator disturbance that states no closed form."""

    def __call__(self, t, q, qd):
        return 0.0 * q

    @property
    def bound(self):
        return np.zeros(4)


def test_gpu_kernel_takes_a_pulse_over_a_closed_form_and_refuses_one_over_an_opaque_base():
    plant, c, task, d = _setting(2)
    kernel = stjax.engines.ENGINES["pallas"]
    ok, _ = kernel.supported(stjax.engines.make_problem(plant, c, task, d, horizon=0.01, dt=H))
    assert ok
    opaque = stjax.LoadPulse(_Opaque(), jnp.array([1.8, 0.0, 0.0, 0.0]), 0.1, 0.2, 0.02)
    ok, why = kernel.supported(stjax.engines.make_problem(plant, c, task, opaque, in_axes=(None, None, None, None),
                                                          batch_size=1, horizon=0.01, dt=H))
    assert not ok and "closed form" in why


def test_sqrt_signed_power_has_a_finite_derivative_at_zero():
    # The kernel's sig(s, 1/2) by sqrt (stjax._math.st_powers, classic): derivative 0 at s = 0 as stjax._math.sig's
    # (sqrt's own gave NaN tangents through the kernel from the default start, where sigma = 0 exactly).
    from stjax._math import sig, st_powers

    d0 = jax.jvp(lambda s: st_powers(s, -0.5, classic=True)[0], (0.0,), (1.0,))[1]
    assert float(d0) == 0.0
    for s in (-2.0, -1e-6, 3e-4, 5.0):
        np.testing.assert_allclose(jax.grad(lambda x: st_powers(x, -0.5, classic=True)[0])(s),
                                   jax.grad(lambda x: sig(x, 0.5))(s), rtol=1e-12)


def test_a_disturbance_without_a_window_adds_no_window_metrics(arm):
    sol = stjax.simulate(stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm), stjax.arm_paper_task(arm),
                         horizon=0.01, dt=H, transient_s=0.0)
    assert not any(k.startswith("window_") for k in sol.metrics)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "2"])
def test_window_grace_must_be_a_non_negative_number(arm, bad):
    with pytest.raises(ValueError, match="window_grace_s"):
        stjax.simulate(stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm), stjax.arm_paper_task(arm),
                       horizon=0.01, dt=H, window_grace_s=bad)
