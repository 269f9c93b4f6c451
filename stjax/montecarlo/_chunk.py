"""The compiled chunk function of a Monte Carlo run: its static part (the engine and its options, decided on the
host from the concrete values), realisation keys, the sharded program, the compile cache, the XLA options and the
memory estimate."""

from __future__ import annotations

import functools
import time
from typing import Any, Callable, NamedTuple

import equinox as eqx
import jax
import numpy as np

from .. import engines
from ..engines import make_problem
from ._devices import _index_dtype, _place_indices

# Per-device chunk sizes are multiples of this. XLA:CPU vectorises loops over the batch and finishes a remainder
# that is not a whole vector with other code, whose rounding can differ (fused multiply-adds): measured, a
# realisation's metrics moved by an ulp between chunk sizes 40 and 13. With whole vectors (<= 16 lanes: float32
# on AVX-512) a realisation's result does not depend on the chunk size.
ALIGN = 16
_TRACES = {"chunk": 0}
# Compiled chunk functions, keyed by the static spec, the sharding, the chunk size and the structure, shapes and
# dtypes of the traced arguments: new gains or plant parameters of the same shapes reuse the executable.
_COMPILED: dict = {}


class ChunkSpec(NamedTuple):
    """Everything static about a Monte Carlo run (hashable: it keys the compilation cache)."""

    disturbance_fn: Callable
    initial_state_fn: Callable | None
    plant_fn: Callable | None
    sim_options: tuple
    backend: str
    engine_options: Any
    x0_from_table: bool = False  # start on the reference from the engine's own table (no x0 given, no spread)


def engine_options(engine, plant, controller, plant_fn, opts):
    """The engine's options object for a chunk function, with what it must know of the concrete values before they
    are traced (:func:`stjax.engines.chunk_options`: the engines decide what that is)."""
    return engines.chunk_options(engine, plant, controller, plant_fn, opts)


def chunk_spec(engine, plant, controller, disturbance_fn, opts, *, initial_state_fn=None, plant_fn=None,
               x0_from_table=False):
    """The static part of :func:`stjax.monte_carlo`'s chunk function for ``engine``: the simulator's options and
    the engine's options object (:func:`engine_options`)."""
    sim = tuple(sorted((k, v) for k, v in opts.items() if k not in engines.ENGINE_KEYWORDS))
    return ChunkSpec(disturbance_fn, initial_state_fn, plant_fn, sim, engine,
                     engine_options(engine, plant, controller, plant_fn, opts), bool(x0_from_table))


def _simulate_indices(spec: ChunkSpec, plant, controller, task, key, x0, indices):
    """The realisations with global ``indices`` (on one device, or one device's shard under ``shard_map``)."""
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(indices)
    split = jax.vmap(lambda k: jax.random.split(k, 3))(keys)
    kd, kx, kp = split[:, 0], split[:, 1], split[:, 2]
    dist = jax.vmap(spec.disturbance_fn)(kd)
    if spec.initial_state_fn is not None:
        x0 = jax.vmap(lambda k: spec.initial_state_fn(k, x0))(kx)
    if spec.plant_fn is not None:
        plant = jax.vmap(lambda k: spec.plant_fn(k, plant))(kp)
    in_axes = (0 if spec.plant_fn is not None else None, None, 0, 0 if spec.initial_state_fn is not None else None)
    sim = dict(spec.sim_options)
    if spec.x0_from_table:
        x0 = None
    problem = make_problem(plant, controller, task, dist, x0=x0, in_axes=in_axes, batch_size=indices.shape[0],
                           noise_std=sim.pop("noise_std", None), key=sim.pop("key", None),
                           check=sim.pop("check", True), **{k: v for k, v in sim.items() if k != "throw"})
    sol = engines.ENGINES[spec.backend].run(problem, spec.engine_options)
    return sol.metrics, sol.status, sol.fail_time


def _chunk_impl(spec: ChunkSpec, plant, controller, task, key, x0, indices, mesh):
    _TRACES["chunk"] += 1  # runs at trace time only: counts compilations
    if mesh is None:
        return _simulate_indices(spec, plant, controller, task, key, x0, indices)
    # shard_map: every device runs the very program an unsharded call would run, on its slice of the batch (no
    # cross-device communication: realisations are independent). This keeps sharded results bit-identical to
    # unsharded ones; letting the SPMD partitioner rewrite the program changed fusion decisions and with them the
    # rounding (measured: 1e-13 differences in float64).
    P = jax.sharding.PartitionSpec
    f = jax.shard_map(lambda i: _simulate_indices(spec, plant, controller, task, key, x0, i), mesh=mesh,
                      in_specs=P("batch"), out_specs=P("batch"), check_vma=False)
    return f(indices)


_chunk_jit = eqx.filter_jit(_chunk_impl)


def trace_count() -> int:
    """How many times the chunk function has been traced (for tests of recompilation)."""
    return _TRACES["chunk"]


def _cache_key(spec, sharding, size, args):
    leaves, treedef = jax.tree_util.tree_flatten(args)
    sig = []
    for a in leaves:
        if eqx.is_array(a):
            sig.append(("array", tuple(a.shape), str(a.dtype), str(getattr(a, "weak_type", False))))
        elif isinstance(a, np.ndarray):
            sig.append(("np", a.shape, str(a.dtype)))
        else:
            sig.append(a)
    key = (spec, sharding, int(size), treedef, tuple(sig))
    try:
        hash(key)
    except TypeError:
        return None
    return key


class CompiledChunk(NamedTuple):
    """A compiled chunk function: ``run(indices)`` -> ``(metrics, status, fail_time)`` of those realisations
    (device arrays); ``memory_bytes``: XLA's estimate per device; ``compile_seconds``: 0 if it came from the cache."""

    executable: Any
    args: tuple
    mesh: Any
    sharding: Any
    memory_bytes: int | None
    compile_seconds: float

    def run(self, indices: np.ndarray):
        idx = _place_indices(np.asarray(indices, _index_dtype()), self.sharding)
        return self.executable(*self.args, idx, self.mesh)


def compile_chunk(spec: ChunkSpec, plant, controller, task, key, x0, size, mesh, compiler_options=()):
    """The chunk function for ``size`` realisations over ``mesh`` (cached: same spec, shapes and options reuse it)."""
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    xla_opts = tuple(sorted(dict(compiler_options).items()))
    args = (spec, plant, controller, task, key, x0)
    ck = _cache_key(spec, sharding, size, (plant, controller, task, key, x0))
    if ck is not None:
        ck = ck + (xla_opts,)
        if ck in _COMPILED:
            return _COMPILED[ck]._replace(args=args, compile_seconds=0.0)
    idx = _place_indices(np.arange(size, dtype=_index_dtype()), sharding)
    t0 = time.perf_counter()
    c = _chunk_jit.lower(*args, idx, mesh).compile(compiler_options=dict(xla_opts) or None)
    out = CompiledChunk(c, args, mesh, sharding, memory_bytes(c), time.perf_counter() - t0)
    if ck is not None:
        _COMPILED[ck] = out
    return out


def align(per_device: int) -> int:
    return max(ALIGN, -(-int(per_device) // ALIGN) * ALIGN)


def balanced(per_dev_max: int, n_per_dev: int) -> int:
    """The per-device chunk size for ``n_per_dev`` realisations per device in as few chunks as ``per_dev_max``
    allows, spread evenly so that the last chunk pads as little as possible (10^4 realisations in chunks of 8192
    computed 16 384; balanced, 2 x 5024)."""
    per_dev_max = align(per_dev_max)
    n_chunks = -(-n_per_dev // per_dev_max)
    return min(per_dev_max, align(-(-n_per_dev // n_chunks)))


def default_budget():
    stats = None
    try:
        stats = jax.local_devices()[0].memory_stats()
    except Exception:
        pass
    if stats and stats.get("bytes_limit"):
        return int(0.5 * stats["bytes_limit"])
    return 2 << 30  # 2 GiB on CPU


def memory_bytes(compiled) -> int | None:
    try:
        m = getattr(compiled, "compiled", compiled).memory_analysis()
        return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes)
    except Exception:
        return None


@functools.lru_cache(maxsize=None)
def _cpu_has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            return " avx512f" in f.read()
    except OSError:
        return False


def default_compiler_options(devices) -> dict:
    """512-bit vectors on an AVX-512 CPU (XLA:CPU prefers 256 by default); nothing elsewhere."""
    if devices and devices[0].platform == "cpu" and _cpu_has_avx512():
        return {"xla_cpu_prefer_vector_width": 512}
    return {}
