"""`stjax tune arm-ist` and `stjax tune arm-cist` end to end at a tiny configuration (TINY of tests/test_tune_cli.py):
the tuned.json schema (stjax.check_tuned_json), the implicit certificate (eq. 15 of Seeber & Andritsch 2025, the
Seeber-Horn inequalities, so arm_st_from_raw's region certifies it), the laws' rows and the fast path."""

import argparse
import json

import numpy as np
import pytest

import stjax
from stjax.tune.cli import DEFAULTS, add_arguments, cli_main

TINY = """
iterations = 2
train_batch = 2
train_horizon_s = 0.05
n_pairs = 1
heldout_n = 2
heldout_horizon_s = 0.1
heldout_transient_s = 0.05
hand_margins = [2.0]
hand_slopes = [20.0]
plots = false
"""


def _run(tmp_path, target):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    p = argparse.ArgumentParser()
    add_arguments(p)
    out = tmp_path / target
    assert cli_main(p.parse_args([target, "--out", str(out), "--config", str(cfg), "--no-progress"])) == 0
    return json.loads((out / "tuned.json").read_text())


def _implicit_certificate(c, L):
    assert c["seeber_andritsch_2025_implicit"] is True and c["seeber_horn"] is True  # certified by construction
    np.testing.assert_allclose(c["implicit_accuracy_L_T2"], np.asarray(L) * 1e-6, rtol=1e-12)  # L T^2, T = 1 ms
    assert c["T"] == 1e-3


@pytest.mark.slow  # arm-ist end to end (~33 s of CPU): `pytest -m slow`
def test_tune_arm_ist_schema(tmp_path):
    a = _run(tmp_path, "arm-ist")
    stjax.check_tuned_json(a, "arm-ist")
    assert a["law"] == "arm_implicit_st" and a["torque_limit"] == DEFAULTS["arm-st"]["torque_limit"]
    _implicit_certificate(a["certificate"], a["certificate"]["L"])
    full = a["heldout"]["full"]
    assert full["tuned"]["kind"] == "ist" and full["paper"]["kind"] == "ist" and full["tuned"]["backend"] == "fast"
    assert a["heldout"]["certificates"]["hand_m2_s20"]["seeber_andritsch_2025_implicit"] is True
    assert "cst_targets" not in a and "targets" in a
    bad = dict(a, certificate={k: v for k, v in a["certificate"].items() if k != "seeber_andritsch_2025_implicit"})
    with pytest.raises(ValueError, match="seeber_andritsch_2025_implicit"):
        stjax.check_tuned_json(bad, "arm-ist")


@pytest.mark.slow  # two tunings and the held-out designs of arm-cist: `pytest -m slow`
def test_tune_arm_cist_schema(tmp_path):
    """arm-cist: the conditioned implicit law tuned and held out at arm-cst's limit, the plain implicit law tuned
    beside it (its row plain_ist_tuned), the conditioned design's gains under the plain implicit law; no published
    saturated-case condition (eq. 19 not recovered): its target reads None."""
    a = _run(tmp_path, "arm-cist")
    stjax.check_tuned_json(a, "arm-cist")
    assert a["law"] == "arm_conditioned_implicit_st"
    assert a["torque_limit"] == DEFAULTS["arm-cst"]["torque_limit"]
    c = a["certificate"]
    _implicit_certificate(c, c["L"])
    assert "not recovered" in c["saturated_conditions"] and "conditioned_st" not in c
    full = a["heldout"]["full"]
    assert full["tuned"]["kind"] == "cist" and full["tuned"]["backend"] == "fast"
    assert full["plain_ist_tuned"]["kind"] == "ist" and full["tuned_gains_plain_law"]["kind"] == "ist"
    assert a["designs"]["tuned_gains_plain_law"] == a["designs"]["tuned"]
    t = a["cst_targets"]
    assert t["conditioned_condition_holds"] is None
    assert t["plain_st_lost_ge_5pct"] == (a["heldout"]["plain_ist_tuned"]["lost_tracking_rate"] >= 0.05)
    assert set(a["history"]) == {"cist", "ist"}
    with pytest.raises(ValueError, match="plain_ist_tuned"):
        stjax.check_tuned_json({**a, "heldout": {k: v for k, v in a["heldout"].items() if k != "plain_ist_tuned"}},
                               "arm-cist")
