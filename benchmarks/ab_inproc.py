"""In-process interleaved A/B of the CPU fast path: two or more source trees imported in one process as differently
named packages, each compiled once, then timed alternately (A B ... then ... B A), so all see the same machine state.

    mkdir -p PKGS && cp -r OLD/stjax PKGS/stjax_before && cp -r stjax PKGS/stjax_after
    AB_PKGS=PKGS python benchmarks/ab_inproc.py float64 stjax_before,stjax_after 8 2.0   # dtype, packages, reps, horizon
    AB_PKGS=PKGS python benchmarks/ab_inproc.py float64 stjax_before,stjax_after 8 0.5 conditioned 1.8  # law, limit

(a tree whose code imports ``stjax.x`` by absolute name needs that name edited to the package's). Prints one
``ABINPROC {json}`` line with the min, median and every timed ``timings["run"]`` of 2048 realisations in chunks of
1024 on 2 XLA host devices. One process per tree (``benchmarks/ab_engine.py``) was too noisy on this machine: the
same tree's best-of-3 differed by 25 % between processes.
"""
import importlib, json, os, sys, time
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.environ.get("AB_PKGS", "pkgs"))
import jax
dtype = sys.argv[1]; names = sys.argv[2].split(","); reps = int(sys.argv[3]); H = float(sys.argv[4])
law = sys.argv[5] if len(sys.argv) > 5 else "plain"; lim = float(sys.argv[6]) if len(sys.argv) > 6 else 2.5
if dtype == "float64":
    jax.config.update("jax_enable_x64", True)
mods = {nm: importlib.import_module(nm) for nm in names}
def make(st):
    arm = st.anthropomorphic_arm()
    import numpy as np
    plant = st.ManipulatorPlant(arm) if law == "plain" else st.ManipulatorPlant(arm, tau_max=np.full(4, lim))
    task = st.arm_paper_task(arm)
    ctrl = (st.arm_super_twisting(arm, k1=63.0, k2=1980.0, slope=2.9) if law == "plain" else
            st.arm_conditioned_st(arm, k1=63.0, k2=1980.0, slope=2.9, tau_max=np.full(4, lim)))
    fam = lambda k: st.random_cosine_disturbance(k, 4)
    return lambda: st.monte_carlo(plant, ctrl, task, fam, 2048, jax.random.PRNGKey(0), horizon=H, dt=1e-3,
                                  progress=False, backend="fast", chunk_size=1024)
runs = {nm: make(m) for nm, m in mods.items()}
res = {nm: [] for nm in names}
iae = {}
for nm, f in runs.items():
    r = f(); iae[nm] = r.summary["metrics"]["iae_integral"]["mean"]
for rep in range(reps):
    for nm in (names if rep % 2 == 0 else names[::-1]):
        r = runs[nm]()
        res[nm].append(r.timings["run"])
out = {nm: dict(min=min(v), median=sorted(v)[len(v) // 2], runs=[round(x, 4) for x in v], iae=iae[nm]) for nm, v in res.items()}
print("ABINPROC", json.dumps(dict(dtype=dtype, law=law, limit=lim, n=2048, steps=round(H / 1e-3), load=os.getloadavg()[0], res=out)))
