"""Closed loop on both backends, short horizons: the arm paper's super-twisting on its task (sampled at 1 ms, RK4)
and ISTSMC on the exoskeleton paper's case 4 (Ts = 10 ms, RK4 at 1 ms), each simulated with the analytical plant
and with its MJX twin, same controller, task, disturbance and metrics code (experiments/mjx_crosscheck.py has the
full horizons, PD+ too, and the figure).

Both backends run stjax's integrator over their own forward dynamics, so the loops differ only by the rounding of
two algorithms for the same accelerations (and, for the exoskeleton, MuJoCo's 1e-14 kg m^2 body inertia on the
point-mass links). Tolerances are a few orders above what was measured (printed with ``-s``).
"""

import numpy as np
import pytest

from experiments import mjx_crosscheck as xc

ARM_H, EXO_H = 0.1, 0.2  # [s]: 100 plant steps; 20 controller samples of 10 ms


@pytest.fixture(scope="module")
def arm_setup():
    return xc.arm_setup()


@pytest.mark.slow  # two MJX closed loops, each compiled beside its analytical twin: `pytest -m slow`
@pytest.mark.parametrize("case", ["arm_st", "exo_istsmc_case4"])
def test_backends_agree_in_closed_loop(case, arm_setup):
    setup, horizon = (arm_setup, ARM_H) if case.startswith("arm") else (xc.exo_setup(), EXO_H)
    res, sols = xc.run_case(case, setup, horizon)
    worst_metric = max(res["metrics_max_rel_diff"].values())
    print(f"\n[{case}] max |q_mjx - q| {res['max_abs_dq_rad']:.2e} rad, max |dtau| {res['max_abs_dtau_Nm']:.2e} N m, "
          f"worst metric rel diff {worst_metric:.2e}, wall {res['wall_s_compile_and_run']}")
    assert res["status"] == {"analytical": "ok", "mjx": "ok"}
    # The loop is really closed and moving: the controller acts and the arm follows a moving reference.
    tau = np.asarray(sols["analytical"].trajectory["tau"])
    assert np.max(np.abs(tau)) > 1e-2
    assert res["max_abs_dq_rad"] < 1e-10
    assert res["max_abs_dtau_Nm"] < 1e-4
    assert worst_metric < 1e-8
