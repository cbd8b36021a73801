"""Loaders of real input: every bad file or parameter is refused with a message that helps."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from twin.perception import PerceptionError
from twin.perception.io import (
    Intrinsics,
    load_cloud,
    load_depth,
    save_cloud_ply,
    save_depth_png,
)
from twin.perception.models import get_model

INTR = "500,500,79.5,59.5"


def test_cloud_round_trip_from_file_and_bytes(tmp_path):
    pts = np.random.default_rng(0).uniform(-0.1, 0.1, (500, 3)) + np.array([0, 0, 0.7])
    path = tmp_path / "scan.ply"
    path.write_bytes(save_cloud_ply(pts))
    np.testing.assert_allclose(load_cloud(path), pts, atol=1e-6)
    np.testing.assert_allclose(load_cloud(path.read_bytes(), filename="x.ply"), pts, atol=1e-6)
    mm = load_cloud(path, units="mm")
    np.testing.assert_allclose(mm, pts * 0.001, atol=1e-9)


def test_cloud_errors(tmp_path):
    with pytest.raises(PerceptionError, match="not found"):
        load_cloud(tmp_path / "missing.ply")
    (tmp_path / "scan.txt").write_text("1 2 3\n")
    with pytest.raises(PerceptionError, match="unsupported point cloud format"):
        load_cloud(tmp_path / "scan.txt")
    (tmp_path / "empty.ply").write_bytes(save_cloud_ply(np.zeros((0, 3))))
    with pytest.raises(PerceptionError, match="holds no points"):
        load_cloud(tmp_path / "empty.ply")
    (tmp_path / "junk.pcd").write_bytes(b"this is not a point cloud")
    with pytest.raises(PerceptionError, match="holds no points"):
        load_cloud(tmp_path / "junk.pcd")
    with pytest.raises(PerceptionError, match="need a filename"):
        load_cloud(b"ply\n")
    with pytest.raises(PerceptionError, match="unknown unit"):
        load_cloud(tmp_path / "empty.ply", units="furlong")


def test_nan_points_are_refused_unless_dropped(tmp_path):
    pts = np.random.default_rng(1).uniform(0.1, 0.5, (100, 3))
    pts[:7] = np.nan
    path = tmp_path / "organized.ply"
    path.write_bytes(save_cloud_ply(pts))
    with pytest.raises(PerceptionError, match="7 of 100 points with NaN"):
        load_cloud(path)
    assert load_cloud(path, drop_invalid=True).shape == (93, 3)


def test_millimetre_cloud_given_as_metres_is_refused(tmp_path):
    path = tmp_path / "mm.ply"
    path.write_bytes(save_cloud_ply(np.array([[0, 0, 700.0], [300, 200, 750]])))
    with pytest.raises(PerceptionError, match="millimetres"):
        load_cloud(path)


def test_depth_png_round_trip_and_errors(tmp_path):
    depth = np.full((120, 160), 0.75, np.float32)
    depth[:10] = 0
    path = tmp_path / "depth.png"
    path.write_bytes(save_depth_png(depth, 0.0001))
    image, intr = load_depth(path, depth_scale=0.0001, intrinsics=INTR)
    np.testing.assert_allclose(image, depth, atol=1e-4)
    assert intr == Intrinsics(500, 500, 79.5, 59.5)
    with pytest.raises(PerceptionError, match=r"did you mean 0\.001"):
        load_depth(path, depth_scale=1000, intrinsics=INTR)
    with pytest.raises(PerceptionError, match="depth scale must be > 0"):
        load_depth(path, depth_scale=-1, intrinsics=INTR)
    Image.fromarray(np.zeros((120, 160), np.uint8)).save(tmp_path / "eight.png")
    with pytest.raises(PerceptionError, match="16-bit"):
        load_depth(tmp_path / "eight.png", depth_scale=0.001, intrinsics=INTR)
    (tmp_path / "depth.jpg").write_bytes(b"x")
    with pytest.raises(PerceptionError, match="16-bit PNG"):
        load_depth(tmp_path / "depth.jpg", depth_scale=0.001, intrinsics=INTR)


@pytest.mark.parametrize(
    ("intrinsics", "message"),
    [
        ("500,500,79.5", "need 4 numbers"),
        ("500,a,1,1", "not numbers"),
        ("-500,500,79.5,59.5", "must be finite and > 0"),
        ("500,500,900,59.5", "outside the 160×120"),
        ("2,2,79.5,59.5", "implausible"),
    ],
)
def test_wrong_intrinsics(tmp_path, intrinsics, message):
    path = tmp_path / "depth.png"
    path.write_bytes(save_depth_png(np.full((120, 160), 0.7), 0.0001))
    with pytest.raises(PerceptionError, match=message):
        load_depth(path, depth_scale=0.0001, intrinsics=intrinsics)


def test_model_files_and_names(tmp_path):
    box = trimesh.creation.box(extents=(60, 30, 10))  # millimetres
    path = tmp_path / "block.stl"
    box.export(path)
    model = get_model(path, "block", units="mm")
    assert model.diameter == pytest.approx(np.linalg.norm((0.06, 0.03, 0.01)), rel=1e-3)
    assert len(model.symmetry.discrete) == 4  # a box: identity + three 180° turns
    with pytest.raises(PerceptionError, match="give the right unit"):
        get_model(path, "block2", units="m")
    with pytest.raises(PerceptionError, match="unknown model 'gear'"):
        get_model("gear")
    with pytest.raises(PerceptionError, match="not found"):
        get_model(tmp_path / "nope.stl")
    (tmp_path / "part.step").write_text("x")
    with pytest.raises(PerceptionError, match="STL, OBJ or PLY"):
        get_model(tmp_path / "part.step")
