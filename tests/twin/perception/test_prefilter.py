"""The footprint prefilter: the rectangle that fits the patch ranks first, per model."""

from __future__ import annotations

import numpy as np
import trimesh

from twin.perception.faces import plane_patch
from twin.perception.models import get_model
from twin.perception.prefilter import footprint_rank, footprints, keep_best


def _top(length: float, width: float, z: float = 0.7, step: float = 0.0015) -> np.ndarray:
    """Camera-frame points of a flat top facing the camera (x along its length)."""
    a, b = np.meshgrid(
        np.arange(-length / 2, length / 2, step), np.arange(-width / 2, width / 2, step)
    )
    return np.column_stack([a.ravel(), b.ravel(), np.full(a.size, z)])


def test_the_fitting_rectangle_ranks_above_larger_and_smaller_ones() -> None:
    pts = _top(0.110, 0.042)
    patch = plane_patch(pts, np.array([0.0, 0.0, -1.0]))
    half = np.array([0.055, 0.021])
    rects = np.array(
        [
            [-half[0], half[0], -half[1], half[1]],  # the top itself
            [-0.08, 0.08, -0.03, 0.03],  # a larger face: empty cells count against it
            [-0.0275, 0.0275, -half[1], half[1]],  # half of it: explains half the cells
        ]
    )
    if abs(patch.u[0]) < 0.5:  # the patch's main axis is its length; rectangles follow it
        rects = rects[:, [2, 3, 0, 1]]
    rank = footprint_rank(patch, pts, rects)
    assert rank[0] > rank[1] and rank[0] > rank[2], rank


def test_keep_best_keeps_the_top_of_every_model() -> None:
    rank = np.array([5.0, 1.0, 3.0, 9.0, 2.0, 7.0])
    which = np.array([0, 0, 0, 1, 1, 1])
    assert keep_best(rank, which, 2).tolist() == [0, 2, 3, 5]


def test_footprints_of_a_box_laid_on_the_patch(tmp_path) -> None:
    path = tmp_path / "box.stl"
    trimesh.creation.box(extents=(110, 42, 40)).export(path)
    model = get_model(str(path), "box", units="mm")
    pts = _top(0.110, 0.042)
    patch = plane_patch(pts, np.array([0.0, 0.0, -1.0]))
    pose = np.eye(4)
    pose[:3, 3] = patch.centre + np.array([0.0, 0.0, 0.020])  # the top at the patch
    rect = footprints(patch, [model], pose[None], np.array([0]))[0]
    sizes = sorted([rect[1] - rect[0], rect[3] - rect[2]])
    assert np.allclose(sizes, [0.042, 0.110], atol=1e-6)
