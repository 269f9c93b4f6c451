"""Throughput, compile time, memory, flops and gradient cost of the arm's ST loop and the exoskeleton's ISTSMC loop.

    python -m benchmarks.run --json benchmarks/results/cpu.json [--quick] [--png PATH]

Every measurement runs in a fresh child process (so float32 and float64 runs do not share JAX's x64 switch, the
number of forced host devices can differ, and the peak resident memory belongs to one configuration), which prints
its records; the parent collects them, writes the JSON after each job (an interrupted run keeps what it finished)
and draws the plot. The jobs: benchmarks/throughput.py, baselines.py (NumPy and Pinocchio loops), gradient.py and
fulltask.py; the plans: plans.py. See benchmarks/README.md for what each record holds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from . import machine
from .baselines import job_numpy
from .fulltask import job_fulltask
from .gradient import job_grad
from .plans import plan as make_plan
from .plot import plot
from .throughput import job_throughput

JOBS = {"throughput": job_throughput, "numpy": job_numpy, "grad": job_grad, "fulltask": job_fulltask}


def run_job(spec_json):
    """Child process: run one job (a JSON dict) and print its records; a failed job is a record too."""
    job = json.loads(spec_json)
    base = dict(device=None, command=job.pop("_command"))
    try:
        info = machine.device_info()
        dev = (f"{info.get('cpu_model_name', 'CPU')}, {info['cpu_cores']} cores" if info["platform"] == "cpu"
               else f"{info['device_kind']} x{info['n_devices']}")
        base.update(device=dev, jax_version=info["jax_version"], machine=info)
        JOBS[job["kind"]](job, base)
    except Exception as exc:  # a failed job is a record too, not a lost run
        import traceback

        traceback.print_exc()
        machine.emit(dict(base, name=f"{job['kind']}-failed", backend=job.get("backend"), dtype=job.get("dtype"),
                          error=f"{type(exc).__name__}: {exc}"[:2000]))


def run_child(job, command, timeout):
    """Parent: run ``job`` in a fresh ``python -m benchmarks.run --child`` process; its records (a timeout is one)."""
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    n_dev = job.get("devices", 1)
    flags = env.get("XLA_FLAGS", "")
    if n_dev > 1 and "xla_force_host_platform_device_count" not in flags:
        env["XLA_FLAGS"] = (flags + f" --xla_force_host_platform_device_count={n_dev}").strip()
    spec = json.dumps(dict(job, _command=command))
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "benchmarks.run", "--child", spec], env=env, text=True,
                           capture_output=True, timeout=timeout)
        out, err, rc = p.stdout, p.stderr, p.returncode
    except subprocess.TimeoutExpired as e:
        out, err, rc = (e.stdout or b"").decode() if isinstance(e.stdout, bytes) else (e.stdout or ""), "", "timeout"
    recs = [json.loads(line[len(machine.RECORD):]) for line in out.splitlines() if line.startswith(machine.RECORD)]
    if rc == "timeout":
        recs.append(dict(name=f"{job['kind']}-timeout", backend=job.get("backend"), dtype=job.get("dtype"),
                         error=f"killed after {timeout:.0f} s", job=job, command=command))
    if rc != 0:
        tail = "\n".join([ln for ln in err.splitlines() if "slow_operation_alarm" not in ln and ln.strip("*")][-15:])
        print(f"  job {job['kind']}/{job.get('backend')}/{job.get('dtype')} exited {rc}:\n{tail}", flush=True)
    print(f"  {len(recs)} records in {time.perf_counter() - t0:.1f} s", flush=True)
    return recs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="output JSON (a list of records)")
    ap.add_argument("--png", help="plot (default: the JSON path with .png)")
    ap.add_argument("--quick", action="store_true", help="< 3 min on 2 CPU cores")
    ap.add_argument("--gpu", action="store_true", help="the GPU plan (batches up to 2**20)")
    ap.add_argument("--only", help="comma-separated job kinds to run (throughput,numpy,grad,fulltask)")
    ap.add_argument("--backend", help="comma-separated backends to run (jax-fast,jax-pallas,jax,mjx,...)")
    ap.add_argument("--dtype", help="comma-separated dtypes to run (float32,float64)")
    ap.add_argument("--timeout", type=float, default=900.0, help="per job [s]")
    ap.add_argument("--deadline", type=float, default=None, help="launch no job after this many seconds")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return run_job(a.child)
    if not a.json:
        ap.error("--json is required")
    command = "python -m benchmarks.run " + " ".join(argv if argv is not None else sys.argv[1:])
    plan = make_plan(a.quick, a.gpu)
    if a.only:
        plan = [j for j in plan if j["kind"] in a.only.split(",")]
    if a.backend:
        plan = [j for j in plan if j.get("backend") in a.backend.split(",")]
    if a.dtype:
        plan = [j for j in plan if j.get("dtype") in a.dtype.split(",")]
    records = []
    t0 = time.perf_counter()
    os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
    for i, job in enumerate(plan):
        elapsed = time.perf_counter() - t0
        if a.deadline is not None and elapsed > a.deadline:
            print(f"[{i + 1}/{len(plan)}] skipped (deadline): {job}", flush=True)
            records.append(dict(name=f"{job['kind']}-skipped", backend=job.get("backend"), dtype=job.get("dtype"),
                                error="not run: the run's --deadline had passed", job=job, command=command))
            continue
        timeout = min(a.timeout, job.pop("timeout", a.timeout))
        if a.deadline is not None:
            timeout = min(timeout, max(30.0, a.deadline + 60.0 - elapsed))
        print(f"[{i + 1}/{len(plan)}] {job}  (load {machine.load()}, timeout {timeout:.0f} s)", flush=True)
        records += run_child(job, command, timeout)
        with open(a.json, "w") as f:
            json.dump(records, f, indent=1)
    png = a.png or os.path.splitext(a.json)[0] + ".png"
    plot(records, png)
    print(f"{len(records)} records, {time.perf_counter() - t0:.0f} s -> {a.json}, {png}")
    for r in records:
        if "realisation_steps_per_s" in r:
            extra = f" mode={r['mode']} x{r['cost_relative_to_forward']:.2f} fwd" if "mode" in r else ""
            print(f"  {r['name']:22s} {r['backend']:10s} {r['dtype']:8s} B={r['batch']:<8d} dev={r.get('n_devices', 1)}"
                  f" {r['realisation_steps_per_s']:10.3g} rs/s  compile {r.get('compile_s', 0):6.1f} s{extra}")
        else:
            print(f"  {r.get('name')}: {r.get('error')}")


if __name__ == "__main__":
    main()
