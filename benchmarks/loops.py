"""The two measured closed loops, built from the public API only.

* The arm's: 4-DOF arm (``stjax.anthropomorphic_arm``), the arm paper's super-twisting
  (``stjax.arm_super_twisting``), its task, RK4 at dt = 1 ms, the randomised cosine disturbance family.
* The exoskeleton's: the exo paper's ISTSMC (k1 = 40, k2 = 200, lam = -0.3, the Hurwitz surface c = (125, 75, 15))
  on the Table 1 plant, its case-4 sine reference, RK4 at dt = 1 ms with the controller sampled at Ts = 10 ms
  (Table 1), and a random sum-of-sines disturbance on both channels per realisation.

Each ``*_loop(dtype)`` sets JAX's x64 switch for ``dtype`` first (a child process runs one dtype).
"""

from __future__ import annotations

ARM_OPTS = dict(dt=1e-3)
EXO_OPTS = dict(dt=1e-3, Ts=0.01, transient_s=4.0)


def arm_loop(dtype):
    """``(stjax, arm, plant, controller, task)`` of the arm's loop."""
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import stjax

    arm = stjax.anthropomorphic_arm()
    plant = stjax.ManipulatorPlant(arm)
    ctrl = stjax.arm_super_twisting(arm)
    task = stjax.arm_paper_task(arm)
    return stjax, arm, plant, ctrl, task


def cosine_family(key):
    """One realisation of the arm's disturbance family."""
    import stjax

    return stjax.random_cosine_disturbance(key, 4)


def exo_loop(dtype):
    """``(stjax, plant, controller, task)`` of the exoskeleton's loop."""
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import numpy as np

    import stjax

    plant = stjax.ExoskeletonPlant()
    ctrl = stjax.exo_super_twisting()
    task = stjax.SineJointTask(amplitude=np.deg2rad([-15.0, 20.0]), omega=np.full(2, 0.5), phase=np.zeros(2),
                               offset=np.zeros(2))
    return stjax, plant, ctrl, task


def exo_family(key):
    """One realisation of the exoskeleton's disturbance family."""
    import stjax

    return stjax.SumOfSinesExoDisturbance.sample(key)


def loop(name, dtype):
    """The loop ``name`` (``"arm"`` or ``"exo"``) as ``(stjax, arm or None, plant, controller, task, family,
    options)``, ``options`` the simulator's (a fresh dict)."""
    if name == "exo":
        stjax, plant, ctrl, task = exo_loop(dtype)
        return stjax, None, plant, ctrl, task, exo_family, dict(EXO_OPTS)
    stjax, arm, plant, ctrl, task = arm_loop(dtype)
    return stjax, arm, plant, ctrl, task, cosine_family, dict(ARM_OPTS)
