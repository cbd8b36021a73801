"""A real scan uploaded to the studio: the twin's depth sensor → PLY → perception → AV session."""

from __future__ import annotations

import io

import numpy as np
import open3d as o3d
import pytest
import trimesh
from PIL import Image

import twin
from twin.perception.bop import iter_images, read_models, split_dir
from twin.perception.synthetic import write_packed_set
from twin.sensor import VirtualSensor, slc_region


def _scan_ply(tmp_path) -> tuple[bytes, int]:
    """A PLY of the SLC area as the twin's noisy depth camera sees it; how many rods lie in it."""
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="shifting_rod:4")
    env.reset(seed=2)
    frame = VirtualSensor(env.scene).capture(env.data, seed=2)
    points = frame.points("camera", region=slc_region(env.scene))  # as a real camera sends it
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    path = tmp_path / "scan.ply"
    assert o3d.io.write_point_cloud(str(path), cloud)
    return path.read_bytes(), int(env.fill.in_bin.sum())


def test_an_uploaded_scan_becomes_an_av_session_with_estimates_and_cloud(client, auth, tmp_path):
    ply, n_parts = _scan_ply(tmp_path)
    r = client.post(
        "/api/scenes",
        files={"file": ("scan.ply", ply)},
        data={"model": ["shifting_rod=builtin"]},
        headers=auth,
    )
    assert r.status_code == 201, r.text
    scene_id = r.json()["scene_id"]
    assert r.json()["meta"]["n_estimates"] >= n_parts - 1
    png = client.get(f"/api/scenes/{scene_id}/thumbnail.png")
    assert png.status_code == 200 and png.content.startswith(b"\x89PNG")

    s = client.post(
        "/api/sessions",
        json={"mode": "av", "operator": "ana", "scene_id": scene_id},
        headers=auth,
    )
    assert s.status_code == 201, s.text
    sid = s.json()["id"]
    geometry = client.get(f"/api/sessions/{sid}/scene", headers=auth).json()
    assert len(geometry["estimates"]) >= n_parts - 1
    assert all(
        e["class"] == "shifting_rod" and 0 <= e["confidence"] <= 1 for e in geometry["estimates"]
    )
    cloud = np.frombuffer(
        client.get(f"/api/sessions/{sid}/cloud", headers=auth).content, dtype="<f4"
    )
    assert cloud.size > 10_000 and cloud.size % 3 == 0
    # the rebuilt twin is a working physics scene: the operator drives the TCP up in it
    before = client.get(f"/api/sessions/{sid}", headers=auth).json()["state"]
    up = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    after = client.post(f"/api/sessions/{sid}/teleop", json={"action": up}, headers=auth).json()
    assert after["state"]["step"] == before["step"] + 1
    assert after["state"]["tcp"]["position"][2] > before["tcp"]["position"][2]
    assert client.delete(f"/api/sessions/{sid}", headers=auth).status_code == 204


def test_a_world_frame_scan_is_refused_with_what_to_fix(client, auth, tmp_path):
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="shifting_rod:4")
    env.reset(seed=2)
    frame = VirtualSensor(env.scene).capture(env.data, seed=2)
    points = frame.points("world", region=slc_region(env.scene))  # forgot the camera frame
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    path = tmp_path / "world.ply"
    assert o3d.io.write_point_cloud(str(path), cloud)
    r = client.post(
        "/api/scenes",
        files={"file": ("world.ply", path.read_bytes())},
        data={"model": ["shifting_rod=builtin"]},
        headers=auth,
    )
    assert r.status_code == 422, r.text
    assert "another frame than the camera" in r.text and "world" in r.text  # names the fix


@pytest.fixture(scope="module")
def packed_set(tmp_path_factory):
    """A BOP image of packed boxes in a foreign tote, as a structured-light camera sees it."""
    return write_packed_set(tmp_path_factory.mktemp("packed") / "set", 1, seed=7)


def _packed_upload(packed_set, studio) -> tuple[dict, dict, int]:
    """The image's depth and colour PNGs, the form, and how many boxes are visible in it; the
    set's box meshes (mm) go into the studio's models folder in metres."""
    image = next(iter_images(split_dir(packed_set)))
    models_dir = studio.data_dir / "models"
    models_dir.mkdir(exist_ok=True)
    fields = []
    for m in read_models(packed_set).values():
        mesh = trimesh.load(m.path, force="mesh")
        mesh.apply_scale(0.001)
        mesh.export(models_dir / f"{m.name}.ply")
        fields.append(f"{m.name}={m.name}.ply")
    k = image.K
    files = {
        "file": ("depth.png", image.depth_path.read_bytes()),
        "color": ("rgb.png", image.rgb_path.read_bytes()),
    }
    data = {
        "model": fields,
        "depth_scale": str(image.depth_scale_m),
        "intrinsics": f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}",
    }
    return files, data, len(image.gt)


def test_an_uploaded_rgbd_scan_of_a_foreign_tote_finds_the_packed_boxes(
    client, auth, studio, packed_set
):
    """The upload takes the CLI's path: the tote found from its walls, colour splitting the
    touching boxes; the old plane path finds few of them."""
    files, data, n_boxes = _packed_upload(packed_set, studio)
    r = client.post("/api/scenes", files=files, data=data, headers=auth)
    assert r.status_code == 201, r.text
    assert r.json()["meta"]["n_estimates"] >= 0.8 * n_boxes
    no_colour = {"file": files["file"]}
    old = client.post("/api/scenes", files=no_colour, data={**data, "bin": "planes"}, headers=auth)
    found_old = old.json()["meta"]["n_estimates"] if old.status_code == 201 else 0
    assert found_old < r.json()["meta"]["n_estimates"]


def test_upload_options_are_checked_with_what_to_fix(client, auth, studio, packed_set, tmp_path):
    files, data, _ = _packed_upload(packed_set, studio)
    bad_bin = client.post("/api/scenes", files=files, data={**data, "bin": "box"}, headers=auth)
    assert bad_bin.status_code == 422
    outside = client.post(
        "/api/scenes", files=files, data={**data, "bin_model": "../token.ply"}, headers=auth
    )
    assert outside.status_code == 422 and "models folder" in outside.json()["detail"]
    ply, _ = _scan_ply(tmp_path)
    colour_on_cloud = client.post(
        "/api/scenes",
        files={"file": ("scan.ply", ply), "color": files["color"]},
        data={"model": ["shifting_rod=builtin"]},
        headers=auth,
    )
    assert colour_on_cloud.status_code == 422 and "depth .png" in colour_on_cloud.json()["detail"]
    small = io.BytesIO()
    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(small, format="PNG")
    misaligned = {"file": files["file"], "color": ("rgb.png", small.getvalue())}
    r = client.post("/api/scenes", files=misaligned, data=data, headers=auth)
    assert r.status_code == 422 and "aligned" in r.json()["detail"]
