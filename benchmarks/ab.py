"""A/B of the batch engines, interleaved in one process: two (or more) source trees, or two (or more) option variants
of this tree, on the arm paper's loop through the public ``stjax.monte_carlo``.

    # two revisions (each TREE a checkout holding stjax/, e.g. `git worktree add /tmp/ab_base REV`):
    python -m benchmarks.ab --trees /tmp/ab_base,/tmp/ab_head --engine fast --dtype float64 --bits --opcount \
        --json benchmarks/results/ab_....json
    # two variants of this tree's engine options:
    python -m benchmarks.ab --variant '{}' --variant '{"sincos": "lib"}' --engine fast
    # the GPU kernel (device machine):
    python -m benchmarks.ab --trees A,B --engine pallas --dtype float32 --n 1048576 --horizon 0.2 --chunk 0

Each tree is imported as its own package (``stjax`` copied to a temporary directory as ``stjax_ab0``, ``stjax_ab1``,
..., absolute ``stjax`` imports renamed), so every arm is compiled once and then timed alternately in the same process
(A B, then B A, ...), under the same machine state: on this shared 2-core CPU one process per tree was too noisy (the
same tree's best of three differed by 25 % between processes, docs/performance.md). Per arm: every timed call's
``timings["run"]`` (the chunks on the devices and their results back on the host, compile excluded), min and median;
per arm after the first: the ratio to arm 0 of each adjacent pair of calls (median, quartiles, min and max), of the
medians and of the minima, with the load average before and after every round. ``--bits``: each engine (general, fast
path, kernel; the kernel interpreted off a GPU) on a fixed batch (8 realisations, a start off the reference, 20
samples) compared leaf by leaf with arm 0 (bit-identical or the largest difference), and each arm's kernel and general
engine against its fast path (largest relative difference). ``--opcount``: the kernel's and
the fast path's arithmetic and transcendental operations per realisation-step from their jaxprs
(``benchmarks/opcount.py``). ``--hlo``: a digest of the timed engine's optimised program per arm (XLA's HLO text
without metadata; equal digests, the same program). Writes ``--json`` and prints one ``AB {json}`` line.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import warnings


def _import_tree(tree, name, tmp):
    """``tree/stjax`` as the package ``name`` (copied into ``tmp``, absolute ``stjax`` imports renamed)."""
    dst = os.path.join(tmp, name)
    shutil.copytree(os.path.join(tree, "stjax"), dst, ignore=shutil.ignore_patterns("__pycache__"))
    pattern = re.compile(r"^(\s*)(from|import) stjax\b", re.M)
    for root, _, files in os.walk(dst):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(root, f)
                with open(path) as fh:
                    src = fh.read()
                new = pattern.sub(lambda m: f"{m.group(1)}{m.group(2)} {name}", src)
                if new != src:
                    with open(path, "w") as fh:
                        fh.write(new)
    if tmp not in sys.path:
        sys.path.insert(0, tmp)
    return importlib.import_module(name)


def _revision(tree):
    """``git describe``-like identity of a tree: commit and whether its stjax/ differs from it."""
    try:
        rev = subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", tree, "status", "--porcelain", "--", "stjax"], capture_output=True,
                               text=True, check=True).stdout.strip()
        return rev + ("+uncommitted" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def _loop(st, law, limit, dtype):
    import jax.numpy as jnp
    import numpy as np

    arm = st.anthropomorphic_arm()
    plant = st.ManipulatorPlant(arm, tau_max=np.full(4, limit))
    task = st.arm_paper_task(arm)
    if law == "plain":
        ctrl = st.arm_super_twisting(arm)
    else:
        ctrl = st.arm_conditioned_st(arm, tau_max=np.full(4, limit))
    x_ref = jnp.asarray(st.montecarlo.default_initial_state(plant, task), dtype)
    return plant, ctrl, task, (lambda k: st.random_cosine_disturbance(k, 4)), x_ref


def _max_rel(leaves, ref):
    import numpy as np

    worst = 0.0
    for x, y in zip(leaves, ref):
        x, y = np.asarray(x, float), np.asarray(y, float)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            worst = max(worst, float(np.max(np.abs(x[ok] - y[ok]) / np.maximum(np.abs(y[ok]), 1e-30))))
    return worst


def _bits(st, loop, on_gpu, options, steps=20):
    """Each engine's results on a fixed batch (8 realisations, 20 samples, a start off the reference), with the arm's
    engine options (each engine takes its own)."""
    import jax
    import numpy as np

    plant, ctrl, task, family, x_ref = loop
    keys = jax.random.split(jax.random.PRNGKey(6), 8)
    dist = jax.vmap(family)(keys)
    x0 = jax.vmap(lambda k: st.sample_initial_state(k, x_ref, q_std=0.02))(keys)
    kw = dict(x0=x0, in_axes=(None, None, 0, 0), horizon=steps * 1e-3, dt=1e-3)
    out = {}
    for be, extra in (("generic", {}), ("fast", {}), ("pallas", dict(interpret=not on_gpu, block=8))):
        sol = st.simulate_batch(plant, ctrl, task, dist, backend=be, **kw, **{**options, **extra})
        out[be] = [np.asarray(a) for a in jax.tree_util.tree_leaves(
            (sol.metrics, sol.status, sol.fail_time, sol.final_state, sol.final_cstate))]
    return out


def _hlo(st, loop, engine, options, on_gpu, steps=20):
    """The engine's optimised program on the fixed batch of :func:`_bits` (XLA's HLO text without its debug
    information, which names source files, functions and lines): its SHA-256 and length. Equal digests: the same
    compiled program."""
    import hashlib

    import jax

    plant, ctrl, task, family, x_ref = loop
    keys = jax.random.split(jax.random.PRNGKey(6), 8)
    extra = dict(interpret=not on_gpu, block=8) if engine == "pallas" else {}

    def run(keys):
        dist = jax.vmap(family)(keys)
        x0 = jax.vmap(lambda k: st.sample_initial_state(k, x_ref, q_std=0.02))(keys)
        return st.simulate_batch(plant, ctrl, task, dist, x0=x0, in_axes=(None, None, 0, 0), backend=engine,
                                 horizon=steps * 1e-3, dt=1e-3, **{**options, **extra}).final_state

    text = jax.jit(run).lower(keys).compile().as_text()
    # Debug information only: each instruction's metadata and stack frame, and the tables of source files, functions,
    # locations and frames (numbered lines) before the first computation.
    text = re.sub(r", metadata=\{[^}]*\}|, stack_frame_id=\d+", "", text)
    text = "\n".join(line for line in text.splitlines() if not re.match(r"\d+ ", line))
    ops = {op: len(re.findall(rf"= \S+ {op}\(", text)) for op in _HLO_OPS}
    return dict(sha256=hashlib.sha256(text.encode()).hexdigest(), chars=len(text), instructions=ops)


# The instructions --hlo counts in the optimised program (fusion calls, element-wise and data-movement operations).
_HLO_OPS = ("fusion", "multiply", "add", "subtract", "divide", "sqrt", "rsqrt", "compare", "select", "copy",
            "dynamic-slice", "dynamic-update-slice", "conditional")


def _opcount(st, loop):
    from . import opcount

    plant, ctrl, task, family, _ = loop
    sim = dict(dt=1e-3)
    out = {}
    for engine, options, kernel_only in (("pallas", st.KernelOptions(interpret=True, block=8), True),
                                         ("fast", st.FastOptions(), False)):
        out[engine] = opcount.batch_arith_per_step(st, plant, ctrl, task, engine, sim, options, 8, kernel_only,
                                                   family=family, both=True)
    return out


def _spread(xs):
    import numpy as np

    q25, med, q75 = (float(v) for v in np.percentile(xs, [25, 50, 75]))
    return dict(median=med, q25=q25, q75=q75, min=float(min(xs)), max=float(max(xs)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trees", help="comma-separated checkouts holding stjax/ (arm 0 first)")
    ap.add_argument("--variant", action="append", help="JSON engine options of this tree (repeat; arm 0 first)")
    ap.add_argument("--options", default="{}", help="JSON options common to every arm")
    ap.add_argument("--engine", default="fast", choices=("fast", "pallas", "generic"))
    ap.add_argument("--dtype", default="float64", choices=("float64", "float32"))
    ap.add_argument("--law", default="plain", choices=("plain", "conditioned"))
    ap.add_argument("--limit", type=float, default=2.5, help="actuator limit [N m] of the plant (and the law)")
    ap.add_argument("--n", type=int, default=2048, help="realisations per timed call")
    ap.add_argument("--horizon", type=float, default=0.5, help="seconds (RK4 steps of 1 ms)")
    ap.add_argument("--chunk", type=int, default=1024, help="chunk_size of monte_carlo (0: its own choice)")
    ap.add_argument("--devices", type=int, default=2, help="forced XLA host devices on a CPU (one per core)")
    ap.add_argument("--reps", type=int, default=8, help="timed calls per arm (0: none)")
    ap.add_argument("--bits", action="store_true", help="bit-identity of every engine against arm 0")
    ap.add_argument("--opcount", action="store_true", help="operations per realisation-step of kernel and fast path")
    ap.add_argument("--hlo", action="store_true", help="digest of the engine's optimised program per arm")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    if bool(a.trees) == bool(a.variant):
        ap.error("give either --trees or --variant")
    if a.engine != "pallas":
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --xla_force_host_platform_device_count={a.devices}").strip()
    import jax

    jax.config.update("jax_enable_x64", a.dtype == "float64")
    import numpy as np

    from .machine import cpu_info, device_info, load

    tmp = tempfile.mkdtemp(prefix="stjax_ab_")
    common = json.loads(a.options)
    if a.trees:
        trees = a.trees.split(",")
        arms = [dict(label=os.path.basename(os.path.abspath(t)), tree=os.path.abspath(t), revision=_revision(t),
                     module=_import_tree(t, f"stjax_ab{i}", tmp), options=common) for i, t in enumerate(trees)]
    else:
        import stjax

        here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        arms = [dict(label=v, tree=here, revision=_revision(here), module=stjax, options={**common, **json.loads(v)})
                for v in a.variant]
    on_gpu = jax.devices()[0].platform == "gpu"
    record = dict(command="python -m benchmarks.ab " + " ".join(sys.argv[1:] if argv is None else argv),
                  engine=a.engine, dtype=a.dtype, law=a.law, limit=a.limit, n=a.n, steps=round(a.horizon / 1e-3),
                  chunk=a.chunk, reps=a.reps, machine=dict(cpu_info(), **device_info()), load_start=load(),
                  started=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                  arms=[{k: arm[k] for k in ("label", "tree", "revision", "options")} for arm in arms])
    calls = []
    for arm in arms:
        st = arm["module"]
        loop = _loop(st, a.law, a.limit, a.dtype)
        arm["loop"] = loop
        plant, ctrl, task, family, _ = loop
        extra = dict(chunk_size=a.chunk) if a.chunk else {}

        def call(st=st, plant=plant, ctrl=ctrl, task=task, family=family, options=arm["options"], extra=extra):
            return st.monte_carlo(plant, ctrl, task, family, a.n, jax.random.PRNGKey(0), horizon=a.horizon, dt=1e-3,
                                  progress=False, backend=a.engine, **extra, **options)

        calls.append(call)
        if not a.reps:  # no timing: only --bits / --opcount / --hlo
            continue
        t0 = time.perf_counter()
        r = call()  # compiles
        arm["first_s"] = time.perf_counter() - t0
        arm["iae_mean"] = np.asarray(r.summary["metrics"]["iae_integral"]["mean"]).tolist()
        print(f"arm {arm['label']}: first call {arm['first_s']:.1f} s, mean IAE {arm['iae_mean']}", flush=True)
    times = [[] for _ in arms]
    loads = []
    for rep in range(a.reps):
        order = list(range(len(arms))) if rep % 2 == 0 else list(range(len(arms)))[::-1]
        before = load()
        for i in order:
            times[i].append(calls[i]().timings["run"])
        loads.append(dict(before=before, after=load()))
        print(f"round {rep}: load {before[0]:.2f} " + " ".join(f"{arms[i]['label']} {times[i][-1]:.3f} s"
                                                             for i in range(len(arms))), flush=True)
    record["loads"] = loads
    record["results"] = []
    for i, arm in enumerate(arms if a.reps else []):
        res = dict(label=arm["label"], first_call_s=arm["first_s"], run_s=times[i], min_s=min(times[i]),
                   median_s=_spread(times[i])["median"], iae_mean=arm["iae_mean"],
                   iae_mean_equal_to_arm0=arm["iae_mean"] == arms[0]["iae_mean"],
                   realisation_steps_per_s_best=a.n * round(a.horizon / 1e-3) / min(times[i]))
        if i:
            res["ratio_to_arm0"] = dict(pairs=_spread([t / t0 for t, t0 in zip(times[i], times[0])]),
                                        of_medians=res["median_s"] / _spread(times[0])["median"],
                                        of_minima=res["min_s"] / min(times[0]))
        record["results"].append(res)
    if a.bits:
        outs = [_bits(arm["module"], arm["loop"], on_gpu, arm["options"]) for arm in arms]
        ref = outs[0]
        record["bits"] = {}
        # Each tree's kernel (compiled on a GPU) and general engine against its fast path: the largest relative
        # difference in the final state and the metrics (finite entries).
        record["engines_vs_fast"] = {arm["label"]: {be: _max_rel(out[be], out["fast"]) for be in ("generic", "pallas")}
                                     for arm, out in zip(arms, outs)}
        for arm, out in zip(arms[1:], outs[1:]):
            for be, leaves in out.items():
                same = len(leaves) == len(ref[be]) and all(
                    np.array_equal(x, y, equal_nan=True) for x, y in zip(leaves, ref[be]))
                with warnings.catch_warnings():  # all-NaN metrics (an empty after-transient window) compare equal
                    warnings.simplefilter("ignore", RuntimeWarning)
                    diff = max((float(np.nanmax(np.abs(np.asarray(x, float) - np.asarray(y, float)), initial=0.0))
                                for x, y in zip(leaves, ref[be])), default=0.0)
                record["bits"][f"{arm['label']}/{be}"] = dict(bit_identical=bool(same), max_abs_difference=diff)
    if a.opcount:
        record["ops_per_realisation_step"] = {arm["label"]: _opcount(arm["module"], arm["loop"])
                                              for arm in arms}
    if a.hlo:
        record["hlo"] = {arm["label"]: _hlo(arm["module"], arm["loop"], a.engine, arm["options"], on_gpu)
                         for arm in arms}
        for arm in arms[1:]:
            record["hlo"][arm["label"]]["same_as_arm0"] = (record["hlo"][arm["label"]]["sha256"]
                                                          == record["hlo"][arms[0]["label"]]["sha256"])
    record["load_end"] = load()
    shutil.rmtree(tmp, ignore_errors=True)
    print("AB", json.dumps(record), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(record, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
