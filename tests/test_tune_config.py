"""Every tuning setting checked before anything compiles (stjax.tune.config_rules): one-line errors naming the key,
its value and what is allowed; the rules table behind --print-config and docs/config.md."""

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from stjax.tune.cli import DEFAULTS
from stjax.tune.config_rules import RULES, check_config, config_markdown, default_toml

ROOT = Path(__file__).resolve().parent.parent

# The bad values (and their neighbours), each with the words its one-line message must hold.
BAD = [
    ("arm-st", "iterations", -5, "iterations = -5: must be an integer >= 1"),
    ("arm-st", "iterations", "many", 'iterations = "many": must be an integer >= 1'),
    ("arm-st", "iterations", 3.0, "iterations = 3.0: must be an integer >= 1"),
    ("arm-st", "iterations", True, "iterations = true: must be an integer >= 1"),  # TOML's true is not 1
    ("arm-st", "scale", "tpu", 'scale = "tpu": must be one of "auto", "cpu", "gpu"'),
    ("arm-st", "torque_limit", 0, "torque_limit = 0: must be a number > 0"),
    ("arm-cst", "torque_limit", -1.6, "torque_limit = -1.6: must be a number > 0"),
    ("arm-pdplus", "torque_limit", 0.0, "torque_limit = 0.0: must be a number > 0"),
    ("arm-st", "heldout_n", 0, "heldout_n = 0: must be an integer >= 1"),
    ("exo-istsmc", "heldout_n", 0, "heldout_n = 0: must be an integer >= 1"),
    ("arm-st", "train_batch", 0, "train_batch = 0: must be an integer >= 1"),
    ("arm-st", "heldout_horizon_s", 1.0, "heldout_horizon_s = 1.0: must be > heldout_transient_s = 5 s"),
    ("arm-st", "heldout_horizon_s", 5.0, "heldout_horizon_s = 5.0: must be > heldout_transient_s = 5 s"),
    ("arm-st", "heldout_horizon_s", 20.0, "heldout_horizon_s = 20.0: must be a number in (0, 19]"),
    ("arm-st", "cvar_alpha", 1.0, "cvar_alpha = 1.0: must be a number in (0, 1)"),
    ("arm-st", "cvar_alpha", 0, "cvar_alpha = 0: must be a number in (0, 1)"),
    ("arm-st", "w_cvar", 1.5, "w_cvar = 1.5: must be a number in [0, 1]"),
    ("arm-st", "dt", 0.0, "dt = 0.0: must be a number in (0, 0.1]"),
    ("arm-st", "dt", 3e-3, "train_horizon_s = 2.0: must be a whole number of dt = 0.003 s steps"),
    ("arm-st", "train_horizon_s", 2.0005, "train_horizon_s = 2.0005: must be a whole number of dt = 0.001 s steps"),
    ("arm-st", "learning_rate", "0.1", 'learning_rate = "0.1": must be a number > 0'),
    ("arm-st", "sigma", float("nan"), "sigma = nan: must be a number > 0"),
    ("arm-st", "estimator", "adam", 'estimator = "adam": must be one of "zo", "pathwise", "mix"'),
    ("exo-istsmc", "estimator", "pathwise", 'estimator = "pathwise": must be one of "zo"'),
    ("arm-pdplus", "estimator", "mix", 'estimator = "mix": must be one of "zo"'),
    ("arm-st", "zo_directions", "sobol", 'zo_directions = "sobol": must be one of "gaussian", "orthogonal"'),
    ("arm-st", "kind", "cst", 'kind = "cst": must be one of "st"'),
    ("arm-st", "baselines", 1, "baselines = 1: must be true or false"),
    ("arm-st", "hand_margins", 2.0, "hand_margins = 2.0: must be a list of numbers, each > 0"),
    ("arm-st", "hand_slopes", [], "hand_slopes = []: must be a list of numbers, each > 0"),
    ("arm-st", "hand_slopes", [2.9, "x"], 'hand_slopes = [2.9, "x"]: must be a list of numbers'),
    ("arm-st", "init_margin", 0.5, "init_margin = 0.5: must be a number > 0.91"),
    ("arm-st", "seed", -1, "seed = -1: must be an integer in [0, 2147483647]"),
    ("arm-st", "L_samples", -1, "L_samples = -1: must be an integer >= 0"),
    ("exo-istsmc", "Ts", 0.0105, "Ts = 0.0105: must be a whole number of dt = 0.001 s steps"),
    ("exo-istsmc", "train_horizon_s", 3.005, "train_horizon_s = 3.005: must be a whole number of Ts = 0.01 s steps"),
    ("exo-istsmc", "transient_s", 3.0, "transient_s = 3.0: must be < train_horizon_s = 3"),
    ("exo-istsmc", "fault_gain", [1.5, 1.0], "fault_gain = [1.5, 1.0]: must be a pair [lo, hi] of numbers with lo <= hi"),
    ("exo-istsmc", "fault_gain", [1.0, 1.2, 1.5], "fault_gain = [1.0, 1.2, 1.5]: must be a pair [lo, hi]"),
    ("exo-istsmc", "train_fault_onset_s", [1.0, 4.0], "train_fault_onset_s = [1.0, 4.0]: must be inside "
                                                     "[0, train_horizon_s = 3]"),
    ("exo-istsmc", "sines_bound", [0.1], "sines_bound = [0.1]: must be two numbers >= 0"),
    ("exo-istsmc", "torque_limit", -1.0, "torque_limit = -1.0: must be a number >= 0"),
    ("arm-pdplus", "heldout_transient_s", 4.0, "heldout_transient_s = 4.0: must be < heldout_horizon_s = 4"),
    ("arm-pdplus", "transient_s", 2.0, "transient_s = 2.0: must be < train_horizon_s = 1.5"),
]


@pytest.mark.parametrize("target,key,value,message", BAD, ids=[f"{t}-{k}={v!r}" for t, k, v, _ in BAD])
def test_a_bad_value_is_one_line_naming_the_key(target, key, value, message):
    cfg = {**DEFAULTS[target], key: value}
    with pytest.raises(ValueError) as e:
        check_config(target, cfg)
    text = str(e.value)
    assert "\n" not in text and message in text, text


def test_every_default_and_every_shipped_config_passes():
    for target in RULES:
        assert set(DEFAULTS[target]) <= set(RULES[target]), (target, set(DEFAULTS[target]) - set(RULES[target]))
        check_config(target, dict(DEFAULTS[target]))
    for path, target in (("arm_st_full.toml", "arm-st"), ("arm_st_zo_steep.toml", "arm-st"),
                         ("exo_istsmc.toml", "exo-istsmc"), ("arm_pdplus.toml", "arm-pdplus")):
        check_config(target, {**DEFAULTS[target], **tomllib.loads((ROOT / "tuning" / path).read_text())})


def test_allowed_values_at_the_edges():
    """What the rules allow on purpose: exo's torque_limit = 0 (no limit), an integer for a number key, a fixed
    (lo == hi) range, w_cvar at both ends."""
    check_config("exo-istsmc", {**DEFAULTS["exo-istsmc"], "torque_limit": 0, "fault_gain": [1.5, 1.5]})
    check_config("arm-st", {**DEFAULTS["arm-st"], "torque_limit": 2, "w_cvar": 0, "heldout_horizon_s": 6})
    check_config("arm-st", {**DEFAULTS["arm-st"], "w_cvar": 1.0, "estimator": "mix", "train_horizon_s": 0.05})
    with pytest.raises(ValueError, match="unknown key iteration for arm-st"):
        check_config("arm-st", {**DEFAULTS["arm-st"], "iteration": 3})
    with pytest.raises(ValueError, match="missing key seed"):
        check_config("arm-st", {k: v for k, v in DEFAULTS["arm-st"].items() if k != "seed"})
    with pytest.raises(ValueError, match="not a tuning recipe"):
        check_config("arm-xx", {})


@pytest.mark.parametrize("target", sorted(RULES))
def test_print_config_text_is_the_defaults_with_a_comment_per_key(target):
    text = default_toml(target)
    assert tomllib.loads(text) == DEFAULTS[target]
    body = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    assert len(body) == len(DEFAULTS[target]) and all("  # " in ln for ln in body)


def test_docs_config_carries_the_tuning_rules():
    assert config_markdown() in (ROOT / "docs" / "config.md").read_text()


def _wired():
    """Whether stjax tune's load_config already runs check_config (the lead wires it into stjax/tune/cli.py)."""
    import tempfile

    from stjax.tune.cli import load_config

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "bad.toml"
        p.write_text("iterations = -5\n")
        try:
            load_config("arm-st", p)
        except ValueError:
            return True
    return False


SUBPROCESS_BAD = {  # the five, as TOML: (file's text, what the one stderr line must hold)
    "iterations": ("iterations = -5", "iterations = -5: must be an integer >= 1"),
    "iterations_str": ('iterations = "many"', 'iterations = "many": must be an integer >= 1'),
    "torque_limit": ("torque_limit = 0", "torque_limit = 0: must be a number > 0"),
    "heldout_n": ("heldout_n = 0", "heldout_n = 0: must be an integer >= 1"),
    "heldout_horizon_s": ("heldout_horizon_s = 1.0", "heldout_horizon_s = 1.0: must be > heldout_transient_s"),
}
# One process imports the CLI once and forks a child per case (its exit status and stderr are the command's): the
# import of JAX is paid once (tests/test_cli_errors.py does the same); the first case also runs as `stjax` itself.
_DRIVER = """
import json, os, sys
import stjax.cli
results = []
for argv in json.loads(sys.stdin.read()):
    r_err, w_err = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.dup2(w_err, 2)
        try:
            code = stjax.cli.main(argv)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        sys.stdout.flush(); sys.stderr.flush()
        os._exit(code)
    os.close(w_err)
    err = os.fdopen(r_err).read()
    _, status = os.waitpid(pid, 0)
    results.append([os.waitstatus_to_exitcode(status), err])
print(json.dumps(results))
"""


def test_stjax_tune_refuses_each_bad_value_before_anything_runs(tmp_path):
    """Each bad value as its own `stjax tune arm-st --out DIR --config bad.toml` process: exit status 2, exactly one
    line on stderr naming the key, its value and what is allowed, and an earlier output folder left byte for byte
    as it was (no checkpoint, no partial folder)."""
    assert _wired()  # without the check the command would train for minutes: fail before starting it
    argvs = {}
    for name, (toml, _) in SUBPROCESS_BAD.items():
        out = tmp_path / f"out_{name}"
        out.mkdir()
        (out / "tuned.json").write_text('{"earlier": true}\n')
        (tmp_path / f"{name}.toml").write_text(toml + "\n")
        argvs[name] = ["tune", "arm-st", "--out", str(out), "--config", str(tmp_path / f"{name}.toml")]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", _DRIVER], input=json.dumps(list(argvs.values())), capture_output=True,
                       text=True, cwd=tmp_path, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    results = dict(zip(argvs, json.loads(p.stdout.strip().splitlines()[-1])))
    first = next(iter(argvs))
    real = subprocess.run([str(Path(sys.executable).with_name("stjax")), *argvs[first]], capture_output=True,
                          text=True, cwd=tmp_path, env=env, timeout=300)
    results[first + " (stjax)"] = [real.returncode, real.stderr]
    assert real.stdout == ""
    for name, (rc, err) in results.items():
        key = name.replace(" (stjax)", "")
        lines = err.splitlines()
        assert rc == 2, (name, err)
        assert len(lines) == 1 and lines[0].startswith("stjax tune: error: "), (name, err)
        assert SUBPROCESS_BAD[key][1] in lines[0], (name, err)
        out = tmp_path / f"out_{key}"
        assert not (tmp_path / f"out_{key}.partial").exists() and not (tmp_path / f"out_{key}.prev").exists()
        assert [x.name for x in out.iterdir()] == ["tuned.json"]
        assert (out / "tuned.json").read_text() == '{"earlier": true}\n'
