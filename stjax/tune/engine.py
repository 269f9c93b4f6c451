"""The tuner's state, its batch schedule and its checkpoints (:func:`stjax.tune.tune` runs the loop).

The state is a plain pytree (raw parameters, optax state, iteration, rollouts used), saved with
:func:`save_checkpoint` / :func:`load_checkpoint`, so an interrupted run resumes bit for bit (the batch of
iteration ``i`` is drawn from ``fold_in(key, i // refresh)``; nothing depends on the wall clock).

Why the training batch is kept for ``refresh`` iterations (common random numbers across iterations, not only
across the perturbed designs of one iteration): with a fresh batch every iteration the change of the objective
from one batch to the next (measured: a 30-iteration run whose objective moved by the batch noise alone and whose
slopes moved by < 1.5) swamps the change that one step makes; on a fixed batch consecutive iterates are compared
on the same realisations, and refreshing every ``refresh`` iterations keeps the design from fitting one batch. The
derivative-free baselines use the same schedule of batches.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["TuneState", "batch_keys", "save_checkpoint", "load_checkpoint", "checkpoint_meta"]


class TuneState(NamedTuple):
    raw: jnp.ndarray
    opt_state: object
    iteration: int
    rollouts: int
    key: jnp.ndarray


def batch_keys(key, index, size):
    """The training realisations of batch ``index`` (iteration ``i`` uses batch ``i // refresh``)."""
    return jax.random.split(jax.random.fold_in(key, index), size)


def save_checkpoint(path, state: TuneState, history: list, extra: dict | None = None):
    """``path`` (``.npz``): the state, the history and ``extra`` in one file, replaced atomically (an interruption
    leaves the previous checkpoint or this one, never a mix); ``path.with_suffix(".json")`` repeats the history and
    ``extra`` for people to read (also replaced atomically)."""
    leaves, _ = jax.tree_util.tree_flatten(state.opt_state)
    path = Path(path)
    meta = json.dumps({"history": history, **(extra or {})}, indent=1)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, raw=np.asarray(state.raw), key=np.asarray(jax.random.key_data(state.key))
             if jnp.issubdtype(state.key.dtype, jax.dtypes.prng_key) else np.asarray(state.key),
             iteration=state.iteration, rollouts=state.rollouts, meta=np.asarray(meta),
             **{f"opt_{i}": np.asarray(x) for i, x in enumerate(leaves)})
    tmp.replace(path)
    tj = path.with_suffix(".tmp.json")
    tj.write_text(meta)
    tj.replace(path.with_suffix(".json"))


def checkpoint_meta(path) -> dict:
    """The history and ``extra`` stored in a checkpoint (``{}`` for a file that holds none)."""
    with np.load(path) as d:
        return json.loads(str(d["meta"])) if "meta" in d else {}


def load_checkpoint(path, template: TuneState):
    d = np.load(path)
    _, treedef = jax.tree_util.tree_flatten(template.opt_state)
    n = len(jax.tree_util.tree_leaves(template.opt_state))
    opt = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(d[f"opt_{i}"]) for i in range(n)])
    state = TuneState(jnp.asarray(d["raw"]), opt, int(d["iteration"]), int(d["rollouts"]), jnp.asarray(d["key"]))
    return state, checkpoint_meta(path)["history"]
