"""The twin's observation vector: its layout constants and how an episode fills them.

Why a module of its own: the 69-number layout is what policies, demos and old reports are
bound to (``twin.versions`` fingerprints the constants here), and every env version shares it.
Keeping its construction apart from the episode logic in :mod:`twin.env` lets the env read as
reset / step / reward, and keeps the layout, documented in ``BinPickingEnv``'s docstring, in
one place. The arithmetic is v1's own, kept bit for bit: v1's numbers must not change.
"""

from __future__ import annotations

import numpy as np

from twin.fill import Fill
from twin.grasping import PREGRASP_DISTANCE, GraspTarget
from twin.rotations import quat_to_mat

N_NEIGHBOURS = 4
APPROACH_AT = 32 + 7 * N_NEIGHBOURS  # where the approach block starts
OBS_SIZE = APPROACH_AT + 9
OBS_BOUND = 10.0  # every observation element is within ±10 by construction
ABSENT = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # an absent neighbour: 1 m away, size 0


def nearest_neighbours(
    fill: Fill, target: int, main_axes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (up to) ``N_NEIGHBOURS`` parts in the bin nearest the target, nearest first.

    Returns their slots, centres (n, 3) and main axes in the bin frame (n, 3, sign chosen so
    that z >= 0); ``main_axes`` holds each slot's axis in its part frame.
    """
    others = np.flatnonzero(fill.in_bin)
    others = others[others != target]
    dist = np.linalg.norm(fill.qpos[others, :3] - fill.qpos[target, :3], axis=1)
    slots = others[np.argsort(dist)[:N_NEIGHBOURS]]
    axes = np.array([quat_to_mat(fill.qpos[i, 3:]) @ main_axes[i] for i in slots])
    axes = axes.reshape(-1, 3)
    axes *= np.where(axes[:, 2:3] < 0, -1.0, 1.0)
    return slots, fill.qpos[slots, :3].copy(), axes


class Observation:
    """One env's observation buffer: the per-episode blocks set once, the rest per step."""

    def __init__(self, half_inner: tuple[float, float]) -> None:
        self.buffer = np.zeros(OBS_SIZE, dtype=np.float32)
        self._hx, self._hy = half_inner
        self._est_block: list[float] = [0.0] * 9
        self._n_pos = np.zeros((0, 3))
        self._n_block = self.buffer[32:32].reshape(0, 7)

    def start(
        self,
        est_pos: np.ndarray,
        est_rot: np.ndarray,
        n_pos: np.ndarray,
        n_axes: np.ndarray,
        n_radii: np.ndarray,
    ) -> None:
        """Set an episode's fixed blocks: the target estimate and the neighbours' shape."""
        self._est_block = (np.concatenate([est_pos, est_rot[:, 0], est_rot[:, 2]])).tolist()
        obs = self.buffer
        obs[:] = 0.0
        block = np.tile(ABSENT, N_NEIGHBOURS).reshape(N_NEIGHBOURS, 7)
        block[: len(n_pos), 6] = n_radii
        block[: len(n_pos), 3:6] = n_axes
        obs[32:APPROACH_AT] = block.ravel()
        self._n_pos = n_pos
        self._n_block = obs[32 : 32 + 7 * len(n_pos)].reshape(len(n_pos), 7)

    def write(
        self,
        p: list[float],
        q: list[float],
        tcp_axes,
        goal: GraspTarget,
        approach,
        elapsed: float,
    ) -> tuple[np.ndarray, float, float]:
        """The observation at TCP pose ``p``, ``q`` (axes ``tcp_axes``), a copy, and the goal
        grasp's (distance, angle) error as seen through the estimate (obs 24, 25)."""
        obs = self.buffer
        tx, _, tz = tcp_axes
        e, dist, r, angle = goal.guidance(p, q)
        hx, hy = self._hx, self._hy
        obs[:32] = [
            *p,
            *tx,
            *tz,
            *self._est_block,
            *e,
            *r,
            dist,
            angle,
            p[0] + hx,
            hx - p[0],
            p[1] + hy,
            hy - p[1],
            p[2],
            elapsed,
        ]
        if len(self._n_pos):
            self._n_block[:, 0:3] = self._n_pos - p
        a = approach
        along = e[0] * a[0] + e[1] * a[1] + e[2] * a[2]
        obs[APPROACH_AT:] = [
            e[0] - a[0] * PREGRASP_DISTANCE,
            e[1] - a[1] * PREGRASP_DISTANCE,
            e[2] - a[2] * PREGRASP_DISTANCE,
            e[0] - a[0] * along,
            e[1] - a[1] * along,
            e[2] - a[2] * along,
            *a,
        ]
        return obs.copy(), dist, angle
