"""Explicit against proper implicit super-twisting at the same gains, on the arm paper's loop and the exoskeleton's
case 4: ``python -m experiments.implicit_st_check --out results/implicit_st/check.json``.

A thin script over the public API. Arm: the paper's task and disturbance, gains (63, 1980), slope 2.9, RK4 at
dt = Ts = 1 ms, 8 s, metrics after 5 s. Exoskeleton: case 4 (qr1 = -15 deg sin(0.5 t), qr2 = 20 deg sin(0.5 t)),
STSMC (lam = -1/2) with c = (125, 75, 15), k1 = 40, k2 = 200, Ts = 10 ms, RK4 at 1 ms, 8 s, metrics after 4 s.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import jax
import numpy as np

import stjax


def _late(sol, key, t_from, Ts):
    tr = np.asarray(sol.trajectory[key])
    return np.abs(tr[int(round(t_from / Ts)):]).max(axis=0).tolist()


def run_arm(horizon=8.0, transient=5.0):
    arm = stjax.anthropomorphic_arm()
    plant, task, dist = stjax.ManipulatorPlant(arm), stjax.arm_paper_task(arm), stjax.arm_paper_disturbance()
    out = {}
    for name, ctrl in (("explicit", stjax.arm_super_twisting(arm)), ("implicit", stjax.arm_implicit_st(arm))):
        t0 = time.perf_counter()
        sol = stjax.simulate(plant, ctrl, task, dist, horizon=horizon, dt=1e-3, transient_s=transient, record_every=1)
        m = {k: np.asarray(v).tolist() for k, v in sol.metrics.items()
             if k in ("max_abs_error_after_transient", "chattering_index", "iae_sum", "peak_torque")}
        m["max_abs_sigma_after_transient"] = _late(sol, "sigma", transient, 1e-3)
        m["status"] = stjax.STATUS_NAMES[int(sol.status)]
        m["seconds"] = time.perf_counter() - t0
        out[name] = m
        print(name, m, file=sys.stderr, flush=True)
    return out


def run_exo(horizon=8.0, transient=4.0, Ts=0.01):
    task = stjax.SineJointTask(amplitude=np.deg2rad([-15.0, 20.0]), omega=np.array([0.5, 0.5]), phase=np.zeros(2),
                               offset=np.zeros(2))
    plant = stjax.ExoskeletonPlant()
    out = {}
    for name, ctrl in (("explicit", stjax.exo_super_twisting(k1=40.0, k2=200.0, lam=-0.5)),
                       ("implicit", stjax.exo_implicit_st(k1=40.0, k2=200.0, Ts=Ts))):
        t0 = time.perf_counter()
        sol = stjax.simulate(plant, ctrl, task, None, horizon=horizon, dt=1e-3, Ts=Ts, transient_s=transient,
                             record_every=1)
        m = {k: np.asarray(v).tolist() for k, v in sol.metrics.items()
             if k in ("max_abs_error_after_transient", "chattering_index", "iae_integral", "peak_torque")}
        m["max_abs_sigma_after_transient"] = _late(sol, "sigma", transient, Ts)
        m["status"] = stjax.STATUS_NAMES[int(sol.status)]
        m["seconds"] = time.perf_counter() - t0
        out[name] = m
        print(name, m, file=sys.stderr, flush=True)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/implicit_st/check.json")
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    res = {"command": "python -m experiments.implicit_st_check " + " ".join(argv or sys.argv[1:]),
           "machine": platform.platform(), "arm": run_arm(), "exo": run_exo()}
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
