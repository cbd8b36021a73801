"""A real scan uploaded to the studio: the twin's depth sensor → PLY → perception → AV session."""

from __future__ import annotations

import numpy as np
import open3d as o3d

import twin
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
