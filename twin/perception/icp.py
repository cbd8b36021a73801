"""Batched point-to-plane ICP of one instance onto a part model, from many starting poses.

Correspondences come from the model's nearest-sample voxel table (an index gather instead of
k-d tree queries), only between compatible normals (a partial view never locks onto the back
of the model), with Cauchy weights; one batched 6×6 solve per iteration for all hypotheses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from twin.perception.lookup import NearestLookup


class HasLookup(Protocol):
    """What ICP needs of a model: its nearest-sample table (a PartModel has one)."""

    @property
    def lookup(self) -> NearestLookup: ...


def _exp_batch(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for (H, 3) rotation vectors → (H, 3, 3)."""
    theta = np.linalg.norm(w, axis=1)
    k = np.zeros((len(w), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = theta < 1e-9
    safe = np.where(small, 1.0, theta)
    kn = k / safe[:, None, None]
    a = np.where(small, 1.0, np.sin(theta))[:, None, None]
    b = np.where(small, 0.0, 1.0 - np.cos(theta))[:, None, None]
    return np.eye(3) + a * kn + b * (kn @ kn)


def icp_batch(
    points: np.ndarray,
    normals: np.ndarray,
    model: HasLookup,
    poses: np.ndarray,
    *,
    iterations: int = 12,
    max_distance: tuple[float, float] = (0.015, 0.004),
    min_normal_cos: float = 0.5,
    return_inliers: bool = False,
    prune: tuple[int, float] | None = None,
    which: np.ndarray | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Point-to-plane ICP for H starting poses at once: (H, 4, 4) refined poses (model →
    camera).

    Every hypothesis runs the same schedule; one whose correspondences fall under 6 stops
    where it is. One table lookup and one batched 6×6 solve per iteration for all of them.
    With ``return_inliers``, also each one's share of points with a compatible match within
    the last distance. ``prune`` = (iteration, ratio): after that many iterations the
    hypotheses under ratio × the best share stop where they are, with a share of -1.

    ``model`` may be a list of models with ``which`` (H,) naming each hypothesis's model:
    hypotheses of several part types then share one pass (their tables stacked), so the
    per-call cost of the small array operations is paid once per segment, not per model.
    """
    poses = np.asarray(poses, float)
    h, n = len(poses), len(points)
    final = poses.copy()
    alive = np.arange(h)  # which hypotheses the arrays below hold
    rot, t = poses[:, :3, :3].copy(), poses[:, :3, 3].copy()
    table = stacked(model if isinstance(model, list | tuple) else [model])
    pick = np.zeros(h, np.int64) if which is None else np.asarray(which, np.int64)
    cols, inv = table.columns, 1.0 / table.cell
    lo, dims, base = table.origins[pick], table.shapes[pick], table.offsets[pick]
    both = np.concatenate([points, normals]).T  # (3, 2n): one product moves both
    active = np.ones(h, bool)
    inliers = np.zeros(h)
    for step, dmax in enumerate(np.geomspace(max_distance[0], max_distance[1], iterations)):
        if prune is not None and step == prune[0] and len(alive) > 1:
            keep = inliers >= prune[1] * inliers.max()
            gone = alive[~keep]
            final[gone, :3, :3], final[gone, :3, 3] = rot[~keep], t[~keep]
            sel = np.flatnonzero(keep)
            alive, rot, t, active, inliers = alive[sel], rot[sel], t[sel], active[sel], inliers[sel]
            lo, dims, base = lo[sel], dims[sel], base[sel]
        rt = np.transpose(rot, (0, 2, 1))
        moved = rt @ both  # (h, 3, 2n) in the model frame, coordinates as rows
        q = moved[:, :, :n] - rt @ t[:, :, None]
        qn = moved[:, :, n:]
        # nearest sample from the table; outside the grid clips to its border, whose samples
        # are farther than the grid margin (> any dmax), so the distance test rejects them
        i = np.minimum(np.maximum((q[:, 0] * inv - lo[:, :1]).astype(np.int64), 0), dims[:, :1])
        j = np.minimum(np.maximum((q[:, 1] * inv - lo[:, 1:2]).astype(np.int64), 0), dims[:, 1:2])
        k = np.minimum(np.maximum((q[:, 2] * inv - lo[:, 2:]).astype(np.int64), 0), dims[:, 2:])
        sy, sz = dims[:, 1:2] + 1, dims[:, 2:] + 1
        m = cols[:, table.index[base + (i * sy + j) * sz + k]]  # (6, h, n)
        dx, dy, dz = q[:, 0] - m[0], q[:, 1] - m[1], q[:, 2] - m[2]
        ok = (dx * dx + dy * dy + dz * dz <= dmax * dmax) & (
            m[3] * qn[:, 0] + m[4] * qn[:, 1] + m[5] * qn[:, 2] > min_normal_cos
        )
        count = ok.sum(axis=1)
        active &= count >= 6
        inliers = np.where(active, count / n, inliers)
        if not active.any():
            break
        r = dx * m[3] + dy * m[4] + dz * m[5]
        w = np.where(ok, 1.0 / (1.0 + (r * 500.0) ** 2), 0.0)  # Cauchy weights, scale 2 mm
        a = np.empty((len(alive), 6, n))
        a[:, 0] = q[:, 1] * m[5] - q[:, 2] * m[4]  # q × n
        a[:, 1] = q[:, 2] * m[3] - q[:, 0] * m[5]
        a[:, 2] = q[:, 0] * m[4] - q[:, 1] * m[3]
        a[:, 3:] = np.transpose(m[3:], (1, 0, 2))
        aw = a * w[:, None]
        hess = aw @ np.transpose(a, (0, 2, 1)) + 1e-6 * np.eye(6)
        x = np.linalg.solve(hess, -(aw @ r[..., None]))[..., 0]
        x[~active] = 0.0
        # the instance moves by (d_rot, d_t) in the model frame: the model moves inversely
        rot = rot @ np.transpose(_exp_batch(x[:, :3]), (0, 2, 1))
        t = t - np.einsum("hij,hj->hi", rot, x[:, 3:])
    u, _, vt = np.linalg.svd(rot)
    final[alive, :3, :3], final[alive, :3, 3] = u @ vt, t
    shares = np.full(h, -1.0)  # -1: pruned
    shares[alive] = inliers
    return (final, shares) if return_inliers else final


@dataclass(frozen=True)
class StackedLookup:
    """Several models' nearest-sample tables end to end: per model its grid origin (in
    cells), its shape less one (the clip limits) and its offset in the stacked index; the
    sample indices point into the stacked columns."""

    cell: float
    origins: np.ndarray  # (K, 3)
    shapes: np.ndarray  # (K, 3) int64, shape - 1
    offsets: np.ndarray  # (K, 1) int64
    index: np.ndarray
    columns: np.ndarray  # (6, sum M)


_STACKS: dict[tuple[int, ...], tuple[list, StackedLookup]] = {}


def stacked(models) -> StackedLookup:
    """The stacked table of ``models``, built once per set of tables (kept with them, so an
    id is never reused while its entry lives)."""
    lookups = [m.lookup for m in models]
    key = tuple(id(lk) for lk in lookups)
    hit = _STACKS.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], lookups, strict=True)):
        return hit[1]
    cells = {lk.cell for lk in lookups}
    if len(cells) != 1:
        raise ValueError("stacked ICP needs one table cell size for all models")
    offsets, index, columns, start, samples = [], [], [], 0, 0
    for lk in lookups:
        offsets.append([start])
        index.append(lk.index.astype(np.int64) + samples)
        columns.append(lk.columns)
        start += len(lk.index)
        samples += lk.columns.shape[1]
    table = StackedLookup(
        cells.pop(),
        np.array([lk.origin / lk.cell for lk in lookups]),
        np.array([lk.shape for lk in lookups], np.int64) - 1,
        np.array(offsets, np.int64),
        np.concatenate(index),
        np.ascontiguousarray(np.concatenate(columns, axis=1)),
    )
    if len(_STACKS) > 32:
        _STACKS.clear()
    _STACKS[key] = (lookups, table)
    return table
