"""docs/user_guide.md's worked example (a pendulum plant, its sliding surface, super-twisting, a PD law) runs as
written, and what the guide says about it holds, checked against quantities the guide's code does not compute."""

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def guide():
    text = (ROOT / "docs" / "user_guide.md").read_text()
    example = text.split("## Adding a plant and a controller", 1)[1]
    blocks = re.findall(r"```python\n(.*?)```", example, re.S)
    assert len(blocks) >= 4  # plant, surface, the loop, batch + gradient, PD
    ns = {"__name__": "user_guide"}
    exec(compile("\n".join(blocks), "docs/user_guide.md", "exec"), ns)  # the guide's own asserts run here
    return ns


def test_super_twisting_integrator_estimates_the_perturbation(guide):
    # On the sliding surface ds/dt = u + phi = 0 with u = -k1 sig(s)^(1/2) + z and s ~ 0, so z -> -phi, where
    # phi = F / (m l^2) and F(t) = -0.5 cos(2t): at the end (t = 6 s) z = 0.5 cos(12) / 0.25.
    sol, plant = guide["sol"], guide["plant"]
    z = float(np.asarray(sol.final_cstate).reshape(-1)[0])
    expected = 0.5 * np.cos(2.0 * 6.0) / (plant.m * plant.l**2)
    assert abs(z - expected) < 1e-2 * abs(expected), (z, expected)


def test_the_loop_tracks_and_pd_does_not_cancel_the_disturbance(guide):
    st = float(guide["sol"].metrics["max_abs_error_after_transient"][0])
    pd = float(guide["pd"].metrics["max_abs_error_after_transient"][0])
    assert st < 1e-4 and pd > 100 * st  # the guide's sentence about the two laws
    # the surface's error dynamics: on s = 0, e' = -c e, so e stays at the sliding band's size
    tr = guide["sol"].trajectory
    t = np.asarray(tr["t"])
    s = np.asarray(tr["sigma"])[:, 0]
    assert np.max(np.abs(s[t >= 3.0])) < 1e-3


def test_batch_and_gradient(guide):
    summary = guide["stjax"].summarize(guide["batch"])
    assert summary["n"] == 16 and summary["n_failed"] == 0
    g = float(guide["jax"].grad(guide["iae"])(5.0))
    assert np.isfinite(g)
