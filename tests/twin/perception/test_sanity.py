"""Inputs that parse but cannot be right are refused with a message naming the problem."""

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from twin.perception import PerceptionError
from twin.perception.cli import perceive_app
from twin.perception.generate import load_observation
from twin.perception.io import load_depth, save_cloud_ply, save_depth_png
from twin.perception.sanity import check_camera_frame, suggest_scales

INTR = "570,570,319.5,239.5"


def _bin_depth() -> np.ndarray:
    """A 640×480 depth image of a floor at 0.8 m with a box on it (metres)."""
    depth = np.full((480, 640), 0.8)
    depth[200:280, 250:400] = 0.75
    return depth


def _cli() -> typer.Typer:
    return perceive_app


def test_cli_refuses_a_wrong_depth_scale_and_names_it(tmp_path):
    path = tmp_path / "d.png"
    path.write_bytes(save_depth_png(_bin_depth(), 1 / 8000))  # 1/8000 m units, as the camera
    out = CliRunner().invoke(
        _cli(), ["--depth", str(path), "--depth-scale", "0.001", "--intrinsics", INTR]
    )
    assert out.exit_code == 2, out.output
    line = out.output.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "depth scale 0.001 puts the scene at 6.4 m: expected 0.2-3 m" in line
    assert "1/8000" in line


def test_the_right_scale_loads_and_suggestions_are_common_scales(tmp_path):
    path = tmp_path / "d.png"
    path.write_bytes(save_depth_png(_bin_depth(), 1 / 8000))
    depth, _ = load_depth(path, depth_scale=1 / 8000, intrinsics=INTR)
    assert np.median(depth[depth > 0]) == pytest.approx(0.8, abs=1e-3)
    assert "1/8000" in suggest_scales(8000) and "0.001" in suggest_scales(800)
    with pytest.raises(PerceptionError, match=r"puts the scene at 0\.064 m"):
        load_depth(path, depth_scale=0.00001, intrinsics=INTR)


@pytest.mark.parametrize(
    ("intrinsics", "message"),
    [("570,285,319.5,239.5", "pixels are square"), ("570,570,100,239.5", "far from the centre")],
)
def test_intrinsics_that_do_not_fit_the_image(tmp_path, intrinsics, message):
    path = tmp_path / "d.png"
    path.write_bytes(save_depth_png(_bin_depth(), 0.0001))
    with pytest.raises(PerceptionError, match=message):
        load_depth(path, depth_scale=0.0001, intrinsics=intrinsics)


def _camera_cloud() -> np.ndarray:
    rng = np.random.default_rng(0)
    u, v = rng.uniform(-0.3, 0.3, (2, 20000))
    z = np.where((np.abs(u) < 0.2) & (np.abs(v) < 0.2), 0.75, 0.8)  # parts on a floor
    return np.column_stack([u * z, v * z, z])


def test_a_cloud_in_the_wrong_frame_or_units_is_refused(tmp_path):
    cam = _camera_cloud()
    check_camera_frame(cam)  # a single view: nothing hidden
    # surfaces behind surfaces along the rays from the origin: no camera there saw this
    with pytest.raises(PerceptionError, match="not in the camera frame"):
        check_camera_frame(np.vstack([cam, cam * 1.2]))
    # the scene in a robot frame, z up from the table: depths of a few centimetres
    robot = cam * [1, -1, -1] + [0.5, 0.0, 0.8]
    path = tmp_path / "robot.ply"
    path.write_bytes(save_cloud_ply(robot))
    with pytest.raises(PerceptionError, match="another frame than the camera"):
        load_observation(cloud=path)
    path = tmp_path / "mm.ply"
    path.write_bytes(save_cloud_ply(cam * 1000))
    with pytest.raises(PerceptionError, match="millimetres"):
        load_observation(cloud=path)
    assert len(load_observation(cloud=path, units="mm").points) == len(cam)
