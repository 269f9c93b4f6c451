"""Test configuration: float64 everywhere (set here, never at library import), seeded keys, and one persistent XLA
compilation cache for the whole run.

Why the cache: most of the suite's time is XLA compiling the same closed loops again -- in each xdist worker, in each
CLI run of a determinism or resume test (a new plant object keys a new jit entry), in the subprocesses of the CLI
tests. JAX's persistent compilation cache keys a compiled program by its HLO and options, so an identical program
compiled anywhere in the run is loaded instead. The controller process makes a fresh, empty folder per run (so a
run's time is that of a cold start, as on CI) and every process it starts inherits it through the environment;
``STJAX_TEST_XLA_CACHE=0`` turns it off.
"""

import os
import shutil
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
_OWN_CACHE = None
if os.environ.get("STJAX_TEST_XLA_CACHE", "1") != "0" and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    # The controller (or a run without xdist) imports this first; xdist workers and subprocesses inherit the folder.
    _OWN_CACHE = os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="stjax-test-xla-cache-")

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)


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


def pytest_unconfigure(config):
    if _OWN_CACHE is not None:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
