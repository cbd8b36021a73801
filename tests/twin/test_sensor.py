"""The virtual depth sensor: exact geometry without noise, a noise model with the right size."""

import mujoco
import numpy as np
import pytest

from twin.scene import Scene, SceneConfig
from twin.sensor import LABEL_FLOOR, DepthCamera, NoiseModel, VirtualSensor, slc_region

HEIGHT = 0.75


@pytest.fixture(scope="module")
def rod_scene():
    scene = Scene(SceneConfig(parts=("shifting_rod",)))
    return scene, mujoco.MjData(scene.model)


def _place(scene, data, pos, quat=(1.0, 0.0, 0.0, 0.0)):
    adr = scene.part_qpos[0]
    data.qpos[adr : adr + 3] = pos
    data.qpos[adr + 3 : adr + 7] = quat


def test_floor_plane_at_known_depth(rod_scene):
    scene, data = rod_scene
    _place(scene, data, scene.park_position(0))  # the part far away: an empty bin
    camera = DepthCamera(
        width=320, height=240, fx=300, fy=300, pose=DepthCamera.overhead_pose(HEIGHT)
    )
    frame = VirtualSensor(scene, camera, NoiseModel.none()).capture(data)
    centre = frame.depth[120, 160]
    assert centre == pytest.approx(HEIGHT, abs=1e-5)  # the inner floor surface is at z = 0
    assert frame.labels[120, 160] == LABEL_FLOOR
    world = frame.points("world", region=((-0.1, -0.1, -0.05), (0.1, 0.1, 0.05)))
    assert len(world) > 1000
    np.testing.assert_allclose(world[:, 2], 0.0, atol=1e-5)
    # pinhole geometry: a floor pixel 50 px right of the principal point sees x = du / fx * depth
    u = int(camera.cx) + 50
    pts = frame.points("camera")
    assert np.isclose(pts[:, 0], (u - camera.cx) / camera.fx * HEIGHT, atol=1e-6).any()


def test_part_at_known_pose(rod_scene):
    scene, data = rod_scene
    # the rod along x, its collars (radius 13 mm) on the floor: shaft top at 13 + 9 mm
    _place(scene, data, (0.0, 0.0, 0.013))
    camera = DepthCamera(width=320, height=240, fx=300, fy=300)
    frame = VirtualSensor(scene, camera, NoiseModel.none()).capture(data)
    v, u = 120, round(camera.cx)
    assert frame.labels[v, u] == 0
    assert frame.depth[v, u] == pytest.approx(HEIGHT - 0.022, abs=2e-4)
    np.testing.assert_allclose(frame.part_poses[0][:3, 3], (0.0, 0.0, 0.013), atol=1e-9)
    assert frame.in_bin[0]
    assert frame.visible_fraction[0] == pytest.approx(1.0, abs=0.01)  # nothing occludes it
    # the rod's pixels span its 200 mm length: about 0.2 / (0.728 / fx) px
    cols = np.flatnonzero((frame.labels == 0).any(axis=0))
    assert np.ptp(cols) == pytest.approx(0.2 * camera.fx / (HEIGHT - 0.013), rel=0.05)


def test_noise_grows_with_depth_and_drops_grazing_pixels(rod_scene):
    scene, data = rod_scene
    _place(scene, data, scene.park_position(0))
    camera = DepthCamera(width=320, height=240, fx=300, fy=300)
    noise = NoiseModel()
    frame = VirtualSensor(scene, camera, noise).capture(data, seed=1)
    floor = frame.depth[100:140, 140:180]
    floor = floor[floor > 0]
    assert np.std(floor) == pytest.approx(noise.sigma(HEIGHT), rel=0.2)
    # the inner walls are seen at grazing angles: many of their pixels are lost
    walls = frame.labels == -3
    assert walls.any() and (frame.depth[walls] == 0).mean() > 0.1


def test_slc_cloud_size_of_the_default_camera(env):
    env.reset(seed=0)
    frame = VirtualSensor(env.scene).capture(env.data)
    cloud = frame.points("world", region=slc_region(env.scene))
    assert 100_000 <= len(cloud) <= 300_000
    assert cloud.dtype == np.float32
