"""`stjax tune arm-st` end to end at a tiny configuration: tuned.json schema, resumption, same seed -> same result."""

import argparse
import json

import pytest

import stjax
from stjax.tune.cli import add_arguments, cli_main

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


def _run(tmp_path, name, extra=(), target="arm-st"):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    p = argparse.ArgumentParser()
    add_arguments(p)
    out = tmp_path / name
    assert cli_main(p.parse_args([target, "--out", str(out), "--config", str(cfg), "--no-progress", *extra])) == 0
    return json.loads((out / "tuned.json").read_text())


def _strip(d):
    """tuned.json without what depends on the wall clock."""
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if not (k.startswith("wall") or k.endswith("wall_s")
                                                          or k in ("timings", "run_s", "compile_s"))}
    if isinstance(d, list):
        return [_strip(v) for v in d]
    return d


def test_tune_arm_st_schema_and_determinism(tmp_path, capsys):
    a = _run(tmp_path, "a")
    stjax.check_tuned_json(a, "arm-st")
    assert a["timings"]["train"]["n_compilations"] <= 1 and a["timings"]["total"]["xla_compilations"] > 0
    # the tuner against the baselines at its rollouts, read off the held-out rows; each design that did better is
    # named on stderr (capsys: the CLI ran in this process)
    cmp, full = a["tuner_vs_baselines"], a["heldout"]["full"]
    assert cmp["tuned"] == full["tuned"]["objective"]
    assert cmp["baselines"] == {b: full[b]["objective"] for b in ("cma_es", "random_search")}
    assert cmp["beaten_by"] == sorted([b for b, v in cmp["baselines"].items() if v < cmp["tuned"]],
                                      key=cmp["baselines"].get)
    err = capsys.readouterr().err
    assert all(f"note: {b} at the tuner's rollouts did better" in err for b in cmp["beaten_by"]), err
    assert err.count("did better") == len(cmp["beaten_by"]) and all(b in a["designs"] for b in cmp["beaten_by"])
    # the library round trip: the preset's problem, tuned by run_preset, gives the CLI's tuned.json (same seed)
    cfg = tmp_path / "tiny.toml"
    b = stjax.tune.run_preset("arm-st", stjax.tune.cli.load_config("arm-st", str(cfg)), tmp_path / "b",
                              progress=False)
    b = json.loads(json.dumps(b))
    assert a["gains"] == b["gains"]  # same seed, same result
    assert _strip({k: v for k, v in a.items() if k != "wall_time_s"}) == _strip(b)
    c = _run(tmp_path, "a")  # resumes from the checkpoint: nothing left to train, same gains
    assert c["gains"] == a["gains"]
    del a["gains"]
    with pytest.raises(ValueError, match="missing key 'gains'"):
        stjax.check_tuned_json(a, "arm-st")


@pytest.mark.slow  # two tunings and the held-out designs of arm-cst (~31 s of CPU): `pytest -m slow`
def test_tune_arm_cst_schema(tmp_path):
    """arm-cst: the conditioned law tuned and held out on the fast path, the plain law tuned beside it at the same
    limit, its published-condition flag and the plain law's held-out row in tuned.json."""
    a = _run(tmp_path, "cst", target="arm-cst")
    stjax.check_tuned_json(a, "arm-cst")
    assert a["torque_limit"] == stjax.tune.cli.DEFAULTS["arm-cst"]["torque_limit"]
    assert isinstance(a["certificate"]["conditioned_st"], bool)
    assert a["heldout"]["full"]["tuned"]["backend"] == "fast" and a["heldout"]["full"]["tuned"]["kind"] == "cst"
    assert a["heldout"]["full"]["plain_st_tuned"]["kind"] == "st"
    assert a["heldout"]["full"]["tuned_gains_plain_law"]["kind"] == "st"
    assert a["designs"]["tuned_gains_plain_law"] == a["designs"]["tuned"]
    t = a["cst_targets"]
    assert t["conditioned_condition_holds"] == a["certificate"]["conditioned_st"]
    assert t["plain_st_lost_ge_5pct"] == (a["heldout"]["plain_st_tuned"]["lost_tracking_rate"] >= 0.05)


def test_unknown_target_and_keys(tmp_path, capsys):
    """`stjax tune` refuses an unknown target, a config file that is missing and a misspelt config key in one line,
    exit 2, before running."""
    from stjax.cli import main

    with pytest.raises(SystemExit):  # argparse: not one of the choices
        main(["tune", "arm-pd", "--out", str(tmp_path / "o")])
    assert "invalid choice: 'arm-pd'" in capsys.readouterr().err
    assert main(["tune", "arm-pdplus", "--out", str(tmp_path / "o"), "--config", str(tmp_path / "none.toml")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("iteratoins = 3\n")
    assert main(["tune", "arm-st", "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "unknown keys ['iteratoins']" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()  # nothing written


SIGINT_TINY = TINY.replace("iterations = 2", "iterations = 4").replace("plots = false", "plots = false\nbaselines = false")


@pytest.mark.slow  # three `stjax tune` processes (~100 s of CPU): `pytest -m slow`
def test_sigint_after_the_first_checkpoint_then_rerun_gives_the_uninterrupted_result(tmp_path):
    """`stjax tune arm-st` (tiny recipe) as a process: SIGINT once its first checkpoint is on disk (exit 130,
    "interrupted"), the same command again, and tuned.json equals an uninterrupted run's to the last bit (wall times
    aside); a rerun with another recipe in that folder is refused with one line. The three processes share a
    persistent compilation cache (the second and third compile nothing the first did not)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(SIGINT_TINY)
    exe = str(Path(sys.executable).with_name("stjax"))
    root = str(Path(__file__).resolve().parent.parent)  # this checkout's stjax, whichever is installed
    env = {**os.environ, "STJAX_COMPILE_CACHE": str(tmp_path / "xla"),
           "PYTHONPATH": os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p])}

    def cmd(out, conf=cfg):
        return [exe, "tune", "arm-st", "--out", str(out), "--config", str(conf), "--no-progress"]

    full = subprocess.run(cmd(tmp_path / "full"), capture_output=True, text=True, env=env, timeout=900)
    assert full.returncode == 0, full.stderr
    p = subprocess.Popen(cmd(tmp_path / "cut"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    ck = tmp_path / "cut" / "checkpoint_st.json"
    t0 = time.time()
    while not ck.exists() and p.poll() is None and time.time() - t0 < 600:
        time.sleep(0.05)
    assert ck.exists(), "no checkpoint was written"
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=300)
    done = json.loads(ck.read_text())["history"]
    if p.returncode == 0:  # the run finished before the signal landed: nothing was interrupted to test
        pytest.skip(f"the tiny run finished before SIGINT arrived ({len(done)} iterations checkpointed)")
    assert p.returncode == 130 and "stjax tune: interrupted" in err, (p.returncode, err)
    # Interrupted before tuned.json; the signal may land mid-training or (the iterations are milliseconds once the
    # cache is warm) after the last checkpoint, in the held-out phase: both must resume to the same result.
    assert not (tmp_path / "cut" / "tuned.json").exists() and 1 <= len(done) <= 4, len(done)
    again = subprocess.run(cmd(tmp_path / "cut"), capture_output=True, text=True, env=env, timeout=900)
    assert again.returncode == 0, again.stderr
    a = json.loads((tmp_path / "full" / "tuned.json").read_text())
    b = json.loads((tmp_path / "cut" / "tuned.json").read_text())
    assert a["gains"] == b["gains"] and a["heldout"]["tuned"]["iae_mean"] == b["heldout"]["tuned"]["iae_mean"]
    assert _strip({k: v for k, v in a.items() if k != "wall_time_s"}) == \
        _strip({k: v for k, v in b.items() if k != "wall_time_s"})
    assert b["timings"]["total"]["persistent_cache_hits"] > 0
    other = tmp_path / "other.toml"
    other.write_text(SIGINT_TINY.replace("iterations = 4", "iterations = 5"))
    r = subprocess.run(cmd(tmp_path / "cut", other), capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and "different tuning run" in r.stderr, r.stderr
