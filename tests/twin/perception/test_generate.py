"""Scene snapshots: twin → DemoStore → back, files → rebuilt twin, thumbnails, the CLI."""

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

import twin
from demos_store import DemoStore
from twin.perception import PerceptionError
from twin.perception.cli import perceive_app
from twin.perception.generate import snapshot_from_env, snapshot_from_files, store_snapshot
from twin.perception.io import save_cloud_ply, save_depth_png
from twin.perception.rebuild import env_from_snapshot
from twin.perception.thumbnail import top_view_png
from twin.snapshot import Snapshot

PARTS = "shifting_rod:3,flange_disc:1"


@pytest.fixture(scope="module")
def scene():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts=PARTS)
    env.reset(seed=4)
    return env, snapshot_from_env(env, seed=4)


@pytest.fixture(scope="module")
def camera_cloud(scene, tmp_path_factory):
    """The twin's scan written as a camera-frame PLY, as a real sensor would give it."""
    _, snap = scene
    cam = np.array(snap.meta["perception"]["camera"]["extrinsics"])
    inv = np.linalg.inv(cam)
    pts = snap.arrays["cloud"].astype(float) @ inv[:3, :3].T + inv[:3, 3]
    path = tmp_path_factory.mktemp("scan") / "scan.ply"
    path.write_bytes(save_cloud_ply(pts))
    return path, cam


def test_twin_snapshot_round_trip_through_demos_store(scene, tmp_path):
    env, snap = scene
    perception = snap.meta["perception"]
    assert snap.arrays["cloud"].dtype == np.float32 and snap.arrays["cloud"].shape[1] == 3
    assert perception["camera"]["intrinsics"] == [900.0, 900.0, 511.5, 383.5]
    assert len(perception["truth"]) == 4 and perception["estimates"]
    for est in perception["estimates"]:
        assert {"class", "confidence", "pose", "rotation", "translation", "localization"} <= set(
            est
        )
    store = DemoStore(tmp_path / "store")
    scene_id = store_snapshot(store, snap)
    blob, meta = store.get_scene(scene_id)
    assert meta["source"] == "twin" and meta["n_points"] == len(snap.arrays["cloud"])
    assert meta["part_classes"] == ["flange_disc", "shifting_rod"]
    assert meta["n_estimates"] == len(perception["estimates"])
    back = Snapshot.from_bytes(blob)
    np.testing.assert_array_equal(back.arrays["cloud"], snap.arrays["cloud"])
    fresh = env_from_snapshot(back)
    back.restore(fresh)
    np.testing.assert_allclose(fresh.fill.qpos, env.fill.qpos)
    assert any(row["id"] == scene_id for row in store.list_scenes())


def test_twin_from_file_estimates_is_valid_and_loadable(camera_cloud, tmp_path):
    path, cam = camera_cloud
    snap = snapshot_from_files(
        cloud=path,
        models={"shifting_rod": None, "flange_disc": None},
        extrinsics=cam,
        bin_pose=np.eye(4),
    )
    settle = snap.meta["perception"]["settle"]
    assert settle["penetration_after_m"] < 0.002  # settled: no interpenetration
    assert settle["n_left_bin"] == 0
    assert settle["mean_displacement_m"] < 0.02
    assert sorted(snap.config["scene"]["parts"]) == ["flange_disc"] + ["shifting_rod"] * 3
    # the stored snapshot opens like any other
    store = DemoStore(tmp_path / "store")
    blob, meta = store.get_scene(store_snapshot(store, snap))
    assert meta["source"] == "files" and "mean_settle_displacement_m" in meta
    back = Snapshot.from_bytes(blob)
    env = env_from_snapshot(back)
    back.restore(env)
    np.testing.assert_allclose(env.fill.qpos, snap.fill_qpos)
    # from upload bytes, too
    same = snapshot_from_files(
        cloud_bytes=path.read_bytes(),
        filename="upload.ply",
        models={"shifting_rod": None, "flange_disc": None},
        extrinsics=cam,
        bin_pose=np.eye(4),
    )
    assert len(same.meta["perception"]["estimates"]) == len(snap.meta["perception"]["estimates"])


def test_files_input_errors(camera_cloud):
    path, _ = camera_cloud
    with pytest.raises(PerceptionError, match="exactly one input"):
        snapshot_from_files(cloud=path, depth=path)
    with pytest.raises(PerceptionError, match="needs --depth-scale"):
        snapshot_from_files(depth="x.png")
    with pytest.raises(PerceptionError, match="4×4"):
        snapshot_from_files(cloud=path, extrinsics=np.eye(3))


def test_thumbnail_is_a_png_of_the_requested_width(scene):
    import io

    from PIL import Image

    _, snap = scene
    png = top_view_png(snap, size=200)
    image = Image.open(io.BytesIO(png))
    assert image.format == "PNG" and image.size[0] == 200
    assert (
        len(np.unique(np.asarray(image).reshape(-1, 3), axis=0)) > 10
    )  # bin, cloud and parts drawn


def _cli() -> typer.Typer:
    return perceive_app


def test_cli_prints_parts_as_json(camera_cloud):
    path, _ = camera_cloud
    out = CliRunner().invoke(
        _cli(),
        ["--cloud", str(path), "--model", "shifting_rod", "--model", "flange_disc", "--json"],
    )
    assert out.exit_code == 0, out.output
    parts = json.loads(out.stdout)["parts"]
    assert {p["class"] for p in parts} <= {"shifting_rod", "flange_disc"} and parts
    assert np.asarray(parts[0]["rotation"]).shape == (3, 3)
    assert len(parts[0]["translation"]) == 3


def test_cli_errors_are_one_line_and_exit_2(tmp_path):
    runner = CliRunner()
    out = runner.invoke(_cli(), ["--cloud", str(tmp_path / "none.ply")])
    assert out.exit_code == 2 and "point cloud file not found" in out.output
    assert "Traceback" not in out.output
    depth = tmp_path / "d.png"
    depth.write_bytes(save_depth_png(np.full((120, 160), 0.7)))
    out = runner.invoke(
        _cli(), ["--depth", str(depth), "--depth-scale", "0.0001", "--intrinsics", "1,2,3"]
    )
    assert out.exit_code == 2 and "4 numbers" in out.output
