"""The packed-boxes scene and the structured-light sensor behave like the real cell."""

import numpy as np
import pytest

from twin.perception.packed import PackedScene
from twin.perception.structured_light import StructuredLight, StructuredLightSensor
from twin.sensor import LABEL_FLOOR


@pytest.fixture(scope="module")
def packed():
    scene = PackedScene.build()
    n = scene.pack(3)
    return scene, n


def test_boxes_are_packed_in_the_tote_without_overlap(packed):
    scene, n = packed
    assert n >= 15
    d = scene.data
    depths = [-d.contact[i].dist for i in range(d.ncon)]
    assert max(depths, default=0.0) < 0.001  # placed, not interpenetrating
    hx, hy = scene.scene.config.carrier.half_inner
    pos = d.qpos[scene.scene.part_qpos[:, None] + np.arange(3)]
    inside = (np.abs(pos[:, 0]) < hx) & (np.abs(pos[:, 1]) < hy)
    assert inside.sum() == n


def test_structured_light_loses_dark_floor_shadows_and_quantizes(packed):
    scene, _ = packed
    clean = StructuredLightSensor(scene.scene, sl=StructuredLight(dark_floor=False))
    frame0, _ = clean.capture(scene.data, seed=0)
    colours = {slot: ((53 * slot) % 256, 120, 200) for slot in range(scene.scene.n_parts)}
    sensor = StructuredLightSensor(scene.scene, sl=StructuredLight(part_colours=colours))
    frame, rgb = sensor.capture(scene.data, seed=0)
    cam = frame.camera
    labels = frame.labels
    h, w = labels.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    z = frame0.depth
    x = (u - cam.cx) / cam.fx * z + cam.pose[0, 3]
    y = -((v - cam.cy) / cam.fy * z) + cam.pose[1, 3]
    hx, hy = scene.scene.config.carrier.half_inner
    tote_floor = (labels == LABEL_FLOOR) & (np.abs(x) < hx - 0.01) & (np.abs(y) < hy - 0.01)
    assert tote_floor.any() and (frame.depth[tote_floor] == 0).all()
    assert (frame0.depth[tote_floor] > 0).mean() > 0.2  # (the rest: shadows, gaps)
    parts = labels >= 0
    assert (frame.depth[parts] > 0).mean() > 0.6  # tops mostly seen
    # projector shadows: valid clean pixels lost where nothing grazes (box edges, walls)
    assert ((frame0.depth > 0) & (frame.depth == 0) & ~tote_floor).sum() > 500
    assert rgb.shape == (h, w, 3) and rgb.dtype == np.uint8
    slots = np.unique(labels[parts])
    means = np.array([rgb[labels == s].mean(axis=0) for s in slots[:5]])
    assert np.ptp(means, axis=0).max() > 20  # each part its own colour
