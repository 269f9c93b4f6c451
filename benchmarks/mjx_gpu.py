"""MJX against the analytical engines at the same batch, on whatever device JAX has (meant for one GPU).

    python -m benchmarks.mjx_gpu --json benchmarks/results/gpu_mjx.json [--batches 256,4096] [--steps 200]

Measures realisation-steps per second (batch x steps / best wall time of a compiled call, compilation excluded
and reported separately) of:

* ``mjx``: ``jax.vmap(stjax.simulate)`` with ``stjax.MJXManipulatorPlant`` (the arm) or ``stjax.MJXExoskeletonPlant``
  (``--loop exo``);
* ``jax``: the same ``jax.vmap(stjax.simulate)`` with the analytical ``stjax.ManipulatorPlant`` /
  ``stjax.ExoskeletonPlant``;
* ``monte-carlo-<engine>``: ``stjax.monte_carlo`` with each engine that applies (``fast``, ``pallas`` on a GPU, and
  ``generic``), timed by its own ``timings["run"]`` on a second call (the first compiles).

Arm loop: the arm paper's super-twisting, sampled at 1 ms, RK4 at 1 ms, random cosine disturbances
(``stjax.random_cosine_disturbance``). Exoskeleton loop: ISTSMC on case 4's sine task, Ts = 10 ms, RK4 at 1 ms,
random sum-of-sines disturbances. Writes a list of records in the format of benchmarks/results/*.json, each naming
the device (``jax.devices()[0].device_kind``) and the machine. Uses only the public API.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time


def _machine():
    import jax
    import numpy as np

    d = jax.devices()[0]
    info = {"platform": d.platform, "device_kind": d.device_kind, "n_devices": len(jax.devices()),
            "jax_version": jax.__version__, "numpy_version": np.__version__, "python": platform.python_version(),
            "cpu_cores": os.cpu_count()}
    try:
        import mujoco

        info["mujoco_version"] = mujoco.__version__
    except ImportError:
        pass
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        info["cpu_model_name"] = names[0] if names else ""
    except OSError:
        pass
    return info


def _time(fn, budget_s, min_reps=3):
    times = []
    t_end = time.perf_counter() + budget_s
    while len(times) < min_reps or time.perf_counter() < t_end:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= 50:
            break
    return min(times), statistics.median(times), len(times)


def _setup(loop, dtype):
    import jax
    import numpy as np

    import stjax

    if loop == "arm":
        arm = stjax.anthropomorphic_arm()
        task, ctrl = stjax.arm_paper_task(arm), stjax.arm_super_twisting(arm)
        plants = {"jax": stjax.ManipulatorPlant(arm), "mjx": stjax.MJXManipulatorPlant.from_arm(arm)}
        dist_fn = lambda k: stjax.random_cosine_disturbance(k, 4)  # noqa: E731
        opts = dict(dt=1e-3)
        return plants, ctrl, task, dist_fn, opts, None
    deg = math.pi / 180.0
    task = stjax.SineJointTask(amplitude=np.array([-15.0, 20.0]) * deg, omega=np.full(2, 0.5), phase=np.zeros(2),
                               offset=np.zeros(2))
    ctrl = stjax.exo_super_twisting(c=(125.0, 75.0, 15.0), k1=40.0, k2=200.0, lam=-0.3)
    plants = {"jax": stjax.ExoskeletonPlant(), "mjx": stjax.MJXExoskeletonPlant.from_params()}
    dist_fn = lambda k: stjax.SumOfSinesExoDisturbance.sample(k, amplitude=(0.2, 0.1))  # noqa: E731
    x0 = plants["jax"].initial_state(jax.numpy.zeros(2))
    return plants, ctrl, task, dist_fn, dict(dt=1e-3, Ts=0.01), x0


def run(args):
    import equinox as eqx
    import jax
    import numpy as np

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import stjax

    machine = _machine()
    device = f"{machine['device_kind']} ({machine['platform']})"
    base = dict(device=device, command=" ".join(["python -m benchmarks.mjx_gpu"] + sys.argv[1:]),
                jax_version=jax.__version__, machine=machine)
    plants, ctrl, task, dist_fn, opts, x0 = _setup(args.loop, args.dtype)
    h = opts.get("Ts", opts["dt"])
    horizon = round(args.steps * h, 9)
    n_samples = args.steps
    steps = int(round(horizon / opts["dt"]))  # plant steps per realisation
    name = f"{args.loop}-{'st' if args.loop == 'arm' else 'istsmc'}-rk4"
    key = jax.random.PRNGKey(0)
    records = []

    @eqx.filter_jit
    def vsim(plant, ctrl, task, keys):
        def one(k):
            return stjax.simulate(plant, ctrl, task, dist_fn(k), horizon=horizon, x0=x0, **opts).metrics["iae_sum"]

        return jax.vmap(one)(keys)

    for B in args.batches:
        keys = jax.random.split(key, B)
        for backend, plant in plants.items():
            if backend not in args.backends:
                continue
            t0 = time.perf_counter()
            out = jax.block_until_ready(vsim(plant, ctrl, task, keys))
            compile_s = time.perf_counter() - t0
            best, median, reps = _time(lambda: jax.block_until_ready(vsim(plant, ctrl, task, keys)), args.budget_s)
            rec = dict(base, name=name, backend=backend, engine="generic", dtype=args.dtype, batch=B, steps=steps,
                       samples=n_samples, realisation_steps_per_s=B * steps / best, best_s=best, median_s=median,
                       reps=reps, compile_s=compile_s, n_failed=int(np.sum(~np.isfinite(np.asarray(out).sum(-1)))),
                       options=dict(opts, horizon=horizon, plant=type(plant).__name__))
            records.append(rec)
            _save(args, records)
            print(f"{name} {backend:5s} B={B:6d}: {rec['realisation_steps_per_s']:.3e} rs/s (best {best:.3f} s, "
                  f"compile+first {compile_s:.1f} s)", flush=True)
        for engine in args.engines:
            if engine == "pallas" and machine["platform"] != "gpu":
                continue
            kw = dict(horizon=horizon, chunk_size=B, progress=False, backend=engine, devices=[jax.devices()[0]],
                      x0=x0, **opts)
            try:
                r1 = stjax.monte_carlo(plants["jax"], ctrl, task, dist_fn, B, key, **kw)
                runs = [stjax.monte_carlo(plants["jax"], ctrl, task, dist_fn, B, key, **kw).timings["run"]
                        for _ in range(args.mc_reps)]
            except (ValueError, NotImplementedError) as e:  # the engine does not apply to this loop
                print(f"{name} monte-carlo-{engine} B={B}: skipped ({e})", flush=True)
                continue
            best = min(runs)
            rec = dict(base, name=name, backend=f"monte-carlo-{engine}", engine=r1.backend, dtype=args.dtype, batch=B,
                       steps=steps, samples=n_samples, realisation_steps_per_s=B * steps / best, best_s=best,
                       median_s=statistics.median(runs), reps=len(runs), compile_s=r1.timings.get("compile"),
                       n_failed=int(r1.summary["n_failed"]), options=dict(opts, horizon=horizon))
            records.append(rec)
            _save(args, records)
            print(f"{name} monte-carlo-{engine} (ran {r1.backend}) B={B:6d}: {rec['realisation_steps_per_s']:.3e} rs/s",
                  flush=True)
    return records


def _save(args, records):
    """Write the records measured so far (after each one: a run cut off keeps what it measured)."""
    if not args.json:
        return
    if not hasattr(args, "_old"):
        args._old = []
        if os.path.exists(args.json):
            with open(args.json) as f:
                args._old = json.load(f)
    with open(args.json, "w") as f:
        json.dump(args._old + records, f, indent=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the records here (a JSON list)")
    ap.add_argument("--loop", choices=["arm", "exo"], default="arm")
    ap.add_argument("--batches", default="64,1024,8192", help="comma-separated batch sizes")
    ap.add_argument("--steps", type=int, default=200, help="control samples per realisation")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    ap.add_argument("--backends", default="mjx,jax", help="vmap(simulate) plants: mjx,jax")
    ap.add_argument("--engines", default="fast,pallas,generic", help="stjax.monte_carlo engines ('' for none)")
    ap.add_argument("--budget-s", type=float, default=3.0, help="timing budget per configuration [s]")
    ap.add_argument("--mc-reps", type=int, default=3, help="timed monte_carlo calls per configuration")
    args = ap.parse_args(argv)
    args.batches = [int(b) for b in args.batches.split(",") if b]
    args.backends = [b for b in args.backends.split(",") if b]
    args.engines = [e for e in args.engines.split(",") if e]
    records = run(args)
    if args.json:
        _save(args, records)
        print(f"wrote {len(records)} records to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
