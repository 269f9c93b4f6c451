"""The batch engines behind one interface.

Each engine module (``generic``: ``vmap`` of :func:`stjax.simulate`; ``cpu_fast``: the batch-minor XLA fast path;
``gpu_kernel``: the whole-loop Pallas kernel) has ``NAME``, ``OPTIONS`` (its frozen options class),
``supported(problem) -> (bool, reason)`` and ``run(problem, options) -> Solution``. A :class:`Problem` is built by
:func:`make_problem`; :func:`select_engine` picks one; :func:`stjax.simulate_batch` and :func:`stjax.monte_carlo`
go through nothing else.
"""

from __future__ import annotations

import dataclasses

from .._precision import warn_if_below_resolution
from . import cpu_fast, generic, gpu_kernel
from ._fold import fold_spec as fold_spec
from ._fold import same_arm as same_arm
from ._options import Exponent as Exponent
from ._options import FastOptions as FastOptions
from ._options import GenericOptions as GenericOptions
from ._options import KernelOptions as KernelOptions
from ._options import Problem as Problem
from ._options import exponent_form as exponent_form
from ._options import make_problem as make_problem
from ._scalar import poly_sincos as poly_sincos

ENGINES = {m.NAME: m for m in (cpu_fast, gpu_kernel, generic)}
BACKENDS = ("auto",) + tuple(ENGINES)

__all__ = ["ENGINES", "BACKENDS", "Problem", "make_problem", "select_engine", "options_for", "simulate_batch",
           "FastOptions", "KernelOptions", "GenericOptions", "Exponent", "exponent_form", "fold_spec",
           "poly_sincos", "chunk_options"]


def select_engine(problem: Problem, backend: str = "auto", *, prefer_kernel: bool = False) -> str:
    """The engine's name for ``backend``: ``"auto"`` picks the kernel only if ``prefer_kernel`` (on a GPU) and it
    applies, else the fast path where it applies, else ``"generic"``; a named engine that does not apply is a
    ``ValueError`` saying why."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}.")
    if backend != "auto":
        ok, why = ENGINES[backend].supported(problem)
        if not ok:
            raise ValueError(f"backend={backend!r} is not available for this configuration: {why}. "
                             "Use backend='auto'.")
        return backend
    order = (["pallas"] if prefer_kernel else []) + ["fast"]
    for name in order:
        if ENGINES[name].supported(problem)[0]:
            return name
    return "generic"


def chunk_options(engine, plant, controller, plant_fn, opts):
    """The engine's options object for a compiled Monte Carlo chunk function, from keyword options ``opts``
    (:func:`options_for`) and what the engine must learn of the concrete values before the chunk function traces
    them (its module's ``chunk_options``, where it has one: the fold specification, the exponent's form, ...)."""
    o = options_for(engine, controller, **opts)
    prepare = getattr(ENGINES[engine], "chunk_options", None)
    return o if prepare is None else prepare(o, plant, controller, plant_fn, opts)


def options_for(engine: str, controller=None, **kwargs):
    """The engine's options object from keyword options: its own fields (others' are ignored, so one set of
    keywords serves every engine), and the exponent's form also from ``classic`` (True: -1/2; False: pow; None:
    from ``lam``) and ``runtime_classic`` (a run-time branch where ``lam`` is traced)."""
    cls = ENGINES[engine].OPTIONS
    names = {f.name for f in dataclasses.fields(cls)}
    fields = {k: v for k, v in kwargs.items() if k in names}
    if "exponent" in names and "exponent" not in fields and ("classic" in kwargs or "runtime_classic" in kwargs):
        classic, rt = kwargs.get("classic"), kwargs.get("runtime_classic", True)
        if classic is not None or not rt:
            fields["exponent"] = exponent_form(controller, classic, rt)
    return cls(**fields)


ENGINE_KEYWORDS = frozenset({f.name for m in ENGINES.values() for f in dataclasses.fields(m.OPTIONS)}
                            | {"classic", "runtime_classic"})
_GENERIC_ONLY = ("controller_mode", "noise_std", "record_every", "key", "throw", "check")


def simulate_batch(plant, controller, task, disturbance=None, *, x0=None, in_axes=(None, None, 0, None),
                   batch_size=None, backend="auto", options=None, **kwargs):
    """A batch of closed loops: ``jax.vmap(stjax.simulate, in_axes)`` (``backend="generic"``), or for the arm's
    super-twisting loop one of two faster engines computing the same loop (agreeing to rounding): the batch-minor
    CPU fast path (``"fast"``) or the whole-loop GPU kernel (``"pallas"``: forward mode only for derivatives;
    ``interpret=True`` runs it on any back end). ``"auto"``: the fast path where it applies, else the general engine.

    Args:
        plant, controller, task, disturbance, x0: as for :func:`stjax.simulate`; those whose entry of
            ``in_axes = (plant, controller, disturbance, x0)`` is 0 carry a leading batch axis; the controller's entry
            may also be a pytree of 0 and None shaped like it (as :func:`jax.vmap` takes: a sweep of gains over one
            shared nominal model, which the fast path and the kernel then fold and share).
        options: an engine's options object (:class:`FastOptions`, :class:`KernelOptions`); or give its fields
            as keywords (each engine ignores the others' fields).
        kwargs: :func:`stjax.simulate`'s keyword options (``horizon`` and ``dt`` required), and engine options.

    Returns:
        A :class:`stjax.Solution` with a leading batch axis on every field.
    """
    sim = {k: v for k, v in kwargs.items() if k not in ENGINE_KEYWORDS}
    extra = {k: sim.pop(k) for k in _GENERIC_ONLY if k in sim}
    problem = make_problem(plant, controller, task, disturbance, x0=x0, in_axes=in_axes, batch_size=batch_size,
                           noise_std=extra.get("noise_std"), key=extra.get("key"), check=extra.get("check", True),
                           controller_mode=extra.get("controller_mode", "sampled"),
                           record_every=extra.get("record_every", 0), **sim)
    engine = select_engine(problem, backend)
    if options is None or not isinstance(options, ENGINES[engine].OPTIONS):
        options = options_for(engine, controller, **kwargs)
    return warn_if_below_resolution(ENGINES[engine].run(problem, options))  # float32 near its resolution
