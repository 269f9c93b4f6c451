"""The README's main job and the CLI wiring, at a small scale (the README examples are kept honest here)."""

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from stjax import cli
from stjax.cli import demo_config
from stjax.cli._common import CliError

ROOT = Path(__file__).resolve().parent.parent
SMALL = """
[arm]
horizon_s = 0.5
transient_s = 0.2
[monte_carlo]
realisations = 24
horizon_s = 0.4
transient_s = 0.2
envelope_realisations = 6
[tuning]
iterations = 2
train_batch = 2
n_pairs = 1
train_horizon_s = 0.05
heldout_n = 4
heldout_horizon_s = 5.1
[exo]
horizon_s = 0.5
transient_s = 0.2
"""


@pytest.mark.slow  # the demo's four stages in two spawned processes: `pytest -m slow`
def test_demo_main_job_runs_end_to_end(tmp_path, capfd):
    """The default path: the stages in two spawned worker processes (capfd: their stderr is this process's fd 2).
    The workers compile with XLA's backend optimisation level 0, as the whole suite (tests/conftest.py): at this
    scale compiling is what costs."""
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(SMALL)
    out = tmp_path / "demo"
    assert cli.main(["demo", "--out", str(out), "--config", str(cfg)]) == 0
    d = json.loads((out / "demo.json").read_text())
    assert list(d["stages"]) == ["arm", "monte_carlo", "tuning", "exo"]
    assert d["scale"]["monte_carlo"].startswith("24 realisations x 0.4 s") and "2 iterations" in d["scale"]["tuning"]
    assert d["config"]["monte_carlo"]["realisations"] == 24 and d["config"]["arm"]["k1"] == 63.0  # merged
    arm = d["stages"]["arm"]
    # At this 0.5 s horizon the window after 0.2 s still holds joint 4's reaching transient (the disturbance is
    # unknown at t = 0 and the integrator starts at 0): the ST realisation is flagged, not hidden inside "ok".
    assert arm["status"] == {"PD+": "ok", "ST": "lost_tracking"}
    assert abs(arm["L_along_reference"] - 1205.7) < 1.0 and arm["certified"] is True
    mc = d["stages"]["monte_carlo"]
    assert mc["n"] == 24 and mc["summary"]["n"] == 24 and mc["backend"] == "fast"
    assert 0.0 <= mc["tracking_loss_rate"] <= 1.0
    assert mc["envelope_vs_batch_max_rel_diff"] < 1e-9  # the general engine re-simulates the batch's realisations
    pair = mc["render_lost_vs_tracking"]  # a realisation that lost tracking drawn beside one that tracks
    assert pair["lost_max_error_rad"] > 0.1 > pair["tracking_max_error_rad"] and pair["n_frames"] >= 2
    assert arm["render"]["n_frames"] >= 2
    tu = d["stages"]["tuning"]
    # The tuner's parameterisation certifies every design for the family's worst-case L; the paper's k2 = 1980 is
    # below that L on joints 3 and 4 (docs/tuning.md).
    assert tu["certificate"]["seeber_horn"] is True and len(tu["certificate"]["L"]) == 4
    assert tu["heldout"]["paper"]["n"] == tu["heldout"]["tuned"]["n"] == tu["heldout_n"] == 4
    assert tu["rollouts_used"]["gradient"] == 2 * (2 * 1 + 1) * 2  # iterations x (2 n_pairs + 1) x batch
    assert 0.0 <= tu["heldout"]["tuned"]["lost_tracking_rate"] <= 1.0
    tuned = json.loads((out / "tuning" / "tuned.json").read_text())
    assert tuned["heldout"]["certificates"]["paper"]["per_joint"] == [True, True, False, False]
    assert tuned["config"]["iterations"] == 2 and tuned["config"]["heldout_horizon_s"] == 5.1
    assert not list((out / "tuning").glob("checkpoint_*"))
    assert d["stages"]["exo"]["status"] == {"STSMC": "ok", "ISTSMC": "ok"}
    html = (out / "report.html").read_text()
    figs = re.findall(r"alt='([^']+)'", html)
    # 10 PNGs: the stages' 9 and the windup study's saved one-realisation figure (results/windup_full/pulse.png)
    assert html.count("data:image/png;base64,") == 10 and html.count("data:image/gif;base64,") == 2, figs
    assert "arm_windup_pulse.png" in figs and (out / "arm_windup_pulse.png").read_bytes()[:4] == b"\x89PNG"
    assert "not yet in this version" not in html and "Scale: arm: PD+ and ST" in html
    for f in ("arm_st.gif", "arm_st.png", "mc_lost_vs_tracking.gif", "mc_lost_vs_tracking.png"):
        assert (out / f).read_bytes()[:4] in (b"GIF8", b"\x89PNG"), f
    for name in ("arm_metrics", "arm_certificate", "mc_statistics", "mc_tracking_loss", "tuning_heldout",
                 "tuning_gains", "exo_case4"):
        t = json.loads((out / "tables" / f"{name}.json").read_text())
        assert t["rows"] and t["meaning"] and t["caption"]
    assert tomllib.loads((out / "config.toml").read_text()) == d["config"]
    assert d["run"]["jobs"] == 2 and set(d["run"]["stage_wall_s"]) == set(d["run"]["stage_cpu_s"]) == set(d["stages"])
    err = capfd.readouterr().err
    assert re.search(r"\[1/4\] arm \.\.\.", err) and re.search(r"\[4/4\] exo done in [\d.]+ s", err)
    assert "tuning: " in err  # the tuner's own lines arrive as progress lines


def test_demo_stages_one_after_the_other_with_jobs_1(tmp_path, capsys):
    """--jobs 1: the stages run in this process, in their order, each with its progress lines, wall time and load."""
    from stjax.cli._common import Progress
    from stjax.cli.demo import _run_stages

    seen = []

    def stage(name):
        def fn(cfg, out, say, progress):
            say(f"{name}: working")
            seen.append((name, cfg, out, progress))
            return f"result {name}"
        return fn

    stages = {"arm": stage("arm"), "exo": stage("exo")}
    done = _run_stages(stages, {"k": 1}, tmp_path, Progress(2, prog="t"), 1, "bar")
    assert list(done) == ["arm", "exo"] and [s[0] for s in seen] == ["arm", "exo"]
    assert seen[0][3] == "bar"  # one stage at a time: a bar inside a stage stays a bar
    assert done["exo"][0] == "result exo" and all(v >= 0.0 for v in done["arm"][1:]) and len(done["arm"]) == 4
    err = capsys.readouterr().err
    assert re.search(r"\[1/2\] arm \.\.\..*arm: working.*\[1/2\] arm done in .*\[2/2\] exo \.\.\.", err, re.S)
    # --progress none: no stage lines, and the stages are told to stay quiet too
    _run_stages(stages, {"k": 1}, tmp_path, Progress(2, prog="t", quiet=True), 1, "none")
    assert capsys.readouterr().err == "" and seen[-1][3] == "none"


def test_print_config_is_the_default_and_valid(capsys):
    assert cli.main(["demo", "--print-config"]) == 0
    text = capsys.readouterr().out
    assert demo_config.validate(tomllib.loads(text)) == demo_config.defaults()
    for k in demo_config.KEYS:  # every key is there, with its comment
        assert re.search(rf"^{k.name} = .+  # .+", text, re.M), k.dotted


def test_config_reference_is_current():
    """docs/config.md: the demo's reference, then the tuner's (stjax.tune.config_rules, tests/test_tune_config.py)."""
    from stjax.tune import config_rules

    assert (ROOT / "docs" / "config.md").read_text() == demo_config.config_markdown() + "\n" + \
        config_rules.config_markdown()


def test_json_config_is_accepted_and_checked_like_toml(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"monte_carlo": {"realisations": 10, "envelope_realisations": 4}}))
    cfg = demo_config.load_config(p)
    assert cfg["monte_carlo"]["realisations"] == 10 and cfg["arm"] == demo_config.defaults()["arm"]
    p.write_text(json.dumps({"monte_carlo": {"realisations": 10, "envelope_realisations": 40}}))
    with pytest.raises(CliError, match="envelope_realisations = 40 exceeds monte_carlo.realisations = 10"):
        demo_config.load_config(p)


def test_readme_python_example_runs_as_written():
    """The README's Python example, executed as written except for two scale numbers (named below, each must occur
    exactly once): the 19 s run becomes 6 s (its default 5 s transient still leaves a window), the batch of 1024
    realisations 8."""
    import warnings

    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1
    code = blocks[0]
    assert len(code.strip().splitlines()) <= 16
    for a, b in {"horizon=19.0": "horizon=6.0", "PRNGKey(0), 1024)": "PRNGKey(0), 8)"}.items():
        assert code.count(a) == 1, a
        code = code.replace(a, b)
    for head, name in (('sol.metrics["max_abs_error_after_transient"]', "after"), ("stjax.summarize(batch)", "summary")):
        # the example's two bare expressions (what a notebook would display): keep their values
        assert len(re.findall(rf"^{re.escape(head)}", code, re.M)) == 1, head
        code = re.sub(rf"^{re.escape(head)}", f"{name} = {head}", code, flags=re.M)
    ns = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # an empty metric window warns: none may here
        exec(compile(code, "README.md", "exec"), ns)
    after = np.asarray(ns["after"])
    # the paper's ST tracks: no silent zeros, the steady error of the arm paper's run (results/reproduce_arm)
    assert after.shape == (4,) and np.all(after > 1e-6) and np.all(after < 1e-3), after
    s = ns["summary"]
    # what the README's comment says: the wide family makes the paper's gains lose track on most realisations,
    # counted by name (and lost_tracking is not a simulation failure: none is non-finite or left the bound)
    assert s["n"] == 8 and s["n_lost_tracking"] > 4 and s["n_failed"] == s["n_lost_tracking"], s["failures"]
    q50 = np.asarray(s["metrics"]["max_abs_error_after_transient"]["q50"])
    assert np.all(np.isfinite(q50)) and np.all(q50 > 0)


def test_readme_usage_snippet():
    import stjax

    arm = stjax.anthropomorphic_arm()
    q = stjax.inverse_kinematics(arm, [0.33, 0.0, 0.066], -0.3)
    T = stjax.forward_kinematics(arm, q)
    assert abs(float(T[0, 3]) - 0.33) < 1e-12
