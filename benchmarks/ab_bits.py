"""Before/after check of a refactoring of the engines without a GPU: two source trees imported in one process as
differently named packages (as ``benchmarks/ab_inproc.py``), then for each engine (general, fast path, interpreted
kernel) whether the two trees give bit-identical results on a fixed batch, and the kernel's and the fast path's
operation counts per realisation-step from their jaxprs (``benchmarks/opcount.py``).

    mkdir -p PKGS && cp -r OLD/stjax PKGS/stjax_before && cp -r stjax PKGS/stjax_after
    AB_PKGS=PKGS python -m benchmarks.ab_bits stjax_before,stjax_after [--json benchmarks/results/....json]
"""
import argparse
import importlib
import json
import os
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.environ.get("AB_PKGS", "pkgs"))


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("packages")
    p.add_argument("--json")
    p.add_argument("--steps", type=int, default=20)
    a = p.parse_args(argv)
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from . import opcount

    names = a.packages.split(",")
    results, ops = {}, {}
    for nm in names:
        st = importlib.import_module(nm)
        arm = st.anthropomorphic_arm()
        plant, task = st.ManipulatorPlant(arm), st.arm_paper_task(arm)
        ctrl = st.arm_super_twisting(arm)
        keys = jax.random.split(jax.random.PRNGKey(6), 8)
        dist = jax.vmap(lambda k: st.random_cosine_disturbance(k, 4))(keys)
        x_ref = st.montecarlo.default_initial_state(plant, task)
        x0 = jax.vmap(lambda k: st.sample_initial_state(k, x_ref, q_std=0.02))(keys)
        kw = dict(x0=x0, in_axes=(None, None, 0, 0), horizon=a.steps * 1e-3, dt=1e-3)
        results[nm] = {}
        for be, extra in (("generic", {}), ("fast", {}), ("pallas", dict(interpret=True, block=8))):
            sol = st.simulate_batch(plant, ctrl, task, dist, backend=be, **kw, **extra)
            results[nm][be] = jax.tree_util.tree_map(np.asarray, (sol.metrics, sol.status, sol.fail_time,
                                                                   sol.final_state, sol.final_cstate))
        def per_step(engine, options, kernel_only):
            # as opcount.batch_arith_per_step, with this package's own disturbance family
            counts = []
            for steps in (10, 20):
                cj = jax.make_jaxpr(lambda d: st.simulate_batch(plant, ctrl, task, d, backend=engine, options=options,
                                                                horizon=steps * 1e-3, dt=1e-3).metrics)(dist)
                counts.append(opcount.count_ops(opcount._pallas_jaxpr(cj.jaxpr) if kernel_only else cj.jaxpr))
            return [(counts[1][i] - counts[0][i]) / (10 * 8) for i in range(2)]

        ops[nm] = {"pallas": per_step("pallas", st.KernelOptions(interpret=True, block=8), True),
                   "fast": per_step("fast", st.FastOptions(), False)}
    ref = names[0]
    out = {"packages": names, "steps": a.steps, "ops_per_realisation_step": ops, "bit_identical": {},
           "max_abs_difference": {}}
    for nm in names[1:]:
        for be in results[ref]:
            la = jax.tree_util.tree_leaves(results[ref][be])
            lb = jax.tree_util.tree_leaves(results[nm][be])
            same = len(la) == len(lb) and all(np.array_equal(x, y, equal_nan=True) for x, y in zip(la, lb))
            diff = max(float(np.nanmax(np.abs(np.asarray(x, float) - np.asarray(y, float)))) if np.size(x) else 0.0
                       for x, y in zip(la, lb))
            out["bit_identical"][f"{nm}/{be}"] = bool(same)
            out["max_abs_difference"][f"{nm}/{be}"] = diff
    print("ABBITS", json.dumps(out))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
