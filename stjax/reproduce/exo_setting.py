"""The exoskeleton reproduction's setting: the paper's constants, our choices, and how runs are batched.

Setting (all cases): the Table 1 exoskeleton (``ExoskeletonPlant()``, B = 0.01 N m s/rad assumed), plant integrated
by RK4 at dt = 1 ms, every controller sampled with zero-order hold at Ts = 0.01 s (Table 1), start at rest at the
static equilibrium q0 = (0, 0) (theta0 = q0 + K^-1 G(q0)). Gains from Table 2, except the surface: the paper's
c = (50, 1, 1) is not Hurwitz and is refused (the refusal is recorded) before any simulation; we use the triple pole
at -5, c = (125, 75, 15).

Compilation: one compiled program per (controller type, task type, horizon); every batch of runs of the same type
is one ``jax.vmap`` over stacked controllers and disturbances (gains, exponents and fault gains are traced arrays),
so the four compiled programs (super-twisting/PID x step/sine) serve all 24 closed-loop runs.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import PID, exo_super_twisting, simulate

from ..papers import (EXO_C_PAPER, EXO_C_USED, EXO_FAULT_GAIN, EXO_K1, EXO_K2, EXO_LAM_ISTSMC, EXO_LAM_STSMC,
                      EXO_LAMS_CASE3, EXO_PID_GAINS, EXO_SINE_AMP_DEG, EXO_SINE_OMEGA, EXO_T_FAULT, EXO_TS)

DT = 1e-3  # plant RK4 step [s]
TS = EXO_TS  # controller period (Table 1) [s]
TRANSIENT = 4.0  # "after transient" metrics start here [s]
H_STEP = 6.0  # case 1 horizon [s]
H_SINE = 15.0  # cases 2-4 horizon [s]
T_FAULT = EXO_T_FAULT  # case 2 fault onset [s]
FAULT_GAIN = EXO_FAULT_GAIN  # +50 % torque output on joint 2
STEP_DEG = 20.0  # case 1 step amplitude on joint 2 [deg] (not given by the paper)
SINE_AMP_DEG = EXO_SINE_AMP_DEG  # case 4: qr1 = -15 sin(0.5 t) deg, qr2 = 20 sin(0.5 t) deg
SINE_OMEGA = EXO_SINE_OMEGA  # [rad/s]

C_PAPER = EXO_C_PAPER  # Table 2 (not Hurwitz: refused)
C_USED = EXO_C_USED  # triple pole at -5
K1_PAPER, K2_PAPER = EXO_K1, EXO_K2
LAM_STSMC, LAM_ISTSMC = EXO_LAM_STSMC, EXO_LAM_ISTSMC
LAMS_CASE3 = EXO_LAMS_CASE3
PID_GAINS = EXO_PID_GAINS  # Table 2, per joint
RECOVERY_BANDS = (1e-2, 1e-3)  # [rad]; the first is the primary `recovery_time_s`
T_RECOVER_DESIGN = 1.0  # [s]: L = (size of the fault's jump in ds/dt) / this (see levant_from_fault)
COMMUTATION_HALF_WINDOW = (0.5, 1.0)  # window [t_rev - 0.5, t_rev + 1.0] s around each reference reversal

PAPER_CLAIMS = {
    "case1": "PID: 11 % overshoot. STSMC: no overshoot, tracks the step only after 0.7 s. ISTSMC: tracks after 0.3 s "
             "without overshoot, 57 % faster than STSMC (Fig. 4).",
    "case2": "+50 % torque output on joint 2 at 5.9 s: PID loses stability; STSMC gradually converges after 0.7 s; "
             "ISTSMC overcomes the disturbance within 0.1 s (Fig. 3).",
    "case3": "k1 = 40, k2 = 200, lambda = -0.45, -0.3, -0.1: increasing lambda increases chattering but decreases the "
             "tracking error (Fig. 5).",
    "case4": "qr1 = -15 sin(0.5t) deg, qr2 = 20 sin(0.5t) deg from 0: STSMC and ISTSMC track within 0.1 s; ISTSMC's "
             "steady-state error of joint 1 is ~70 % less than PID's and its commutation error 40 % less than "
             "STSMC's; ISTSMC's torque is similar to the others with less vibration (Figs. 6, 7).",
}

# --------------------------------------------------------------------------------------------------------------
# Controllers and batching


class HoldingPID(PID):
    """:class:`PID` whose integrator starts at ``i0`` (bumpless start).

    With ``i0 = G(q0) / ki`` the PID's output at t = 0 is the holding torque G(q0), so the static-equilibrium start
    is an equilibrium of the closed loop too (a PID that has been holding the arm before the experiment). With
    ``i0 = 0`` the motor torque drops to 0 at t = 0 and the arm falls under 12.4 N m of gravity.
    """

    i0: object = eqx.field(converter=jnp.asarray, default=0.0)

    def init(self, y0, refs0):
        return jnp.broadcast_to(self.i0, (self.n_dof,)).astype(jnp.result_type(y0))


def _stack(items):
    return jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(v) for v in a]), *items)


SIMULATION_COUNT = [0]  # simulations started by this module (to show the refusal comes first)


@eqx.filter_jit
def _vsim(plant, controllers, task, disturbances, x0, horizon):
    """One compiled program per (controller type, task type, batch size, horizon): vmap over stacked runs."""

    def one(c, d):
        return simulate(plant, c, task, d, horizon=horizon, dt=DT, Ts=TS, x0=x0, transient_s=TRANSIENT,
                              record_every=1)

    return jax.vmap(one)(controllers, disturbances)


def run_batch(plant, controllers, task, disturbances, x0, horizon, timings, name):
    SIMULATION_COUNT[0] += len(controllers)
    t = time.perf_counter()
    sol = jax.block_until_ready(_vsim(plant, _stack(controllers), task, _stack(disturbances), x0, float(horizon)))
    timings[name] = round(time.perf_counter() - t, 2)
    return sol


def unbatch(sol, i):
    return jax.tree_util.tree_map(lambda a: np.asarray(a[i]), sol)


def st_law(k1, k2, lam):
    return exo_super_twisting(c=C_USED, k1=float(k1), k2=float(k2), lam=float(lam))
