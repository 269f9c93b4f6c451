"""The arm recipes' ``family = "overload"`` (docs/windup.md): training and held-out rollouts on the random-phase
family plus one load pulse beyond the limit, with lost tracking excused in the pulse's window (stjax.metrics). The
end-to-end check (the recipe's problem through stjax.tune.evaluate) compiles a 3 s loop: slow group."""

import jax
import numpy as np
import pytest

import stjax
from stjax.tune.run import arm_problem
from stjax.tune import cli
from stjax.tune.config_rules import check_config
from stjax.tune.objective import lost_mask
from stjax.tune.report import lost_tracking


def _cfg(**kw):
    return {**cli.DEFAULTS["arm-cst"], "family": "overload", "window_grace_s": 0.0, "train_horizon_s": 3.05,
            "heldout_horizon_s": 3.05, "heldout_transient_s": 0.5, **kw}


def test_overload_family_needs_rollouts_that_outlast_the_pulse_and_its_grace():
    check_config("arm-cst", _cfg())
    with pytest.raises(ValueError, match=r"train_horizon_s = 2\.0: must be > 5\.02 s with family = 'overload'"):
        check_config("arm-cst", _cfg(train_horizon_s=2.0, window_grace_s=2.0))
    with pytest.raises(ValueError, match='family = "sines": must be one of "random-phase", "overload"'):
        check_config("arm-cst", _cfg(family="sines"))


def test_the_config_rules_latest_pulse_end_is_the_familys():
    # config_rules imports nothing heavy, so it states the overload family's latest window end as a number.
    from stjax.tune.config_rules import _OVERLOAD_END_S

    fam = stjax.OVERLOAD_FAMILY
    assert _OVERLOAD_END_S == pytest.approx(stjax.disturbances.pulse.pulse_window(
        fam["start"][1], fam["duration"][1], fam["ramp"])[1], abs=1e-12)


def test_lost_under_an_overload_window_is_the_engines_status_alone():
    # A realisation far off inside its window is not lost when the engine says ok (the window excused it) ...
    m = {"max_abs_error_after_transient": np.array([[0.5, 0.0], [0.0, 0.0]]), "window_recovery_time": np.zeros((2, 2))}
    status = np.array([0, stjax.Status.LOST_TRACKING.value])
    np.testing.assert_array_equal(np.asarray(lost_mask(m, status)), [False, True])
    np.testing.assert_array_equal(lost_tracking(m, status), [False, True])
    # ... and without a window the error's maximum still counts.
    del m["window_recovery_time"]
    np.testing.assert_array_equal(np.asarray(lost_mask(m, status)), [True, True])


@pytest.mark.slow
def test_overload_recipe_problem_draws_pulses_and_reports_the_recovery():
    cfg = _cfg()
    prob = arm_problem(cfg, "cst")
    d = prob.family(jax.random.PRNGKey(0))
    assert isinstance(d, stjax.LoadPulse) and float(np.max(np.abs(np.asarray(d.amplitude)))) > cfg["torque_limit"]
    met = stjax.tune.evaluate(prob, prob.params(prob.raw0), n=2, key=jax.random.PRNGKey(1), horizon=3.05,
                              transient_s=0.5)
    assert {"window_recovery_p50", "window_peak_after_p50", "window_not_recovered"} <= set(met)
    assert met["window_peak_after_p50"] > 0


def test_a_failed_realisation_costs_what_an_infeasible_design_does():
    """A failed realisation (non-finite, state bound) pays the clipped tracking term plus the lost penalty and the
    infeasible design's cost (Objective.constraint), so that failing everywhere scores worse than tracking badly
    everywhere with a high cost: the overload family's case, where random search returned a design that failed on
    all 256 held-out realisations with a lower J than the tuner's (session 12). The formula is written out here."""
    import jax.numpy as jnp

    from stjax.metrics import Status
    from stjax.tune.objective import objective_from_metrics

    o = stjax.tune.Objective(chattering=0.02)
    w = o.weights
    n = 16
    tracks = {"iae_integral": np.full((n, 4), 4.0), "chattering_index": np.full((n, 4), 30.0),  # 120 N m/s in all
              "saturation_fraction": np.full((n, 4), 0.1), "max_abs_error_after_transient": np.full((n, 4), 0.05)}
    fails = {k: np.full((n, 4), np.nan) for k in tracks}
    m = {k: jnp.asarray(np.stack([tracks[k], fails[k]])) for k in tracks}
    s = jnp.asarray(np.stack([np.zeros(n), np.full(n, int(Status.NONFINITE))]).astype(np.int32))
    j = np.asarray(objective_from_metrics(m, s, w)) + o.offset
    j_track = np.log(0.5 * 10.0 + 0.5 * 10.0) + 0.02 * 120 + 1.0 * 0.4  # IAE 16 clipped at 10; cost 2.4 + 0.4
    j_fail = np.log(0.5 * 11.0 + 0.5 * 11.0) + o.constraint  # clip_iae + lost; the infeasible design's cost
    np.testing.assert_allclose(j, [j_track, j_fail], rtol=1e-12)
    assert j[1] > j[0]
