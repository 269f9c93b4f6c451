"""What the batch engines learn on the host from concrete values before tracing: the arms' exact zeros and ones
(folded into the expressions), whether the plant's arm is the controller's model; and the batch-minor layout
helpers (batch axis last, one dtype, a joint's value of a scalar-or-per-joint gain)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import concrete
from ..plants.base import rigid_arm
from ._options import law_axes

__all__ = ["fold_spec", "same_arm", "concretely_equal"]

# Structural constants of the plant's parameters. An arm's DH table, centres of mass and inertia tensors hold many
# exact zeros and ones (the paper's arm: 3 of 4 link twists, 8 of 12 centre-of-mass coordinates, every
# off-diagonal inertia); when their values are known before tracing, they enter the expressions as Python floats
# and the scalar algebra of ``_scalar`` folds them away (exact for finite values), which removes a large part of the
# rigid-body arithmetic. A fold specification is static (hashable) and keys compilation: a sweep over parameter
# values that keeps the same zeros and ones reuses the compiled function.

ARM_FIELDS = ("d", "a", "alpha", "theta_offset", "mass", "com", "inertia", "friction", "gravity")
_FOLD_FIELDS = ("d", "a", "theta_offset", "mass", "com", "inertia", "friction", "gravity")


def _arm_fold(arm, batched):
    """The fold specification of one arm: ``((field, ((flat_index, value), ...)), ...) + (("alpha_cs", ((link, cos,
    sin), ...)),)``, the entries that are exactly 0 or 1 (for every realisation, if ``batched``: leading batch
    axis) and the link twists whose cosine and sine are exact (alpha = 0 or +-pi/2 in the parameter's precision:
    (1, 0), (0, +-1); the library's cos(fl(pi/2)) = 6e-17 is taken as the exact 0 it stands for). ``None`` if the
    values are not concrete (traced)."""
    out = []
    for k in _FOLD_FIELDS + ("alpha",):
        v = concrete(getattr(arm, k))
        if v is None or not np.issubdtype(v.dtype, np.floating):
            return None
        if batched:
            same = np.all(v == v[:1], axis=0)
            v = v[0]
        else:
            same = np.ones(v.shape, bool)
        flat, same = v.reshape(-1), same.reshape(-1)
        if k == "alpha":
            quarter = np.asarray(np.pi / 2, v.dtype)
            cs = []
            for j, a in enumerate(flat):
                if not same[j]:
                    continue
                if a == 0:
                    cs.append((j, 1.0, 0.0))
                elif a == quarter or a == -quarter:
                    cs.append((j, 0.0, 1.0 if a > 0 else -1.0))
            out.append(("alpha_cs", tuple(cs)))
        else:
            out.append((k, tuple((j, float(x)) for j, x in enumerate(flat) if same[j] and x in (0.0, 1.0))))
    return tuple(out)


def nominal_arm(controller):
    """The controller's model of the arm, from the law it states (:func:`stjax.control.arm.arm_law`)."""
    from ..control.arm import arm_law

    law, why = arm_law(controller)
    if law is None:
        raise ValueError(f"stjax.engines: {why}.")
    return law.nominal


def plant_arm(plant):
    """The plant's true arm, from the rigid-arm form it states (:func:`stjax.plants.base.rigid_arm`)."""
    form, why = rigid_arm(plant)
    if form is None:
        raise ValueError(f"stjax.engines: {why}.")
    return form.arm


def fold_spec(plant, controller, in_axes=(None, None, 0, None)):
    """The static fold specification ``(plant's arm, controller's nominal arm)`` for concrete parameters (either
    part ``None`` where its values are traced or ``plant`` is None). :func:`stjax.monte_carlo` computes it on the
    host and passes it to the batch engines as ``fold=``."""
    p = None if plant is None else _arm_fold(plant_arm(plant), in_axes[0] == 0)
    c = _arm_fold(nominal_arm(controller), law_axes(controller, in_axes[1]).nominal)
    return (p, c)


class _ArmView:
    """An arm whose fields are object arrays of scalars (Python floats for folded constants, else the entry's array
    or in-kernel value), and ``alpha_cs``: each link twist's (cos, sin). What the scalar routines here index."""

    def __init__(self, fields, alpha_cs):
        for k in ARM_FIELDS:
            setattr(self, k, fields[k])
        self.alpha_cs = alpha_cs


def _object_array(shape, element):
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(*shape):
        out[idx] = element(idx)
    return out


def _arm_view(fields, fold, cos_sin):
    """:class:`_ArmView` of ``fields`` (name -> object array of scalars) with the constants of ``fold`` (one part of
    :func:`fold_spec`, or None) in place; ``cos_sin(i)`` gives a link twist's (cos, sin) where not folded."""
    fields = {k: v.copy() for k, v in fields.items()}
    cs_fixed = {}
    for name, entries in fold or ():
        if name == "alpha_cs":
            cs_fixed = {j: (c, s) for j, c, s in entries}
            continue
        flat = fields[name].reshape(-1)
        for j, val in entries:
            flat[j] = val
        fields[name] = flat.reshape(fields[name].shape)
    n = fields["alpha"].shape[0]
    return _ArmView(fields, [cs_fixed[i] if i in cs_fixed else cos_sin(i) for i in range(n)])


def _fold_arm(arm, fold, batched):
    """:func:`_arm_view` of a batch-minor arm (``batched``: trailing batch axis on every field)."""
    fields = {}
    for k in ARM_FIELDS:
        a = jnp.asarray(getattr(arm, k))
        base = a.shape[:-1] if batched else a.shape
        fields[k] = _object_array(base, lambda idx, a=a: a[idx])
    return _arm_view(fields, fold, lambda i: (jnp.cos(fields["alpha"][i]), jnp.sin(fields["alpha"][i])))



def concretely_equal(arm_a, arm_b, fields=ARM_FIELDS):
    """``True``/``False``: the two arms' ``fields`` are concretely equal / are not (the first field that decides);
    ``None``: a field met before any difference is not concrete (traced)."""
    for k in fields:
        a, b = concrete(getattr(arm_a, k)), concrete(getattr(arm_b, k))
        if a is None or b is None:
            return None
        if a.shape != b.shape or not np.array_equal(a, b):
            return False
    return True


def same_arm(plant, controller, in_axes=(None, None, 0, None)):
    """``True``/``False``: the plant's arm and the controller's nominal model are concretely equal in every
    parameter (and neither is batched) / are not; ``None``: not concrete (traced)."""
    if in_axes[0] is not None or law_axes(controller, in_axes[1]).nominal:
        return False
    return concretely_equal(plant_arm(plant), nominal_arm(controller))



def _to_minor(tree, batched):
    """Batch axis from first to last for every array leaf (if ``batched``), and cast floats to one dtype later."""
    if not batched:
        return tree
    return jax.tree_util.tree_map(lambda a: jnp.moveaxis(jnp.asarray(a), 0, -1) if eqx.is_array_like(a) else a, tree)


def _cast(tree, dtype):
    def f(a):
        if eqx.is_array_like(a) and jnp.issubdtype(jnp.result_type(a), jnp.floating):
            return jnp.asarray(a, dtype)
        return a

    return jax.tree_util.tree_map(f, tree)


def _per_joint(p, i, batched):
    """Joint ``i``'s value of a gain that is a scalar or per joint, with or without a trailing batch axis."""
    p = jnp.asarray(p)
    base_ndim = p.ndim - (1 if batched else 0)
    return p if base_ndim == 0 else p[i]


