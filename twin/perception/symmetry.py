"""Symmetries of a part model: the exact group (found on its samples) and near-symmetries.

The exact group decides which poses count as the same (metrics, hypothesis dedup); the
near-symmetries are turns that *almost* map the part onto itself, which the estimator tries
as alternative starts so the visibility score can choose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from twin.perception.icp import HasLookup, icp_batch
from twin.perception.linalg import rot_about


@dataclass(frozen=True)
class Symmetry:
    """Rotations about ``centre`` (model frame) that map the part onto itself.

    ``axis``: a continuous symmetry axis (any rotation about it), or None. ``discrete``: the
    other proper symmetries as 3×3 rotations, identity first.
    """

    centre: np.ndarray
    axis: np.ndarray | None
    discrete: np.ndarray  # (K, 3, 3)

    def group(self, steps: int = 36) -> np.ndarray:
        """(G, 4, 4) transforms of the group (the continuous part sampled at ``steps``)."""
        rots = list(self.discrete)
        if self.axis is not None:
            about = [rot_about(self.axis, 2 * np.pi * k / steps) for k in range(steps)]
            rots = [a @ d for a in about for d in self.discrete]
        out = np.tile(np.eye(4), (len(rots), 1, 1))
        for i, r in enumerate(rots):
            out[i, :3, :3] = r
            out[i, :3, 3] = self.centre - r @ self.centre
        return out

    def describe(self) -> str:
        parts = []
        if self.axis is not None:
            parts.append(f"continuous about {np.round(self.axis, 3).tolist()}")
        if len(self.discrete) > 1:
            parts.append(f"{len(self.discrete) - 1} discrete")
        return ", ".join(parts) or "none"


def find_symmetry(points: np.ndarray, spacing: float, tolerance: float = 0.0008) -> Symmetry:
    """Continuous and 180° symmetries about the principal axes, tested on the samples."""
    centre = points.mean(axis=0)
    tree = cKDTree(points)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    axes = list(vt)

    def maps_onto_itself(rot: np.ndarray) -> bool:
        moved = (points - centre) @ rot.T + centre
        dist, _ = tree.query(moved, k=1)
        return float(np.mean(dist)) < tolerance + 0.25 * spacing

    axis = None
    for a in axes:
        if all(maps_onto_itself(rot_about(a, ang)) for ang in (0.61, 1.57, 2.3)):
            axis = a / np.linalg.norm(a)
            k = int(np.argmax(np.abs(axis)))
            if abs(axis[k]) > np.cos(np.deg2rad(1.0)):  # snap to a frame axis (built-in parts)
                axis = np.eye(3)[k] * np.sign(axis[k])
            break
    discrete = [np.eye(3)]
    for a in axes:
        if axis is not None and abs(float(a @ axis)) > 0.99:
            continue  # a turn about the continuous axis is already in the group
        rot = rot_about(a, np.pi)
        if maps_onto_itself(rot):
            discrete.append(rot)
    return Symmetry(centre, axis, np.array(discrete))


def near_symmetries(
    model: HasLookup,
    points: np.ndarray,
    normals: np.ndarray,
    tree: cKDTree,
    symmetry: Symmetry,
    axes: np.ndarray,
    diameter: float,
) -> np.ndarray:
    """(K, 4, 4) transforms that *almost* map the part onto itself (not its symmetries).

    An L-bracket with legs of 40 and 46 mm, turned about the bisector of its L, occupies
    nearly the same space; ICP settles in either. Found as quarter and half turns about the
    principal ``axes`` and half turns about their diagonals, refined by ICP of the samples
    onto themselves; kept where the samples then lie within 10 % of the diameter on average
    (what ADD-S cannot tell apart).
    """
    centre = points.mean(axis=0)
    turns = [(axes[:, k], a) for k in range(3) for a in (0.5 * np.pi, np.pi, 1.5 * np.pi)]
    for i, j, sign in ((0, 1, 1), (0, 1, -1), (0, 2, 1), (0, 2, -1), (1, 2, 1), (1, 2, -1)):
        turns.append(((axes[:, i] + sign * axes[:, j]) / np.sqrt(2.0), np.pi))  # diagonals
    starts = []
    for axis, angle in turns:
        rot = rot_about(axis, angle)
        g = np.eye(4)
        g[:3, :3], g[:3, 3] = rot, centre - rot @ centre
        starts.append(g)
    refined = icp_batch(points, normals, model, np.array(starts), iterations=20)
    out: list[np.ndarray] = []
    for g in refined:
        moved = points @ g[:3, :3].T + g[:3, 3]
        if float(tree.query(moved, k=1)[0].mean()) > 0.1 * diameter:
            continue
        if is_symmetry(symmetry, g) or any(same_turn(symmetry, g, o) for o in out):
            continue
        out.append(g)
    return np.array(out).reshape(-1, 4, 4)


def same_turn(sym: Symmetry, a: np.ndarray, b: np.ndarray, tol_deg: float = 10.0) -> bool:
    """Do rotations ``a`` and ``b`` (4×4) agree up to the part's symmetry?"""
    for d in sym.discrete:
        ra, rb = a[:3, :3] @ d, b[:3, :3]
        if sym.axis is not None:
            cos = float((ra @ sym.axis) @ (rb @ sym.axis))
        else:
            cos = (float(np.trace(ra.T @ rb)) - 1.0) / 2.0
        if cos > np.cos(np.deg2rad(tol_deg)):
            return True
    return False


def is_symmetry(sym: Symmetry, g: np.ndarray) -> bool:
    return same_turn(sym, g, np.eye(4))
