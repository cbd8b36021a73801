"""An episode's Starting State (the env docstring's section of that name), drawn in one place.

Called by ``BinPickingEnv.reset`` in this order, so a seed gives the same episode as it always
has: the fill (:func:`draw_fill`), then :func:`draw_target`, :func:`draw_estimate_noise` and
:func:`draw_tcp_start`. ``START_BOX`` and ``START_DOWN`` are versioned defaults
(:mod:`twin.versions`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from twin.fill import Fill, FillPool, settle_fill
from twin.rotations import rot_about, small_random_rotation

START_BOX = ((-0.08, 0.08), (-0.06, 0.06), (0.20, 0.25))  # m: the TCP's start, bin frame
START_DOWN = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))  # approach axis down


def draw_fill(rng: np.random.Generator, pool: FillPool, fresh: bool = False, index=None) -> Fill:
    """A fill drawn uniformly from ``pool``, pool fill ``index`` (checked), or, with ``fresh``,
    a newly settled one."""
    if fresh:
        return settle_fill(pool.scene, int(rng.integers(2**31)))
    if index is None:
        index = int(rng.integers(pool.size))
    elif not (isinstance(index, int | np.integer) and 0 <= index < pool.size):
        raise ValueError(f"fill_index {index!r} is outside the pool of {pool.size}")
    return pool.get(int(index))


def target_candidates(fill: Fill, selection: str) -> np.ndarray:
    """Part slots a target is drawn among: the most accessible (``"accessible"``) or every
    graspable one (``"any"``); with no graspable part, every part in the bin."""
    if selection == "accessible" and fill.graspable.any():
        return np.flatnonzero(fill.clearance == fill.clearance.max())
    if fill.graspable.any():
        return np.flatnonzero(fill.graspable)
    return np.flatnonzero(fill.in_bin)


def draw_target(
    rng: np.random.Generator, fill: Fill, selection: str, n_parts: int, target=None
) -> int:
    """The target slot: ``target`` when given (checked: a part in the bin), else drawn."""
    candidates = target_candidates(fill, selection)
    if target is None:
        return int(rng.choice(candidates))
    if not (isinstance(target, int | np.integer) and 0 <= target < n_parts and fill.in_bin[target]):
        raise ValueError(
            f"target {target!r} is not a part slot in the bin "
            f"(in-bin slots: {np.flatnonzero(fill.in_bin).tolist()})"
        )
    return int(target)


def draw_estimate_noise(
    rng: np.random.Generator, position_sigma: float, angle_sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """The camera's error on the target pose: a position offset (m) and a small rotation."""
    return position_sigma * rng.normal(size=3), small_random_rotation(rng, angle_sigma)


def draw_tcp_start(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The TCP's start: uniform in ``START_BOX``, pointing down, at a uniform yaw (wxyz)."""
    (x0, x1), (y0, y1), (z0, z1) = START_BOX
    start = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(z0, z1)])
    yaw = rng.uniform(-math.pi, math.pi)
    rot = rot_about(np.array([0.0, 0.0, 1.0]), yaw) @ np.array(START_DOWN)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot).ravel())
    return start, quat
