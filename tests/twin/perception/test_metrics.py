"""Symmetry-aware pose errors: a rod turned about its axis is right, a disc upside down is not."""

import numpy as np
import pytest

from twin.perception.metrics import add_s, add_sym, pose_errors, rotation_error
from twin.perception.models import get_model
from twin.rotations import rot_about


def _pose(rot=None, t=(0.0, 0.0, 0.0)):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = (np.eye(3) if rot is None else rot), t
    return out


TRUTH = _pose(
    rot_about(np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9]), 0.7),
    (0.05, -0.02, 0.03),
)


def test_identical_poses_have_no_error():
    rod = get_model("shifting_rod")
    assert add_s(rod, TRUTH, TRUTH) == pytest.approx(0.0, abs=1e-9)
    assert add_sym(rod, TRUTH, TRUTH) == pytest.approx(0.0, abs=1e-9)
    assert pose_errors(rod, TRUTH, TRUTH) == pytest.approx((0.0, 0.0), abs=1e-6)


def test_rod_turned_about_its_axis_is_the_same_pose():
    rod = get_model("shifting_rod")
    assert rod.symmetry.axis is not None and abs(rod.symmetry.axis[0]) == 1.0
    est = TRUTH @ _pose(rot_about(np.array([1.0, 0, 0]), 1.1))
    assert rotation_error(rod, est[:3, :3], TRUTH[:3, :3]) == pytest.approx(0.0, abs=1e-6)
    assert add_s(rod, est, TRUTH) < 0.001
    assert add_sym(rod, est, TRUTH) < 0.002  # the group is sampled every 10°


def test_rod_end_for_end_flip_is_caught_by_add_sym_not_add_s():
    rod = get_model("shifting_rod")
    est = TRUTH @ _pose(rot_about(np.array([0, 0, 1.0]), np.pi))
    assert rotation_error(rod, est[:3, :3], TRUTH[:3, :3]) == pytest.approx(np.pi, abs=1e-6)
    assert add_s(rod, est, TRUTH) < 0.1 * rod.diameter  # ADD-S is blind to the fork boss end
    assert add_sym(rod, est, TRUTH) > 0.05


def test_disc_upside_down_is_a_half_turn():
    disc = get_model("flange_disc")
    est = TRUTH @ _pose(rot_about(np.array([1.0, 0, 0]), np.pi))
    _, r_err = pose_errors(disc, est, TRUTH)
    assert r_err == pytest.approx(np.pi, abs=1e-6)
    assert add_sym(disc, est, TRUTH) > 0.02


def test_translation_error_is_exact_and_bracket_has_no_symmetry():
    bracket = get_model("l_bracket")
    assert bracket.symmetry.axis is None and len(bracket.symmetry.discrete) == 1
    shift = _pose(t=(0.004, -0.003, 0.0)) @ TRUTH
    t_err, r_err = pose_errors(bracket, shift, TRUTH)
    assert t_err == pytest.approx(0.005, abs=1e-9)
    assert r_err == pytest.approx(0.0, abs=1e-6)
    assert add_s(bracket, shift, TRUTH) <= 0.005 + 1e-9
    turned = TRUTH @ _pose(rot_about(np.array([0, 0, 1.0]), np.pi / 2))
    assert rotation_error(bracket, turned[:3, :3], TRUTH[:3, :3]) == pytest.approx(np.pi / 2)
