"""Reference controllers: two-line policies that use only the observation.

A learned policy that does not beat them has not earned its place (issue 14). Both read the
observation blocks documented in :class:`twin.env.BinPickingEnv` (v1 and v2 share the
layout): 18-20 the vector to the goal grasp point, 21-23 the rotation vector to the goal
orientation, 25 that angle, 31 the elapsed fraction t / max_steps, 60-62 the vector to the
pre-grasp point, 66-68 the approach axis. Actions are in the env's action space; pass the
env's ``max_translation`` / ``max_rotation`` if they are not the defaults.
"""

from __future__ import annotations

import numpy as np

GOAL, TURN, ANGLE, ELAPSED, PREGRASP = slice(18, 21), slice(21, 24), 25, 31, slice(60, 63)


def _step_towards(vec: np.ndarray, turn: np.ndarray, max_t: float, max_r: float) -> np.ndarray:
    """Full speed along ``vec`` and ``turn``, never past them (the env caps the length at 1)."""
    move = vec / max_t
    n = float(np.linalg.norm(move))
    if n > 1.0:
        move = move / n
    return np.concatenate([move, np.clip(turn / max_r, -1.0, 1.0)]).astype(np.float32)


class LungeController:
    """Straight at the goal: translate along obs[18:21] and turn along obs[21:24] at once."""

    def __init__(self, max_translation: float = 0.01, max_rotation: float = 0.1) -> None:
        self.max_t, self.max_r = max_translation, max_rotation

    def reset(self) -> None:
        """Nothing to forget (stateless); here for a uniform controller interface."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        return _step_towards(obs[GOAL], obs[TURN], self.max_t, self.max_r)


class LineUpController:
    """To the pre-grasp point first (turning on the way), then along the approach axis.

    Phase 1 steers at obs[60:63] until it is within ``tolerance`` and the orientation error
    obs[25] is below ``angle_tolerance``; phase 2 goes at the goal (obs[18:21]), which lies on
    the approach line through the pre-grasp point, so the descent runs along the approach
    axis. A new episode (obs[31] == 0) starts in phase 1 again.
    """

    def __init__(
        self,
        max_translation: float = 0.01,
        max_rotation: float = 0.1,
        tolerance: float = 0.004,
        angle_tolerance: float = 0.05,
    ) -> None:
        self.max_t, self.max_r = max_translation, max_rotation
        self.tolerance, self.angle_tolerance = tolerance, angle_tolerance
        self.lined_up = False

    def reset(self) -> None:
        self.lined_up = False

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs[ELAPSED] == 0.0:
            self.lined_up = False
        if not self.lined_up:
            pre = obs[PREGRASP]
            if np.linalg.norm(pre) < self.tolerance and obs[ANGLE] < self.angle_tolerance:
                self.lined_up = True
            else:
                return _step_towards(pre, obs[TURN], self.max_t, self.max_r)
        return _step_towards(obs[GOAL], obs[TURN], self.max_t, self.max_r)
