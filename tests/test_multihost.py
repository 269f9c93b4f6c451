"""Multi-host Monte Carlo on one machine: two JAX processes on 127.0.0.1 (CPU, gloo collectives) run
:func:`stjax.monte_carlo` over both, after :func:`stjax.initialize_distributed`.

Each process must receive all results, bit-identical to one process with the same number of devices (two): the
per-device program is the same whether the devices belong to one process or to two. Against one device the results
agree to rounding only: with several devices XLA compiles the program partitioned (``num_partitions = 2``) and makes
other fusion decisions, and XLA:CPU contracts ``a*b + c`` into fused multiply-adds inside a fusion, so the last bit
of a few sums differs (docs/multihost.md; tests/test_montecarlo.py compares one device with four).

Kept small for a 2-core machine: the general engine with explicit Euler, 8 steps, 32 realisations; each process
compiles in a few seconds.
"""

import os
import socket
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import stjax

N = 32
OPTS = dict(horizon=0.008, dt=1e-3, integrator="euler", backend="generic", chunk_size=32, progress=False)
TIMEOUT_S = 600  # generous: a loaded 2-core machine took 6 min for the whole test

WORKER = textwrap.dedent(
    f"""
    import sys
    import jax

    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import stjax

    assert stjax.initialize_distributed()  # reads JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID
    assert jax.process_count() == 2 and len(jax.local_devices()) == 1 and len(jax.devices()) == 2
    arm = stjax.anthropomorphic_arm()
    res = stjax.monte_carlo(stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm), stjax.arm_paper_task(arm),
                            lambda k: stjax.random_cosine_disturbance(k, 4), {N}, jax.random.PRNGKey(7),
                            **{OPTS!r})
    assert res.n_devices == 2, res.n_devices
    np.savez(sys.argv[1], status=res.status, fail_time=res.fail_time, **res.metrics)
    jax.distributed.shutdown()
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _opt_flags() -> str:
    """This session's XLA flags without the forced device count (each process has its one CPU device): the same
    backend optimisation level as the in-process comparison, so the programs are compiled alike."""
    return " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f)


def _run_two_processes(tmp_path):
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    root = os.path.dirname(os.path.dirname(os.path.abspath(stjax.__file__)))
    port = _free_port()
    procs = []
    for pid in range(2):
        env = dict(os.environ, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2",
                   JAX_PROCESS_ID=str(pid), JAX_PLATFORMS="cpu", XLA_FLAGS=_opt_flags(),
                   PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
        procs.append(subprocess.Popen([sys.executable, str(script), str(tmp_path / f"p{pid}.npz")], env=env,
                                      cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    logs = []
    try:
        for p in procs:
            logs.append(p.communicate(timeout=TIMEOUT_S)[0])
    except subprocess.TimeoutExpired:
        for p in procs:
            p.kill()
        pytest.fail(f"the two JAX processes did not finish within {TIMEOUT_S} s")
    for pid, (p, log) in enumerate(zip(procs, logs)):
        assert p.returncode == 0, f"process {pid} failed:\n{log[-3000:]}"
    return [np.load(tmp_path / f"p{pid}.npz") for pid in range(2)]


def _monte_carlo_here(devices):
    arm = stjax.anthropomorphic_arm()
    res = stjax.monte_carlo(stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm), stjax.arm_paper_task(arm),
                            lambda k: stjax.random_cosine_disturbance(k, 4), N, jax.random.PRNGKey(7),
                            devices=devices, **OPTS)
    return dict(status=res.status, fail_time=res.fail_time, **res.metrics)


@pytest.mark.slow  # two JAX processes of their own: `pytest -m slow`
@pytest.mark.skipif(len(jax.devices()) < 2, reason="needs 2 forced CPU devices (tests/conftest.py sets 4)")
def test_two_processes_give_every_process_all_results_bit_identical_to_two_devices(tmp_path):
    p0, p1 = _run_two_processes(tmp_path)
    two = _monte_carlo_here(jax.devices()[:2])  # one process, two devices
    assert set(p0.files) == set(two) == set(p1.files)
    for k in two:
        assert p0[k].shape[0] == N, k  # every process holds all realisations, not only its own half
        np.testing.assert_array_equal(p0[k], p1[k], err_msg=k)
        np.testing.assert_array_equal(p0[k], two[k], err_msg=k)
