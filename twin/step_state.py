"""An env's state within one episode: taken before a step, put back to undo the steps after it.

Why not a :class:`twin.snapshot.Snapshot`: a snapshot rebuilds the episode (grasp frames, the
v2 goal depth probes, neighbours), which is the right thing across episodes but needless work
inside one: during an episode the parts stay still and only the TCP, the step count, the
shaping potential and MuJoCo's gripper state change. :func:`capture` keeps exactly those;
:func:`restore` puts them back into the same episode, after which the env's observation and
every later step are the ones it had when the state was captured (tested to the bit in
``tests/twin/test_step_state.py``). Works for v1 and v2 (v2 adds no per-step state).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin.errors import TwinError
from twin.rotations import quat_axes

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class StepStateError(TwinError, ValueError):
    """A step state that does not belong to this env's episode."""


@dataclass(frozen=True)
class StepState:
    """What changes during an episode (see the module docstring)."""

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]  # wxyz
    step: int
    last_potential: float
    mj_state: np.ndarray


def capture(env) -> StepState:
    """The env's within-episode state now (cheap: a few hundred numbers)."""
    base = getattr(env, "unwrapped", env)
    state = np.empty(mujoco.mj_stateSize(base.model, _STATE))
    mujoco.mj_getState(base.model, base.data, state, _STATE)
    p, q = base._p, base._q
    return StepState(
        position=(float(p[0]), float(p[1]), float(p[2])),
        quaternion=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        step=int(base._t),
        last_potential=float(base._last_potential),
        mj_state=state,
    )


def restore(env, state: StepState) -> np.ndarray:
    """Put `state` back; returns the observation there.

    Only into the episode it was captured in: a reset's fill, target and estimate are not in a
    step state, so the caller keeps its states per episode (the studio's session drops them at
    every reset). StepStateError for a state of another model.
    """
    base = getattr(env, "unwrapped", env)
    if state.mj_state.shape != (mujoco.mj_stateSize(base.model, _STATE),):
        raise StepStateError("this state's MuJoCo state does not fit the env's model")
    base._p = list(state.position)
    base._q = list(state.quaternion)
    base._tcp_axes = quat_axes(base._q)
    base._t = state.step
    mujoco.mj_setState(base.model, base.data, state.mj_state, _STATE)
    mujoco.mj_kinematics(base.model, base.data)
    obs = base._observe()
    base._last_potential = state.last_potential
    return obs
