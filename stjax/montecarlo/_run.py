"""Monte Carlo over disturbance realisations (and initial-state spread and plant-parameter uncertainty), chunked to a
memory budget, sharded over every device, streamed to disk and resumable.
"""

from __future__ import annotations

import json
import os
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .. import engines
from .._precision import warn_if_below_resolution
from .._progress import Progress, progress_mode
from ..metrics import summarize
from ..simulate import Solution, default_initial_state
from . import _chunk as ck
from ._devices import _index_dtype, _to_host, batch_mesh
from ._result import MonteCarloResult, RunRecord
from ._store import MANIFEST_VERSION, _chunk_path, _fingerprint, _fn_name, _load_chunk, _save_chunk, _write_manifest

__all__ = ["monte_carlo"]


def monte_carlo(
    plant,
    controller,
    task,
    disturbance_fn: Callable,
    n: int,
    key,
    *,
    horizon: float,
    dt: float,
    initial_state_fn: Callable | None = None,
    plant_fn: Callable | None = None,
    x0=None,
    chunk_size: int | None = None,
    memory_budget: int | None = None,
    max_chunk_size: int | None = None,
    out_dir: str | os.PathLike | None = None,
    resume: bool = True,
    progress: bool | str = True,
    devices=None,
    backend: str = "auto",
    compiler_options: dict | None = None,
    quantiles=(0.05, 0.5, 0.95),
    cvar_alpha: float = 0.9,
    **options,
) -> MonteCarloResult:
    """Simulate ``n`` random realisations of one closed loop and summarise them.

    Args:
        plant, controller, task: as for :func:`stjax.simulate` (traced: new gains or plant parameters of the same
            shapes reuse the compiled function).
        disturbance_fn: ``key -> disturbance pytree`` (e.g. ``lambda k: stjax.random_cosine_disturbance(k, 4)``).
        n: number of realisations. key: a PRNG key; realisation i uses ``fold_in(key, i)``.
        horizon, dt: as for :func:`stjax.simulate`; further keyword ``options`` too (``Ts``, ``integrator``,
            ``transient_s``, ...), and ``remat``/``unroll`` for the fast path.
        initial_state_fn: optional ``(key, x0) -> x0`` (initial-state spread about the nominal ``x0``, e.g.
            ``lambda k, x: stjax.sample_initial_state(k, x, q_std=0.01)``); default: every realisation starts at
            ``x0``.
        x0: the nominal initial state (default: on the reference, moving with it, as :func:`stjax.simulate`;
            computed once, eagerly, so that every device count sees bit-identical inputs).
        plant_fn: optional ``(key, plant) -> plant`` (parameter uncertainty of the true plant against the
            controller's nominal model, e.g. ``lambda k, p: eqx.tree_at(lambda p: p.arm, p, perturb_arm(k, p.arm))``).
        chunk_size: realisations per compiled call, rounded up to a multiple of 16 per device (see ``ALIGN``);
            default: the largest size up to ``max_chunk_size`` whose compiled memory fits ``memory_budget``.
        memory_budget: bytes (default: half the accelerator's memory, or 2 GiB on CPU).
        max_chunk_size: cap for the automatic chunk size (default 4096 per device on CPU, 2**20 on GPU).
        out_dir: folder for per-chunk ``.npz`` files and ``manifest.json`` (``None``: keep in memory only).
        resume: load finished chunks from ``out_dir`` instead of recomputing them.
        progress: progress over chunks (:mod:`stjax._progress`): ``True`` (default) a tqdm bar if stderr is a
            terminal, else plain lines (start, every ~10 % of the chunks, end); ``"bar"``, ``"lines"``;
            ``False`` or ``"none"``: nothing.
        devices: devices to shard each chunk over (default: all, ``jax.devices()``); ``[jax.devices()[0]]`` for
            one.
        backend: ``"auto"``, ``"fast"``, ``"pallas"`` or ``"generic"`` (see :func:`simulate_batch`); ``"auto"``
            uses the whole-loop kernel (:mod:`stjax.engines.gpu_kernel`) on a GPU where it applies.
        compiler_options: XLA options for compiling the chunk function. Default (``None``): on a CPU with
            AVX-512, ``{"xla_cpu_prefer_vector_width": 512}`` (512-bit vector code for the fused loops; measured
            1.15-1.5x on the fast path, docs/performance.md), else none; ``{}`` for none. Nothing depends on them;
            they may move the last bit of results, so they are part of the run's fingerprint.
        quantiles, cvar_alpha: for the summary (:func:`stjax.summarize`).
    """
    t_start = time.perf_counter()
    progress = progress_mode(progress)  # refused here, before anything compiles
    n = int(n)
    if n < 1:
        raise ValueError(f"monte_carlo: `n` must be a positive number of realisations, got {n}.")
    opts = dict(horizon=horizon, dt=dt, **options)
    # No x0 and no spread: every realisation starts on the reference, taken by the engine from the reference table
    # its loop reads (sigma(t0) = 0 exactly); the x0 below is then only the nominal start in the fingerprint.
    x0_from_table = x0 is None and initial_state_fn is None
    if x0 is None:
        x0 = default_initial_state(plant, task, options.get("t0", 0.0))
    x0 = jnp.asarray(x0)
    # The engine: the whole-loop kernel on a GPU where it applies (it needs the disturbance's type: traced
    # abstractly, at no cost), else the fast path or the general engine.
    devices = jax.devices() if devices is None else list(devices)
    dist_shape = jax.eval_shape(disturbance_fn, jax.random.PRNGKey(0))
    in_axes = (0 if plant_fn is not None else None, None, 0, 0 if initial_state_fn is not None else None)
    sim = {k: v for k, v in opts.items() if k not in engines.ENGINE_KEYWORDS}
    gen = {k: sim.pop(k) for k in ("noise_std", "key", "check", "throw") if k in sim}
    probe = engines.make_problem(plant, controller, task, dist_shape, x0=x0, in_axes=in_axes,
                                 noise_std=gen.get("noise_std"), **sim)
    resolved = engines.select_engine(probe, backend, prefer_kernel=devices[0].platform == "gpu")
    spec = ck.chunk_spec(resolved, plant, controller, disturbance_fn, opts, initial_state_fn=initial_state_fn,
                         plant_fn=plant_fn, x0_from_table=x0_from_table)
    n_dev = len(devices)
    # Always a mesh, also of one device: then one device and several run the same per-device program.
    mesh = batch_mesh(devices)
    is_writer = jax.process_index() == 0

    # Resume: the manifest fixes the chunking.
    if compiler_options is None:
        compiler_options = ck.default_compiler_options(devices)
    xla_opts = tuple(sorted(compiler_options.items()))
    fingerprint = _fingerprint(spec, plant, controller, task, key, x0, n, xla_opts)
    manifest = None
    if out_dir is not None:
        out_dir = os.fspath(out_dir)
        os.makedirs(out_dir, exist_ok=True)
        mpath = os.path.join(out_dir, "manifest.json")
        if resume and os.path.exists(mpath):
            with open(mpath) as f:
                manifest = json.load(f)
            if manifest.get("fingerprint") != fingerprint:
                raise ValueError(
                    f"monte_carlo: {out_dir!r} holds results of a different configuration (its manifest's "
                    f"fingerprint differs: other plant, controller, task, key, n, options or functions). Use a "
                    f"new `out_dir`, or resume=False to overwrite it."
                )
            if chunk_size is not None and int(chunk_size) != manifest["chunk_size"]:
                raise ValueError(
                    f"monte_carlo: {out_dir!r} was written with chunk_size={manifest['chunk_size']}; resume with "
                    f"that chunk size (or leave it out), or use resume=False."
                )
            chunk_size = manifest["chunk_size"]

    n_per_dev = -(-n // n_dev)
    compile_s = 0.0

    def compiled_for(size):
        nonlocal compile_s
        c = ck.compile_chunk(spec, plant, controller, task, key, x0, size, mesh, xla_opts)
        compile_s += c.compile_seconds
        return c

    compiled = None
    if chunk_size is None:
        on_gpu = devices[0].platform != "cpu"
        cap = max_chunk_size or ((1 << 20) if on_gpu else 4096 * n_dev)
        budget = memory_budget or ck.default_budget()
        per_dev = ck.balanced(min(cap // n_dev, n_per_dev), n_per_dev)
        while True:
            compiled = compiled_for(per_dev * n_dev)
            mem = compiled.memory_bytes
            if mem is None or mem <= budget * n_dev or per_dev <= ck.ALIGN:
                break
            shrink = max(2, int(np.ceil(mem / (budget * n_dev))))
            per_dev = ck.balanced(max(ck.ALIGN, (per_dev // shrink) // ck.ALIGN * ck.ALIGN), n_per_dev)
        chunk_size = per_dev * n_dev
    else:
        chunk_size = ck.align(-(-int(chunk_size) // n_dev)) * n_dev
    n_chunks = -(-n // chunk_size)

    if out_dir is not None and is_writer and manifest is None:
        manifest = dict(version=MANIFEST_VERSION, fingerprint=fingerprint, n=n, chunk_size=chunk_size,
                        n_chunks=n_chunks, backend=resolved, options={k: repr(v) for k, v in opts.items()},
                        disturbance_fn=_fn_name(disturbance_fn), initial_state_fn=_fn_name(initial_state_fn),
                        plant_fn=_fn_name(plant_fn), completed=[])
        _write_manifest(out_dir, manifest)

    results: dict[int, tuple] = {}
    todo = []
    timings = dict(compile=0.0, run=0.0, save=0.0, load=0.0, summary=0.0)
    t0 = time.perf_counter()
    for c in range(n_chunks):
        path = None if out_dir is None else _chunk_path(out_dir, c)
        if resume and path is not None and os.path.exists(path):
            results[c] = _load_chunk(path)
        else:
            todo.append(c)
    timings["load"] = time.perf_counter() - t0

    bar = Progress(n_chunks, f"monte_carlo {n} x {chunk_size}/chunk ({resolved}, {n_dev} dev)", progress,
                   initial=n_chunks - len(todo), unit="chunk")
    for c in todo:
        start = c * chunk_size
        idx_np = np.arange(start, start + chunk_size, dtype=_index_dtype())
        if compiled is None:
            compiled = compiled_for(chunk_size)
        t0 = time.perf_counter()
        metrics, status, fail_time = _to_host(compiled.run(idx_np))
        t1 = time.perf_counter()
        timings["run"] += t1 - t0
        valid = min(chunk_size, n - start)
        chunk = (idx_np[:valid], {k: v[:valid] for k, v in metrics.items()}, status[:valid], fail_time[:valid])
        results[c] = chunk
        if out_dir is not None and is_writer:
            _save_chunk(_chunk_path(out_dir, c), chunk[0], chunk[1], chunk[2], chunk[3])
            manifest["completed"] = sorted(set(manifest.get("completed", [])) | {c})
            _write_manifest(out_dir, manifest)
        timings["save"] += time.perf_counter() - t1
        bar.update(1)
    bar.close()

    t0 = time.perf_counter()
    order = [results[c] for c in range(n_chunks)]
    if n_chunks == 1:
        _, metrics, status, fail_time = order[0]
    else:
        metrics = {k: np.concatenate([r[1][k] for r in order]) for k in order[0][1]}
        status = np.concatenate([r[2] for r in order])
        fail_time = np.concatenate([r[3] for r in order])
    summary = summarize(Solution(metrics, status, fail_time, None, None), quantiles=quantiles, cvar_alpha=cvar_alpha)
    timings["summary"] = time.perf_counter() - t0
    timings["compile"] = compile_s
    mem = None if compiled is None else compiled.memory_bytes
    record = RunRecord(n, chunk_size, n_chunks, tuple(todo), resolved, n_dev, out_dir, time.perf_counter() - t_start,
                       compile_s, mem, dict(xla_opts), timings)
    return warn_if_below_resolution(MonteCarloResult(metrics, status, fail_time, summary, record))
