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
    """One env's observation: the per-episode blocks set once, the rest per step.

    The per-step vector is built as one list of Python floats and converted once (numpy's
    per-call cost on slices of a few numbers is most of a step's observation time); each value
    is the same double, rounded to float32 the same way, as a slice write of it would be.
    """

    def __init__(self, half_inner: tuple[float, float]) -> None:
        self._hx, self._hy = half_inner
        self._est_block: list[float] = [0.0] * 9
        self._n_pos: list[tuple[float, float, float]] = []
        self._n_rest: list[list[float]] = []  # per neighbour: main axis (3) and radius
        self._absent: list[float] = ABSENT.tolist() * N_NEIGHBOURS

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
        n = len(n_pos)
        self._n_pos = [tuple(row) for row in np.asarray(n_pos, float).tolist()]
        axes, radii = np.asarray(n_axes, float).tolist(), np.asarray(n_radii, float).tolist()
        self._n_rest = [[*axes[k], radii[k]] for k in range(n)]
        self._absent = ABSENT.tolist() * (N_NEIGHBOURS - n)

    def write(
        self,
        p: list[float],
        q: list[float],
        tcp_axes,
        goal: GraspTarget,
        approach,
        elapsed: float,
    ) -> tuple[np.ndarray, float, float]:
        """The observation at TCP pose ``p``, ``q`` (axes ``tcp_axes``), a new array, and the
        goal grasp's (distance, angle) error as seen through the estimate (obs 24, 25)."""
        tx, _, tz = tcp_axes
        e, dist, r, angle = goal.guidance(p, q)
        hx, hy = self._hx, self._hy
        p0, p1, p2 = p
        e0, e1, e2 = e
        a0, a1, a2 = approach
        along = e0 * a0 + e1 * a1 + e2 * a2
        values = [
            p0,
            p1,
            p2,
            *tx,
            *tz,
            *self._est_block,
            e0,
            e1,
            e2,
            *r,
            dist,
            angle,
            p0 + hx,
            hx - p0,
            p1 + hy,
            hy - p1,
            p2,
            elapsed,
        ]
        for (nx, ny, nz), rest in zip(self._n_pos, self._n_rest, strict=True):
            values += (nx - p0, ny - p1, nz - p2, *rest)
        values += self._absent
        values += (
            e0 - a0 * PREGRASP_DISTANCE,
            e1 - a1 * PREGRASP_DISTANCE,
            e2 - a2 * PREGRASP_DISTANCE,
            e0 - a0 * along,
            e1 - a1 * along,
            e2 - a2 * along,
            a0,
            a1,
            a2,
        )
        return np.array(values, dtype=np.float32), dist, angle
