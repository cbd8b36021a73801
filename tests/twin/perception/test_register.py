"""Registration pieces: BLAS-free transforms, batched ICP, plane hypotheses, near-symmetries."""

import numpy as np

from twin.perception.icp import icp_batch
from twin.perception.io import Intrinsics
from twin.perception.linalg import apply, covariance_frame, to_local, transform
from twin.perception.metrics import add_s
from twin.perception.models import get_model
from twin.perception.register import (
    DepthGrid,
    _interior,
    plane_hypotheses,
    render,
    score,
)
from twin.perception.segment import split_evenly
from twin.rotations import rot_about


def _pose(rot, t):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, t
    return out


TRUTH = _pose(
    rot_about(np.array([0.2, -0.4, 0.9]) / np.linalg.norm([0.2, -0.4, 0.9]), 0.6),
    (0.02, -0.01, 0.7),
)


def _view(model, pose, seed=0):
    """The camera-facing samples of ``model`` at ``pose`` (camera at the origin), noisy."""
    pts = apply(pose, model.points)
    nrm = transform(model.normals, pose[:3, :3])
    facing = np.einsum("ij,ij->i", nrm, pts) < 0
    rng = np.random.default_rng(seed)
    return pts[facing] + rng.normal(0.0, 0.0003, (int(facing.sum()), 3)), nrm[facing]


def test_transforms_match_matrix_products():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(50, 3))
    assert np.allclose(
        transform(pts, TRUTH[:3, :3], TRUTH[:3, 3]), pts @ TRUTH[:3, :3].T + TRUTH[:3, 3]
    )
    assert np.allclose(to_local(TRUTH, apply(TRUTH, pts)), pts)
    _, axes = covariance_frame(pts * [5.0, 2.0, 0.5])
    assert abs(axes[0, 0]) > 0.95 and np.linalg.det(axes) > 0


def test_batched_icp_recovers_a_perturbed_pose():
    model = get_model("l_bracket")
    pts, nrm = _view(model, TRUTH)
    starts = np.stack(
        [
            TRUTH @ _pose(rot_about(np.array([0.0, 0.0, 1.0]), a), (0.003, -0.002, 0.0))
            for a in (0.05, -0.08)
        ]
    )
    refined, inliers = icp_batch(pts, nrm, model, starts, iterations=15, return_inliers=True)
    assert all(add_s(model, p, TRUTH) < 0.001 for p in refined)
    assert (inliers > 0.8).all()


def test_pruned_icp_drops_the_poor_starts_and_leaves_the_others_unchanged():
    model = get_model("l_bracket")
    pts, nrm = _view(model, TRUTH)
    near = TRUTH @ _pose(rot_about(np.array([0.0, 0.0, 1.0]), 0.05), (0.003, -0.002, 0.0))
    far = TRUTH @ _pose(rot_about(np.array([1.0, 0.0, 0.0]), 2.0), (0.0, 0.03, 0.02))
    starts = np.stack([near, far])
    plain, shares = icp_batch(pts, nrm, model, starts, iterations=8, return_inliers=True)
    pruned, kept = icp_batch(
        pts, nrm, model, starts, iterations=8, return_inliers=True, prune=(3, 0.5)
    )
    assert kept[1] == -1.0 and shares[1] < 0.5 * shares[0]
    assert np.allclose(pruned[0], plain[0]) and kept[0] == shares[0]


def _grid_seeing(model, pose):
    """A 200 × 200 grid that sees ``model`` at ``pose`` over a floor at 0.9 m."""
    grid = DepthGrid(Intrinsics(300.0, 300.0, 99.5, 99.5), 200, 200, np.full((200, 200), 0.9))
    cells, depth = render(grid, model, pose)
    grid.z.ravel()[cells] = depth
    return grid, cells


def test_outline_cells_are_not_counted_as_seen_through():
    model = get_model("l_bracket")
    grid, cells = _grid_seeing(model, TRUTH)
    assert score(grid, model, TRUTH, cells).violations == 0
    outline = cells[~_interior(grid, cells)]
    assert 0 < len(outline) < len(cells)
    grid.z.ravel()[outline] = 0.9  # edge pixels lost to the floor behind
    s = score(grid, model, TRUTH, cells)
    assert s.violations == 0 and s.coverage < 1.0
    grid.z.ravel()[cells] = 0.9  # nothing there: seen through everywhere inside
    assert score(grid, model, TRUTH, cells).violations > 0.5 * (len(cells) - len(outline))


def test_bracket_planes_give_a_hypothesis_near_the_truth():
    model = get_model("l_bracket")
    assert len(model.faces) >= 4  # both sides of both legs
    pts, nrm = _view(model, TRUTH)
    poses = plane_hypotheses(pts, nrm, model)
    assert poses and min(add_s(model, p, TRUTH) for p in poses) < 0.004


def test_near_symmetries_are_not_symmetries():
    bracket, rod = get_model("l_bracket"), get_model("shifting_rod")
    # legs of 40 and 46 mm swapped, the L's profile turned by quarter and half turns
    assert len(bracket.near_symmetries) >= 6
    for g in bracket.near_symmetries:
        assert 0.0 < add_s(bracket, g, np.eye(4)) < 0.1 * bracket.diameter
        assert not np.allclose(g, np.eye(4), atol=1e-3)
    assert len(rod.near_symmetries) <= 1  # end for end, up to its axis


def test_split_evenly_separates_two_blobs():
    rng = np.random.default_rng(0)
    pts = np.concatenate(
        [rng.normal(0, 0.01, (200, 3)), rng.normal(0, 0.01, (200, 3)) + np.array([0.1, 0, 0])]
    )
    labels = split_evenly(pts, 2)
    assert len(set(labels[:200])) == 1 and len(set(labels[200:])) == 1 and labels[0] != labels[-1]


def test_the_true_bracket_pose_outranks_its_refined_near_symmetric_twins():
    from twin.perception.estimator import _pose_rank

    model = get_model("l_bracket")
    grid, cells = _grid_seeing(model, TRUTH)
    pts, nrm = _view(model, TRUTH)
    twins = icp_batch(pts, nrm, model, TRUTH @ model.near_symmetries, iterations=10)
    truth = _pose_rank(score(grid, model, TRUTH, cells))
    for pose in twins:
        if add_s(model, pose, TRUTH) > 0.002:  # settled as a twin, not back on the truth
            assert _pose_rank(score(grid, model, pose, cells)) < truth
