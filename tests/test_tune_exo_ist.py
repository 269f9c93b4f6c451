"""`stjax tune exo-ist`: the exoskeleton's STSMC (lam = -1/2) tuned with the implicit or the explicit law on
exo-istsmc's problem -- the parameterisation (exo-istsmc's without the exponent), the recipe's `kind`, and one tiny
training iteration of each law through the library."""

import jax
import numpy as np
import pytest

import stjax.tune as st
from stjax.tune.config_rules import check_config
from stjax.tune.cli import DEFAULTS, TARGETS
from stjax.tune.exo_ist_run import N_RAW, exo_st_from_raw, exo_st_to_raw

TINY = {"train_horizon_s": 0.1, "train_fault_onset_s": [0.03, 0.06], "transient_s": 0.05}


def test_parameterisation_is_exo_istsmc_without_lam(rng):
    start = np.asarray(exo_st_to_raw([-5.0, -5.0, -5.0], 40.0, 200.0))
    raws = np.vstack([start, rng.normal(0.0, 2.0, (4, N_RAW))])
    d = jax.jit(jax.vmap(exo_st_from_raw))(raws)
    assert set(d) == {"poles", "c", "k1", "k2"}
    np.testing.assert_allclose(np.asarray(d["c"])[0, :, 1], [125.0, 75.0, 15.0], rtol=1e-12)  # triple pole at -5
    np.testing.assert_allclose(np.asarray(d["k2"])[0], [200.0, 200.0], rtol=1e-12)
    assert np.all(np.asarray(d["poles"]) < 0)
    for i in range(1, 5):
        back = exo_st_to_raw(np.asarray(d["poles"][i]), np.asarray(d["k1"][i]), np.asarray(d["k2"][i]))
        np.testing.assert_allclose(np.asarray(back), raws[i], atol=1e-8)


def test_recipe_is_registered_and_kind_checked():
    assert "exo-ist" in TARGETS and DEFAULTS["exo-ist"]["kind"] == "ist"
    assert {k: v for k, v in DEFAULTS["exo-ist"].items() if k != "kind"} == DEFAULTS["exo-istsmc"]
    check_config("exo-ist", {**DEFAULTS["exo-ist"], "kind": "st"})
    with pytest.raises(ValueError, match='kind = "istsmc": must be one of "ist", "st"'):
        check_config("exo-ist", {**DEFAULTS["exo-ist"], "kind": "istsmc"})
    with pytest.raises(ValueError, match="Ts = 0.0105: must be a whole number of dt"):
        check_config("exo-ist", {**DEFAULTS["exo-ist"], "Ts": 0.0105})


@pytest.mark.slow  # two exoskeleton compilations (~2 min of CPU on a loaded machine): `pytest -m slow`
@pytest.mark.parametrize("kind", ["ist", "st"])
def test_preset_builds_and_runs_one_iteration(kind):
    prob = st.preset("exo-ist", {**TINY, "kind": kind})
    ctrl = prob.build(prob.params0)
    assert type(ctrl.reaching_law).__name__ == ("ImplicitSuperTwisting" if kind == "ist" else "SuperTwisting")
    if kind == "ist":
        assert ctrl.reaching_law.Ts == 0.01
    np.testing.assert_allclose(np.asarray(prob.params0["k2"]), 1.1 * prob.info["L"], rtol=1e-9)
    res = st.tune(prob, method="zo-adam", iterations=1, batch=2, key=jax.random.PRNGKey(0), progress=False,
                  n_pairs=1, sigma=0.1, learning_rate=0.1)
    assert res.rollouts == 2 * 3  # batch x (1 pair + centre)
    assert np.isfinite(res.history[-1]["objective"])
    assert not np.allclose(np.asarray(prob.to_raw(res.params)), np.asarray(prob.raw0))  # it moved
