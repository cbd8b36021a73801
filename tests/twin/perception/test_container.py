"""The container is found from its walls; packed part tops are content, never bin."""

import numpy as np
import pytest

import twin
from twin.perception.container import ContainerModel, crop_roi, find_container
from twin.perception.io import Intrinsics
from twin.perception.packed import FOREIGN_TOTE, PackedScene
from twin.perception.structured_light import StructuredLightSensor
from twin.perception.synthetic import _write_tote
from twin.sensor import LABEL_FLOOR, LABEL_WALL, VirtualSensor


def _labelled(frame):
    pts, flat = frame.points_and_pixels("camera")
    return pts.astype(float), frame.labels.ravel()[flat]


@pytest.fixture(scope="module")
def packed_frame():
    scene = PackedScene.build()
    scene.pack(5)
    frame, _ = StructuredLightSensor(scene.scene).capture(scene.data, seed=5)
    return _labelled(frame)


def test_auto_finds_a_foreign_tote_with_a_dark_floor_and_keeps_packed_tops(packed_frame):
    pts, labels = packed_frame
    fit = find_container(pts)
    assert sorted(fit.half_inner) == pytest.approx(sorted(FOREIGN_TOTE.half_inner), abs=0.006)
    assert fit.rim == pytest.approx(
        FOREIGN_TOTE.inner_height + FOREIGN_TOTE.floor_thickness, abs=0.01
    )
    keep = fit.content(pts)
    assert keep[labels >= 0].mean() > 0.95  # the level tops of packed boxes stay
    assert keep[labels == LABEL_WALL].mean() < 0.05
    assert keep[labels == LABEL_FLOOR].mean() < 0.01  # the ground around the tote goes


def test_bin_model_registers_the_tote_mesh(packed_frame, tmp_path):
    pts, labels = packed_frame
    _write_tote(tmp_path, FOREIGN_TOTE)
    tote = ContainerModel.from_file(tmp_path / "tote.stl", units="mm")
    pose = tote.register(pts, find_container(pts))
    keep = tote.content(pts, pose)
    assert keep[labels >= 0].mean() > 0.9 and keep[labels == LABEL_WALL].mean() < 0.05


def test_auto_removes_a_visible_klt_floor():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="shifting_rod:6")
    env.reset(seed=1)
    pts, labels = _labelled(VirtualSensor(env.unwrapped.scene).capture(env.unwrapped.data, 1))
    fit = find_container(pts)
    keep = fit.content(pts)
    assert fit.floor is not None
    assert keep[labels == LABEL_FLOOR].mean() < 0.02 and keep[labels >= 0].mean() > 0.85


def test_roi_pixels_or_box():
    pts = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0]])
    intr = Intrinsics(500.0, 500.0, 320.0, 240.0)
    assert crop_roi(pts, "300,200,400,300", intr).tolist() == [True, False]
    assert crop_roi(pts, [-0.1, -0.1, 0.5, 0.1, 0.1, 1.5]).tolist() == [True, False]
