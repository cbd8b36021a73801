"""The face up on near-square boxes (110 × 42 × 40 mm) comes from the top's measured width."""

import numpy as np
import pytest

from twin.perception.bop import iter_images, read_models, split_dir
from twin.perception.data import Observation
from twin.perception.evaluate import render_depth
from twin.perception.io import Intrinsics, depth_to_cloud, load_color, load_depth
from twin.perception.metrics import rotation_error_group, symmetry_group
from twin.perception.models import get_model
from twin.perception.rgbd import RgbdEstimator, _colour_region
from twin.perception.synthetic import write_packed_set
from twin.perception.turns import resolve_turn, turn_candidates

NEAR_SQUARE = ("box_long", "box_short")


def _frame(root):
    folder = split_dir(root)
    infos = read_models(root)
    models = {i: get_model(m.path, m.name, units="mm") for i, m in infos.items()}
    groups = {i: symmetry_group(models[i], m.symmetries) for i, m in infos.items()}
    image = next(iter_images(folder))
    intr = Intrinsics(image.K[0, 0], image.K[1, 1], image.K[0, 2], image.K[1, 2])
    depth, intr = load_depth(image.depth_path, depth_scale=image.depth_scale_m, intrinsics=intr)
    points, pixels = depth_to_cloud(depth, intr)
    color = load_color(image.rgb_path, depth.shape)
    obs = Observation(
        points,
        intrinsics=intr,
        image_size=(depth.shape[1], depth.shape[0]),
        color=color,
        pixels=pixels,
    )
    return image, obs, depth, models, groups


@pytest.fixture(scope="module", params=[0.0, 0.5], ids=["usual", "half_rolled"])
def packed(request, tmp_path_factory):
    """One packed scene; in the second, half the near-square boxes lie on their other side
    (a 110 × 40 top), so a decision biased towards the usual face would fail there."""
    root = tmp_path_factory.mktemp("turns") / "set"
    return _frame(write_packed_set(root, 1, seed=11, rolled=request.param))


def _turned_wrong(image, models, groups, estimates) -> tuple[int, int]:
    """(near-square boxes matched within 10 mm, of them turned > 10° under the symmetries)."""
    matched = wrong = 0
    for g in image.gt:
        model = models[g.obj_id]
        if model.name not in NEAR_SQUARE:
            continue
        near = [e for e in estimates if e.name == model.name]
        if not near:
            continue
        est = min(near, key=lambda e: np.linalg.norm(e.pose[:3, 3] - g.pose[:3, 3]))
        if np.linalg.norm(est.pose[:3, 3] - g.pose[:3, 3]) > 0.01:
            continue
        matched += 1
        err = np.degrees(rotation_error_group(est.pose, g.pose, groups[g.obj_id]))
        wrong += err > 10.0
    return matched, wrong


def test_the_true_face_is_put_back_up_from_the_turned_pose(packed):
    """Started from the 90°-turned twin of each visible near-square box, the step returns
    the true pose (rotation error under the model's symmetries < 3°) for most boxes; the
    few it misses are regions merged with a neighbour or partly hidden, on either face."""
    image, obs, depth, models, groups = packed
    checked = right = 0
    for g in image.gt:
        model = models[g.obj_id]
        if model.name not in NEAR_SQUARE:
            continue
        rendered = render_depth(model, g.pose, image.K, depth.shape)
        seen = (rendered > 0) & (depth > 0) & (np.abs(depth - rendered) < 0.004)
        if seen.sum() < 0.5 * (rendered > 0).sum():
            continue  # occluded or half out of view
        cands = turn_candidates(model, g.pose)
        assert len(cands) == 2  # the pose as given and its twin on the other long side
        region = _colour_region(np.flatnonzero(seen.ravel()), obs.color)
        pose, _ = resolve_turn(cands[1][0], model, region, obs.intrinsics)
        checked += 1
        right += np.degrees(rotation_error_group(pose, g.pose, groups[g.obj_id])) < 3.0
    assert checked >= 5
    assert right >= 0.75 * checked, (right, checked)


def test_estimates_are_not_turned_and_would_be_without_the_step(packed):
    image, obs, _, models, groups = packed
    parts = list(models.values())
    on = RgbdEstimator().estimate(obs, parts).estimates
    off = RgbdEstimator(resolve_turns=False).estimate(obs, parts).estimates
    matched, wrong = _turned_wrong(image, models, groups, on)
    matched_off, wrong_off = _turned_wrong(image, models, groups, off)
    assert matched >= 5 and matched_off >= 5, (matched, matched_off)
    assert wrong <= 0.2 * matched, (wrong, matched)  # with the step: few turned
    # without it the top-IoU ranking alone turns as many or more of them (seed 11: on the
    # half-rolled scene 4 of 16 before the footprint prefilter, 2 with the step; on the
    # usual scene none either way since)
    assert wrong_off >= wrong, (wrong_off, wrong, matched_off)
