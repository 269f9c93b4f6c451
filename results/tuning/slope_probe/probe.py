# PYTHONPATH=. python results/tuning/slope_probe/probe.py HORIZON N_REAL MARGINS SLOPES (uses stjax.tune internals; key PRNGKey(5); the "st" column lists the statuses over all designs)
import sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp, numpy as np
from stjax.tune.run import _family
from stjax.tune.objective import arm_rollouts
T = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
NR = int(sys.argv[2]) if len(sys.argv) > 2 else 32
arm, task, plant, fam, margin, need = _family(2.5, 1)
L = np.asarray(fam["worst"]); print("L", L)
ms = [float(x) for x in sys.argv[3].split(",")] if len(sys.argv) > 3 else [1.2, 1.5, 2.0]; ss = [float(x) for x in sys.argv[4].split(",")] if len(sys.argv) > 4 else [20, 40, 80, 160, 320, 640]
pts = [(m, s) for m in ms for s in ss]
d = {"k1": np.stack([1.5 * np.sqrt(m * L) for m, s in pts]), "k2": np.stack([1.1 * m * L for m, s in pts]),
     "surface_slope": np.stack([np.full(4, float(s)) for m, s in pts])}
keys = jax.random.split(jax.random.PRNGKey(5), NR)
t0 = time.time()
met, st = arm_rollouts(plant, task, d, keys, horizon=T)
met = jax.tree_util.tree_map(np.asarray, met); st = np.asarray(st)
print("wall", time.time() - t0)
for i, (m, s) in enumerate(pts):
    iae = met["iae_integral"][i].sum(-1); ch = met["chattering_index"][i]
    lost = (met["max_abs_error_after_transient"][i] > 0.1).any(-1) | (st[i] != 0)
    print(f"m {m:4} s {s:4} iae mean {iae.mean():.3e} p95 {np.quantile(iae,.95):.3e} chat {ch.sum(-1).mean():7.1f} "
          f"perjoint {np.round(ch.mean(0),1)} lost {lost.mean():.3f} st {np.unique(st)}", flush=True)
