"""The arm's implicit laws warn where the surface slope times the sampling period exceeds 1/2: with the acceleration
held over a sample the deadbeat branch's map has det(A + I) = 2 - 4 slope T (docs/control_laws.md), so it diverges
there. Checked in validate, on concrete values; no simulation."""

import warnings

import numpy as np
import pytest

import stjax


@pytest.mark.parametrize("make", [stjax.arm_implicit_st, stjax.arm_conditioned_implicit_st])
def test_slope_times_period_above_one_half_warns(arm, make):
    plant = stjax.ManipulatorPlant(arm)
    fast = make(arm, slope=np.array([20.0, 20.0, 600.0, 20.0]), Ts=1e-3)  # joint 2: slope Ts = 0.6
    with pytest.warns(RuntimeWarning, match=r"slope \* Ts = 0\.6 > 1/2 \(entry 2\)"):
        fast.validate(plant, dt=1e-3, Ts=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make(arm, slope=np.full(4, 400.0), Ts=1e-3).validate(plant, dt=1e-3, Ts=1e-3)  # 0.4: no warning
