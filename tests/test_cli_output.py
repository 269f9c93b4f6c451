"""Nothing already written is lost: output goes to DIR.partial and replaces DIR (kept as DIR.prev) only when the
command completes; an interrupted run (SIGINT mid-run, as a subprocess) leaves DIR intact and names the partial."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stjax.cli._common import CliError, output_folder

ROOT = Path(__file__).resolve().parent.parent


def _old_run(d: Path):
    d.mkdir()
    (d / "map.json").write_text('{"old": true}')
    (d / "map.png").write_bytes(b"old png")


def test_output_folder_replaces_and_keeps_prev(tmp_path):
    out = tmp_path / "run"
    _old_run(out)
    with output_folder(out) as tmp:
        assert tmp == tmp_path / "run.partial" and tmp.is_dir()
        assert json.loads((out / "map.json").read_text()) == {"old": True}  # untouched while the run goes on
        (tmp / "map.json").write_text('{"new": true}')
    assert json.loads((out / "map.json").read_text()) == {"new": True}
    assert not (out / "map.png").exists()  # no stale file of the old run beside the new one
    assert (out / ".stjax-output").exists() and not (tmp_path / "run.partial").exists()
    assert json.loads((tmp_path / "run.prev" / "map.json").read_text()) == {"old": True}


def test_output_folder_failure_keeps_the_previous_run(tmp_path, capsys):
    out = tmp_path / "run"
    _old_run(out)
    with pytest.raises(KeyboardInterrupt):
        with output_folder(out, prog="stjax test") as tmp:
            (tmp / "map.json").write_text("partial")
            raise KeyboardInterrupt
    assert json.loads((out / "map.json").read_text()) == {"old": True}
    assert (tmp_path / "run.partial" / "map.json").read_text() == "partial"
    err = capsys.readouterr().err
    assert f"the previous complete output in {out} is untouched" in err and f"{out}.partial" in err


def test_output_folder_refuses_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x").write_text("mine")
    with pytest.raises(CliError, match="is the current folder"):
        with output_folder("."):
            pass
    assert (tmp_path / "x").read_text() == "mine"


def test_sigint_mid_run_keeps_the_previous_output(tmp_path):
    out = tmp_path / "map"
    _old_run(out)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # The default 200 x 200 map runs for tens of seconds in blocks; SIGINT lands between two blocks.
    # The child starts with Ctrl-C's default action, as from a shell: a child inherits an ignored SIGINT (Python then
    # installs no KeyboardInterrupt handler), and in the full suite the worker running this test had it ignored.
    p = subprocess.Popen([sys.executable, "-m", "stjax.cli", "stability-map", "--out", str(out), "--no-critical"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines, t0 = [], time.time()
    while time.time() - t0 < 300:
        line = p.stderr.readline()
        if not line:
            break
        lines.append(line)
        if "[1/2]" in line:
            time.sleep(1.0)
            p.send_signal(signal.SIGINT)
            break
    assert any("[1/2]" in ln for ln in lines), "".join(lines)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130, err
    assert json.loads((out / "map.json").read_text()) == {"old": True}
    assert (out / "map.png").read_bytes() == b"old png"
    assert (tmp_path / "map.partial").is_dir()
    assert f"the partial output is in {out}.partial" in err and "interrupted" in err
