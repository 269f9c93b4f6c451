"""`stjax tune exo-istsmc`: the certified parameterisation (Hurwitz poles, lam in (-1/2, 0), positive gains), its
round trip, and the CLI end to end at a tiny configuration (tuned.json schema, same seed -> same result, resume)."""

import argparse
import json

import jax
import numpy as np
import pytest

import stjax
from stjax.tune.cli import add_arguments, cli_main
from stjax.tune.exo import POLE_FLOOR, exo_istsmc_from_raw, exo_istsmc_to_raw
from stjax.tune.exo_run import check_exo_tuned_json

TINY = """
iterations = 2
train_batch = 2
train_horizon_s = 0.1
train_fault_onset_s = [0.03, 0.06]
transient_s = 0.05
n_pairs = 1
heldout_n = 2
heldout_horizon_s = 0.2
heldout_fault_onset_s = [0.05, 0.1]
hand_margins = [1.0]
hand_pole_scales = [1.0, 2.0]
case2_runs = false
plots = false
"""


def test_parameterisation_holds_constraints(rng):
    raws = rng.normal(0.0, 3.0, (500, 12))
    d = jax.vmap(exo_istsmc_from_raw)(raws)
    poles, c = np.asarray(d["poles"]), np.asarray(d["c"])
    assert np.all(poles < -POLE_FLOOR * 0.999)
    lam = np.asarray(d["lam"])
    assert np.all((lam > -0.5) & (lam < 0.0))
    assert np.all(np.asarray(d["k1"]) > 0) and np.all(np.asarray(d["k2"]) > 0)
    for i in range(0, 500, 25):  # every surface is Hurwitz (the library's Routh-Hurwitz check)
        for j in range(2):
            stjax.hurwitz_check(c[i, :, j])
            np.testing.assert_allclose(np.sort(np.roots([1.0, *c[i, ::-1, j]]).real), np.sort(poles[i, :, j]),
                                       rtol=1e-5)
    # far out too: the signs hold however far a search goes
    d = jax.vmap(exo_istsmc_from_raw)(rng.normal(0.0, 40.0, (200, 12)))
    assert np.all(np.asarray(d["poles"]) < 0) and np.all(np.isfinite(np.asarray(d["c"])))
    lam = np.asarray(d["lam"])
    assert np.all((lam > -0.5) & (lam < 0.0))
    assert np.all(np.asarray(d["k1"]) > 0) and np.all(np.asarray(d["k2"]) > 0)


def test_round_trip(rng):
    for raw in rng.normal(0.0, 2.0, (20, 12)):
        d = exo_istsmc_from_raw(raw)
        back = exo_istsmc_to_raw(d["poles"], d["k1"], d["k2"], d["lam"])
        np.testing.assert_allclose(np.asarray(back), raw, atol=1e-8)
    d = exo_istsmc_from_raw(exo_istsmc_to_raw([-5.0, -5.0, -5.0], 154.0, [1.1e4, 2e4], -0.3))
    np.testing.assert_allclose(np.asarray(d["c"])[:, 0], [125.0, 75.0, 15.0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(d["lam"]), [-0.3, -0.3], rtol=1e-12)


@pytest.mark.parametrize("kw, match", [
    (dict(poles=[-5.0, 1.0, -5.0]), "every pole must be real and below"),
    (dict(lam=-0.5), "lam` must lie in"),
    (dict(lam=0.0), "lam` must lie in"),
    (dict(k2=0.0), "k2` must be positive"),
])
def test_to_raw_refuses_outside(kw, match):
    args = dict(poles=[-5.0, -5.0, -5.0], k1=40.0, k2=200.0, lam=-0.3) | kw
    with pytest.raises(ValueError, match=match):
        exo_istsmc_to_raw(**args)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two tiny runs with the same seed in two folders, then a rerun of the first (resumes from its checkpoint)."""
    tmp = tmp_path_factory.mktemp("exo")
    cfg = tmp / "tiny.toml"
    cfg.write_text(TINY)
    p = argparse.ArgumentParser()
    add_arguments(p)

    def run(name):
        out = tmp / name
        assert cli_main(p.parse_args(["exo-istsmc", "--out", str(out), "--config", str(cfg), "--no-progress"])) == 0
        return json.loads((out / "tuned.json").read_text())

    return run("a"), run("b"), run("a")


@pytest.mark.slow  # three exo-istsmc CLI runs in the module fixture (~35 s of CPU): `pytest -m slow`
def test_cli_writes_tuned_json(runs):
    a, _, _ = runs
    check_exo_tuned_json(a)
    assert a["target"] == "exo-istsmc"
    assert a["certificate"]["hurwitz"] is True
    assert a["certificate"]["istsmc"]["holds"] is True  # the unperturbed-loop condition (any k1, k2 > 0)
    assert all(-0.5 < v < 0 for v in a["gains"]["lam"])
    assert {"tuned", "paper", "hurwitz_default", "cma_es", "random_search"} <= set(a["heldout"])
    assert [(p["margin"], p["pole_scale"]) for p in a["heldout"]["hand"]] == [(1.0, 1.0), (1.0, 2.0)]
    assert a["paper_surface"]["refused"] is True
    assert a["rollouts_used"]["gradient"] == 2 * 3 * 2  # iterations x (2 pairs + centre) x batch
    assert a["rollouts_used"]["baseline"] <= a["rollouts_used"]["baseline_budget"]
    assert a["family"]["training"]["fault_gain"] == [1.0, 1.5]
    a = dict(a)
    del a["gains"]
    with pytest.raises(ValueError, match="missing key 'gains'"):
        check_exo_tuned_json(a)


@pytest.mark.slow  # three exo-istsmc CLI runs in the module fixture (~35 s of CPU): `pytest -m slow`
def test_cli_same_seed_same_result_and_resume(runs):
    a, b, c = runs
    assert b["gains"] == c["gains"]  # a's gains were deleted above; c resumed a
    assert b["history"] == {"istsmc": [{**h, "wall_s": b["history"]["istsmc"][i]["wall_s"]}
                                       for i, h in enumerate(c["history"]["istsmc"])]}
    strip = lambda m: {k: v for k, v in m.items() if k != "wall_s"}  # noqa: E731
    assert strip(b["heldout"]["tuned"]) == strip(c["heldout"]["tuned"])
    assert strip(b["heldout"]["cma_es"]) == strip(c["heldout"]["cma_es"])


def test_unknown_exo_key_refused(tmp_path, capsys):
    from stjax.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("hand_slopes = [1.0]\n")  # an arm key
    assert main(["tune", "exo-istsmc", "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    assert "unknown keys ['hand_slopes']" in capsys.readouterr().err
