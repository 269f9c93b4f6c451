"""`stjax tune arm-pdplus`: the (wn, zeta) parameterisation's constraints and round trip, and the CLI end to end at
a tiny configuration (tuned.json schema, same seed -> same result, the other estimators refused)."""

import argparse
import json

import jax
import numpy as np
import pytest

from stjax.tune.cli import add_arguments, cli_main
from stjax.tune.pdplus import WN_RANGE, ZETA_RANGE, kv_max, pdplus_from_raw, pdplus_to_raw
from stjax.tune.pdplus_run import check_pdplus_tuned_json

TINY = """
iterations = 2
train_batch = 2
train_horizon_s = 0.1
transient_s = 0.05
n_pairs = 1
heldout_n = 2
heldout_horizon_s = 0.1
heldout_transient_s = 0.05
hand_wn_scales = [1.0, 3.0]
hand_zetas = [0.7]
"""


def test_constraints_hold_for_random_raw_vectors():
    kvm = kv_max()
    raws = 5.0 * jax.random.normal(jax.random.PRNGKey(0), (256, 8))
    d = jax.vmap(lambda r: pdplus_from_raw(r, kvm))(raws)
    wn, zeta, kp, kv = (np.asarray(d[k]) for k in ("wn", "zeta", "kp", "kv"))
    assert np.all(np.isfinite(kp)) and np.all(kp > 0) and np.all(kv > 0)
    assert np.all((wn >= WN_RANGE[0]) & (wn <= WN_RANGE[1]))
    assert np.all((zeta >= ZETA_RANGE[0]) & (zeta <= ZETA_RANGE[1]))
    assert np.all(kv <= kvm * (1 + 1e-12))  # the RK4-stable cap
    np.testing.assert_allclose(kp, wn**2, rtol=1e-12)
    np.testing.assert_allclose(kv, 2 * zeta * wn, rtol=1e-12)


def test_round_trip_and_refusals():
    kvm = kv_max()
    wn, zeta = np.array([5.2, 4.8, 4.0, 3.5]), np.array([0.7, 0.3, 1.0, 0.5])
    d = pdplus_from_raw(pdplus_to_raw(wn, zeta, kvm), kvm)
    np.testing.assert_allclose(d["wn"], wn, rtol=1e-10)
    np.testing.assert_allclose(d["zeta"], zeta, rtol=1e-10)
    raw = np.asarray(jax.random.normal(jax.random.PRNGKey(1), (8,)))
    d = pdplus_from_raw(raw, kvm)
    np.testing.assert_allclose(pdplus_to_raw(d["wn"], d["zeta"], kvm), raw, atol=1e-8)
    with pytest.raises(ValueError, match="`wn` must lie"):
        pdplus_to_raw(30.0, 0.7, kvm)
    with pytest.raises(ValueError, match="`zeta` must lie"):
        pdplus_to_raw(5.0, 1.5, kvm)  # kv = 15 > the cap


def _run(tmp_path, name, extra=""):
    cfg = tmp_path / f"tiny{name}.toml"
    cfg.write_text(TINY + extra)
    p = argparse.ArgumentParser()
    add_arguments(p)
    out = tmp_path / name
    assert cli_main(p.parse_args(["arm-pdplus", "--out", str(out), "--config", str(cfg), "--no-progress"])) == 0
    return json.loads((out / "tuned.json").read_text())


@pytest.mark.slow  # three CLI runs of the continuous-time PD+ loop (~110 s of CPU): `pytest -m slow`
def test_tune_arm_pdplus_cli(tmp_path):
    a = _run(tmp_path, "a")
    check_pdplus_tuned_json(a)
    assert a["certificate"]["positivity"] and a["certificate"]["rk4"]["kv_below_cap"]
    assert a["heldout"]["initial"]["iae_mean"] == a["heldout"]["paper"]["iae_mean"]  # the tuner starts at the paper
    assert a["heldout"]["hand"][1].get("refused")  # 3 x the paper's wn at zeta 0.7: kv past the RK4 cap
    assert a["torque_limit"] == 2.5 and a["rollouts_used"]["gradient"] == 2 * 3 * 2
    assert a["rollouts_used"]["cma_es"] <= 12 and a["rollouts_used"]["random_search"] <= 12
    b = _run(tmp_path, "b")  # same seed, fresh folder: same result
    assert b["gains"] == a["gains"] and b["heldout"]["tuned"]["iae_mean"] == a["heldout"]["tuned"]["iae_mean"]
    c = _run(tmp_path, "a")  # resumes: nothing left to train, same gains, the held-out runs reloaded
    assert c["gains"] == a["gains"] and c["heldout"]["tuned"]["iae_mean"] == a["heldout"]["tuned"]["iae_mean"]
    del a["gains"]
    with pytest.raises(ValueError, match="missing key 'gains'"):
        check_pdplus_tuned_json(a)
    with pytest.raises(ValueError, match='estimator = "pathwise": must be one of "zo"'):  # the recipe's rule
        _run(tmp_path, "p", 'estimator = "pathwise"\n')
