"""Cheap rejection of pose hypotheses before ICP: the footprint on the segment's plane.

Face hypotheses lie on the segment's plane already, so ICP's inlier share cannot tell them
apart (every one of them touches the plane); what does is how well the hypothesised part's
outline covers the patch. Each hypothesis's footprint (the model's bounding box seen along
the patch normal, a rectangle in the patch frame) is compared with a coarse occupancy grid
of the segment's points: occupied cells inside count for it, empty ones half against it
(they may be occluded, glossy or a gap). A summed-area table makes each rectangle O(1), so
all hypotheses of a segment cost one small grid; only the best few per model go to ICP.
"""

from __future__ import annotations

import numpy as np

from twin.perception.faces import PlanePatch
from twin.perception.models import PartModel

CELL = 0.004  # m: occupancy cells on the patch plane (a glossy top's speckle fills them)
EMPTY_WEIGHT = 0.5  # per empty cell inside a footprint (occluded, glossy or a gap)


def _corners(model: PartModel) -> np.ndarray:
    """(8, 3) corners of the model's bounding box (model frame, cached)."""

    def build() -> np.ndarray:
        lo, hi = model.mesh.bounds
        return np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )

    return model.memo("bbox_corners", build)


def footprints(patch: PlanePatch, models: list[PartModel], poses: np.ndarray, which: np.ndarray):
    """(H, 4) rectangles (a0, a1, b0, b1) in the patch frame (m, about its centre)."""
    corners = np.stack([_corners(models[i]) for i in range(len(models))])[which]  # (H, 8, 3)
    cam = np.einsum("hij,hkj->hki", poses[:, :3, :3], corners) + poses[:, None, :3, 3]
    rel = cam - patch.centre
    a, b = rel @ patch.u, rel @ patch.v
    return np.stack([a.min(axis=1), a.max(axis=1), b.min(axis=1), b.max(axis=1)], axis=1)


def footprint_rank(
    patch: PlanePatch, points: np.ndarray, rects: np.ndarray, cell: float = CELL
) -> np.ndarray:
    """(H,) occupied cells inside each rectangle less ``EMPTY_WEIGHT`` × empty ones."""
    rel = points - patch.centre
    a, b = rel @ patch.u, rel @ patch.v
    lo_a = min(a.min(), rects[:, 0].min()) - cell
    lo_b = min(b.min(), rects[:, 2].min()) - cell
    ia = ((a - lo_a) / cell).astype(np.int64)
    ib = ((b - lo_b) / cell).astype(np.int64)
    na = int(max(ia.max(), (rects[:, 1].max() - lo_a) / cell)) + 2
    nb = int(max(ib.max(), (rects[:, 3].max() - lo_b) / cell)) + 2
    occ = np.zeros((na, nb), np.int64)
    occ[ia, ib] = 1
    sat = np.zeros((na + 1, nb + 1), np.int64)
    sat[1:, 1:] = occ.cumsum(axis=0).cumsum(axis=1)
    # rectangle → cell ranges [i0, i1) × [j0, j1), cells whose centre lies inside
    i0 = np.clip(np.round((rects[:, 0] - lo_a) / cell).astype(np.int64), 0, na)
    i1 = np.clip(np.round((rects[:, 1] - lo_a) / cell).astype(np.int64), 0, na)
    j0 = np.clip(np.round((rects[:, 2] - lo_b) / cell).astype(np.int64), 0, nb)
    j1 = np.clip(np.round((rects[:, 3] - lo_b) / cell).astype(np.int64), 0, nb)
    inside = sat[i1, j1] - sat[i0, j1] - sat[i1, j0] + sat[i0, j0]
    area = np.maximum(i1 - i0, 0) * np.maximum(j1 - j0, 0)
    return inside - EMPTY_WEIGHT * (area - inside)


def keep_best(rank: np.ndarray, which: np.ndarray, top: int) -> np.ndarray:
    """Indices of the ``top`` best-ranked hypotheses of every model (in their given order)."""
    keep = []
    for i in np.unique(which):
        mine = np.flatnonzero(which == i)
        keep.append(mine[np.argsort(-rank[mine], kind="stable")[:top]])
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, np.int64)
