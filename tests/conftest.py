"""Test configuration: float64 everywhere (set here, never at library import), seeded keys."""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")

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
