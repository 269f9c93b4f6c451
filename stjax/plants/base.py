"""The plant interface used by the simulator, and the rigid-manipulator plant.

A plant is a pytree with a flat state ``x`` (a 1-D array; its layout is the plant's) and

* ``dynamics(x, tau, t, disturbance) -> x_dot`` — the true plant, with the disturbance applied;
* ``joint_positions(x)``, ``joint_velocities(x)`` — the link-side joint coordinates used by the metrics;
* ``initial_state(q0, qd0=None)`` — a state at rest or moving, consistent with the plant (e.g. springs at
  their static deflection);
* ``n_dof`` (static) and ``tau_max`` (actuator limit per joint, ``inf`` for none) [N m];
* optionally ``workspace_position(q) -> (3,)`` for workspace-error metrics;
* ``rigid_arm() -> RigidArm | None`` — what the batch engines ask of a plant (:class:`RigidArm`: the rigid arm and
  its actuator limit, whose dynamics they compute themselves), ``None`` (the default) for a plant they do not
  compute; then only the general engine runs it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._types import JointVector
from .manipulator import SerialManipulator, forward_dynamics, forward_kinematics

__all__ = ["Plant", "ManipulatorPlant", "DEFAULT_TAU_MAX", "RigidArm", "rigid_arm"]

# The manipulators' actuator limit per joint [N m] when none is given (an assumption: the arm paper names none).
DEFAULT_TAU_MAX = 2.5


class RigidArm(NamedTuple):
    """What the batch engines need of a plant: the plant is this rigid arm, ``M qdd + C qd + G + B qd + F(t, q, qd) =
    sat(tau)`` (arm paper eq. 11; :class:`ManipulatorPlant`'s dynamics), with state ``x = (q, qd)``, the workspace
    position the arm's tool origin, and the limit ``|tau_i| <= tau_max_i``.

    Attributes:
        arm: the true arm (:class:`~stjax.SerialManipulator`; a leading batch axis on every field where the plant is
            batched).
        tau_max: actuator limit [N m], scalar or ``(n_dof,)`` (same batch axis).
    """

    arm: Any
    tau_max: Any


def rigid_arm(plant) -> tuple[RigidArm | None, str]:
    """``(RigidArm, "")`` if ``plant`` states one (``plant.rigid_arm()``), else ``(None, reason)``."""
    own = getattr(plant, "rigid_arm", None)
    form = own() if callable(own) else None
    if form is None:
        return None, (f"plant is {type(plant).__name__}, which states no rigid-arm form the batch engines compute "
                      "(rigid_arm() is None)")
    return form, ""


class Plant(eqx.Module):
    """Base class for plants (see the module docstring)."""

    @property
    def n_dof(self) -> int:
        raise NotImplementedError

    def dynamics(self, x, tau, t, disturbance):
        raise NotImplementedError

    def joint_positions(self, x):
        return x[: self.n_dof]

    def joint_velocities(self, x):
        return x[self.n_dof : 2 * self.n_dof]

    def kinematic_split(self):
        """Static index arrays ``(positions, velocities)`` into the state, for semi-implicit Euler
        (default: the first half of the state is positions, the second half their velocities)."""
        n = self.n_dof
        return np.arange(n), np.arange(n, 2 * n)

    def initial_state(self, q0, qd0=None):
        q0 = jnp.asarray(q0)
        qd0 = jnp.zeros_like(q0) if qd0 is None else jnp.asarray(qd0, q0.dtype)
        return jnp.concatenate([q0, qd0])

    def rigid_arm(self) -> RigidArm | None:
        """The batch engines' form of this plant (:class:`RigidArm`), or ``None``: only the general engine runs it."""
        return None


class ManipulatorPlant(Plant):
    """A rigid serial manipulator ``M qdd + C qd + G + B qd + F(t, q, qd) = tau`` (arm paper eq. 11).

    State ``x = (q, qd)``, shape ``(2 n_dof,)``. The disturbance is a callable ``F(t, q, qd) -> (n_dof,)`` [N m]
    entering on the left-hand side, as in the arm paper.

    Attributes:
        arm: the true arm (may differ from the controller's nominal model).
        tau_max: actuator limit per joint, ``(n_dof,)`` [N m], or one scalar for every joint. ``None``
            gives :data:`DEFAULT_TAU_MAX` = 2.5 N m on each of the arm's ``n_dof`` joints, an assumption: the arm
            paper names no number (docs/assumptions.md).
    """

    arm: SerialManipulator
    tau_max: JointVector

    def __init__(self, arm: SerialManipulator, tau_max: JointVector | None = None):
        self.arm = arm
        n = arm.n_dof
        if tau_max is None:
            tau_max = np.full(n, DEFAULT_TAU_MAX)
        elif np.ndim(tau_max) != 0 and np.shape(tau_max) != (n,):
            raise ValueError(f"ManipulatorPlant: `tau_max` must be a scalar or have shape ({n},) (one limit per "
                             f"joint), got shape {np.shape(tau_max)}.")
        self.tau_max = tau_max

    @property
    def n_dof(self) -> int:
        return self.arm.n_dof

    def dynamics(self, x, tau, t, disturbance):
        n = self.n_dof
        q, qd = x[:n], x[n:]
        F = disturbance(t, q, qd)
        return jnp.concatenate([qd, forward_dynamics(self.arm, q, qd, tau - F)])

    def workspace_position(self, q):
        return forward_kinematics(self.arm, q)[:3, 3]

    def rigid_arm(self) -> RigidArm | None:
        """``RigidArm(arm, tau_max)``; ``None`` for a subclass that redefines what the form stands for (the
        dynamics, the workspace position or the state layout: it states its own form, or none)."""
        if any(getattr(type(self), m) is not getattr(ManipulatorPlant, m) for m in _RIGID_ARM_METHODS):
            return None
        return RigidArm(self.arm, self.tau_max)


# What RigidArm stands for in ManipulatorPlant (the batch engines compute these themselves).
_RIGID_ARM_METHODS = ("dynamics", "workspace_position", "initial_state", "joint_positions", "joint_velocities",
                      "kinematic_split")
