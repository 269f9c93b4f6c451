"""Every bad input of issue 15's list gives one clear line on stderr and a non-zero exit, before any JAX compile.

Each case runs ``stjax.cli.main`` in its own process: a driver imports the CLI once and forks one child per case
(the child's stdout/stderr are pipes, its exit status is the CLI's), so the import of JAX is paid once; two cases
go through the real ``python -m stjax.cli`` entry point as well.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

_DRIVER = textwrap.dedent("""
    import json, os, sys
    import stjax.cli
    cases = json.loads(sys.stdin.read())
    results = []
    for argv in cases:
        r_out, w_out = os.pipe(); r_err, w_err = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.dup2(w_out, 1); os.dup2(w_err, 2)
            try:
                code = stjax.cli.main(argv)
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else 1
            except BaseException:
                import traceback; traceback.print_exc(); code = 99
            sys.stdout.flush(); sys.stderr.flush()
            os._exit(code)
        os.close(w_out); os.close(w_err)
        out = os.fdopen(r_out).read(); err = os.fdopen(r_err).read()
        _, status = os.waitpid(pid, 0)
        results.append([os.waitstatus_to_exitcode(status), out, err])
    print(json.dumps(results))
""")


def run_many(cases, cwd):
    p = subprocess.run([sys.executable, "-c", _DRIVER], input=json.dumps(cases), capture_output=True, text=True,
                       cwd=cwd, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    files = {
        "a_file": "x",
        "empty.toml": "",
        "malformed.toml": "[monte_carlo\nrealisations = 3\n",
        "malformed.json": '{"arm": {',
        "typo.toml": "[monte_carlo]\nrealisation = 100\n",
        "zero.toml": "[monte_carlo]\nrealisations = 0\n",
        "k1.toml": "[arm]\nk1 = -5\n",
        "horizon.toml": "[arm]\nhorizon_s = -1\n",
        "dt.toml": "[arm]\ndt = 0\n",
        "transient.toml": "[monte_carlo]\nhorizon_s = 2.0\ntransient_s = 5.0\n",
        "ts.toml": "[arm]\nTs = 1.5e-3\n",
        "type.toml": "[monte_carlo]\nrealisations = 100.0\n",
        "flat.json": json.dumps({"mc_realisations": 0}),
        "unreachable.toml": "[arm]\nz = 0.9\n",
    }
    for name, text in files.items():
        (d / name).write_text(text)
    cfg = lambda name: ["demo", "--out", str(d / "out"), "--config", str(d / name)]  # noqa: E731
    cases = {
        # (argv, expected exit code, substrings of the one stderr line)
        "out is a file": (["stability-map", "--out", str(d / "a_file")], 2, ["--out", "is a file"]),
        "out under a file": (["reproduce", "arm", "--out", str(d / "a_file" / "sub")], 2, ["is a file"]),
        "out unwritable": (["stability-map", "--out", "/proc/stjax-out"], 2, ["--out /proc/stjax-out"]),
        "demo out is a file": (["demo", "--out", str(d / "a_file")], 2, ["is a file"]),
        "config missing": (cfg("nope.toml"), 2, ["nope.toml", "no such file"]),
        "config empty": (cfg("empty.toml"), 2, ["empty", "--print-config"]),
        "config malformed": (cfg("malformed.toml"), 2, ["not valid TOML"]),
        "config malformed json": (cfg("malformed.json"), 2, ["not valid JSON"]),
        "config unknown key": (cfg("typo.toml"), 2, ["monte_carlo.realisation", "did you mean monte_carlo.realisations"]),
        "config 0 realisations": (cfg("zero.toml"), 2, ["monte_carlo.realisations = 0", "allowed: an integer in [1,"]),
        "config k1 -5": (cfg("k1.toml"), 2, ["arm.k1 = -5", "allowed: a number > 0"]),
        "config horizon -1": (cfg("horizon.toml"), 2, ["arm.horizon_s = -1", "allowed"]),
        "config dt 0": (cfg("dt.toml"), 2, ["arm.dt = 0", "allowed: a number in (0, 0.01]"]),
        "config transient past horizon": (cfg("transient.toml"), 2, ["monte_carlo.transient_s = 5", "horizon_s = 2"]),
        "config Ts not a multiple of dt": (cfg("ts.toml"), 2, ["arm.Ts = 0.0015", "multiple of dt"]),
        "config wrong type": (cfg("type.toml"), 2, ["monte_carlo.realisations = 100.0", "wrong type"]),
        "config old flat key": (cfg("flat.json"), 2, ["mc_realisations", "monte_carlo.realisations"]),
        "config unreachable task": (cfg("unreachable.toml"), 2, ["arm.z = 0.9", "workspace"]),
        "map n-k1 0": (["stability-map", "--out", str(d / "m"), "--n-k1", "0"], 2, ["--n-k1", "'0'", ">= 1"]),
        "map horizon -1": (["stability-map", "--out", str(d / "m"), "--horizon", "-1"], 2, ["--horizon", "'-1'"]),
        "map k2 flipped": (["stability-map", "--out", str(d / "m"), "--k2-min", "3", "--k2-max", "1"], 2,
                           ["--k2-min 3 --k2-max 1", "k2-min < k2-max"]),
        "map bad number": (["stability-map", "--out", str(d / "m"), "--k1-max", "abc"], 2, ["--k1-max", "'abc'"]),
        "stability kp list": (["stability", "--controller", "pd", "--kp=1,x", "--kv", "1,1", "--m-min", "1e-3",
                               "--Ts", "1e-3"], 2, ["argument --kp", "'x' is not a number"]),
        "stability missing gains": (["stability", "--k1", "1"], 2, ["needs --k2, --L"]),
        "stability not certified": (["stability", "--k1", "40", "--k2", "20", "--L", "30"], 1, []),
        "stability json error": (["stability", "--k1", "nan", "--json"], 2, ["argument --k1"]),
        "unknown command": (["fly"], 2, ["invalid choice"]),
        "demo progress": (["demo", "--out", str(d / "out"), "--progress", "fancy"], 2, ["--progress", "invalid choice"]),
        "reproduce progress": (["reproduce", "arm", "--out", str(d / "out"), "--progress", "1"], 2,
                               ["--progress", "invalid choice"]),
    }
    results = run_many([c[0] for c in cases.values()], cwd=d)
    return d, dict(zip(cases, [(c, r) for c, r in zip(cases.values(), results)]))


def test_every_bad_input_is_one_line_and_nonzero(bad_inputs):
    d, results = bad_inputs
    problems = []
    for name, ((argv, code, needles), (rc, out, err)) in results.items():
        lines = err.strip().splitlines()
        if rc != code:
            problems.append(f"{name}: exit {rc}, expected {code}: {err[-400:]}")
        elif code == 2 and len(lines) != 1:
            problems.append(f"{name}: {len(lines)} stderr lines: {err[-400:]}")
        elif code == 2 and not lines[0].startswith("stjax"):
            problems.append(f"{name}: {lines[0]}")
        elif any(n not in err for n in needles):
            problems.append(f"{name}: {needles} not all in {err!r}")
    assert not problems, "\n".join(problems)
    # nothing was written for a refused command
    assert not (d / "out").exists() and not (d / "out.partial").exists() and not (d / "m").exists()


def test_json_errors_are_json(bad_inputs):
    _, results = bad_inputs
    (_, _, _), (rc, out, err) = results["stability json error"]
    obj = json.loads(out)
    assert obj["exit_code"] == 2 and "--k1" in obj["error"] and "not finite" in obj["error"]


def test_not_certified_exits_1_and_prints_the_report(bad_inputs):
    _, results = bad_inputs
    (_, _, _), (rc, out, err) = results["stability not certified"]
    assert rc == 1 and "certificate: no" in out


def test_real_entry_point_version_and_an_error(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "stjax.cli", "--version"], capture_output=True, text=True, env=env,
                       timeout=300)
    assert p.returncode == 0 and p.stdout.startswith("stjax ") and p.stdout.split()[1][0].isdigit()
    p = subprocess.run([sys.executable, "-m", "stjax.cli", "stability-map", "--out", str(tmp_path / "m"), "--n-k1",
                        "0"], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "--n-k1" in p.stderr
