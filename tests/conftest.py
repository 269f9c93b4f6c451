"""Test configuration: float64 everywhere (set here, never at library import), seeded keys, the shared arm loop.

``STJAX_TEST_CPU_LOG=FILE``: every test appends one line ``nodeid<TAB>cpu_s<TAB>wall_s`` to FILE (setup, call and
teardown together; CPU of the worker process, all its threads, plus the children it waited for: subprocesses,
notebook kernels, the demo's workers). Unlike pytest's ``--durations`` (wall time) it does not grow when other jobs
share the machine; ``results/demo_timing/sum_durations.py --cpu FILE`` sums it per file.
"""

import atexit
import os
import resource
import shutil
import tempfile
import time

# Four forced CPU devices (sharding tests), and XLA's backend optimisation level 0 for every program the suite
# compiles, here and in the processes it starts (they inherit XLA_FLAGS): the suite's programs run for
# milliseconds and compiling them is what costs. Level 0 leaves the results as they are (no fast-math at any
# level; tests compare engines to 1e-9 or bit for bit, all compiled alike) and cut the CPU time of
# tests/test_simulate.py from 55.6 s to 46.4 s (the arm batch's two compilations: 31.9 s -> 22.6 s).
# STJAX_TEST_XLA_OPT=default keeps XLA's default level (to compare).
FAST_COMPILE = "--xla_backend_optimization_level=0"
_flags = os.environ.get("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
if os.environ.get("STJAX_TEST_XLA_OPT") != "default" and "xla_backend_optimization_level" not in _flags:
    _flags = f"{_flags} {FAST_COMPILE}"
os.environ["XLA_FLAGS"] = _flags.strip()

# `stjax tune` keeps JAX's persistent compilation cache in ~/.cache/stjax/xla unless STJAX_COMPILE_CACHE names
# another folder: the suite's processes share one of their own, fresh for every run (made by the controlling process,
# inherited by the xdist workers and their subprocesses), so a run's time does not depend on earlier runs.
if "STJAX_COMPILE_CACHE" not in os.environ and "PYTEST_XDIST_WORKER" not in os.environ:
    os.environ["STJAX_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="stjax-test-xla-")
    atexit.register(shutil.rmtree, os.environ["STJAX_COMPILE_CACHE"], True)

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

_CPU_LOG = os.environ.get("STJAX_TEST_CPU_LOG")


def _cpu_s() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


if _CPU_LOG:
    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        c, w = _cpu_s(), time.perf_counter()
        yield
        with open(_CPU_LOG, "a") as f:  # one short line per write: appends from several workers do not interleave
            f.write(f"{item.nodeid}\t{_cpu_s() - c:.2f}\t{time.perf_counter() - w:.2f}\n")


# The heaviest files first (measured: results/demo_timing/, per-file sums of --durations): with --dist loadfile
# --no-loadscope-reorder (pyproject.toml) xdist hands the files out in collection order, one at a time to whichever
# worker is free, so a heavy file collected last would run alone at the end while the other worker idles. The rest
# keep their order.
HEAVY_FIRST = ("test_pallas_arm.py", "test_tune_cli.py", "test_tune_pdplus.py", "test_engine_laws.py",
               "test_montecarlo.py", "test_cli.py", "test_engines.py", "test_tune.py", "test_tune_api.py",
               "test_mjx_closed_loop.py", "test_notebooks.py", "test_implicit_st.py", "test_multihost.py",
               "test_mujoco_arm.py", "test_numpy_exo_loop.py", "test_mjx_exo.py", "test_tune_exo.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))  # stable: the order inside a file is kept


@pytest.fixture(scope="session")
def arm():
    import stjax

    return stjax.anthropomorphic_arm()


@pytest.fixture(scope="session")
def loop(arm):
    """The arm paper's super-twisting closed loop: (plant, controller, task)."""
    import stjax

    return stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm), stjax.arm_paper_task(arm)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
