"""``POST /api/perceive`` on a real studio app: a twin RGB-D frame of packed boxes in a foreign
tote → estimates, nothing stored, bad inputs refused with a 4xx, models built once."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from twin.perception.bop import iter_images, read_models, split_dir
from twin.perception.synthetic import write_packed_set


@pytest.fixture(scope="module")
def packed_set(tmp_path_factory):
    return write_packed_set(tmp_path_factory.mktemp("packed") / "set", 1, seed=11)


def _form(packed_set, studio) -> tuple[dict, dict, int]:
    """(files, data, visible boxes): the frame's depth + colour PNGs; the set's box meshes (mm)
    and the tote go into the studio's models folder as they are, named with ``:mm``."""
    image = next(iter_images(split_dir(packed_set)))
    models_dir = studio.data_dir / "models"
    models_dir.mkdir(exist_ok=True)
    fields = []
    for m in read_models(packed_set).values():
        trimesh.load(m.path, force="mesh").export(models_dir / f"{m.name}.ply")
        fields.append(f"{m.name}={m.name}.ply:mm")
    (models_dir / "tote.stl").write_bytes((packed_set / "tote.stl").read_bytes())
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


def test_a_scan_gives_its_estimates_and_nothing_is_stored(client, auth, studio, packed_set):
    files, data, n_boxes = _form(packed_set, studio)
    scenes_before = len(studio.store.list_scenes())
    r = client.post("/api/perceive", files=files, data=data, headers=auth)
    assert r.status_code == 200, r.text
    body = r.json()
    names = {f.split("=")[0] for f in data["model"]}
    assert len(body["parts"]) >= 0.8 * n_boxes
    for part in body["parts"]:
        assert part["class"] in names and 0.35 <= part["confidence"] <= 1
        assert np.allclose(np.linalg.det(np.array(part["rotation"])), 1.0, atol=1e-4)
        assert 0.2 < part["translation"][2] < 3.0  # in front of the camera, in metres
        assert part["frame"] == "model -> camera"
    assert body["estimator"] == "rgbd" and body["n_points"] > 10_000
    assert body["total_s"] > 0 and set(body["timings_s"]) and set(body["server_s"])
    assert body["models"] == {n: f"models/{n}.ply" for n in names}
    assert len(studio.store.list_scenes()) == scenes_before  # perceive stores no scene

    strict = client.post(
        "/api/perceive", files=files, data={**data, "min_confidence": "1"}, headers=auth
    )
    assert strict.status_code == 200 and len(strict.json()["parts"]) < len(body["parts"])


@pytest.mark.slow  # builds every model of the set twice over (≈ 15 s)
def test_models_are_built_once_and_reused(client, auth, studio, packed_set):
    files, data, _ = _form(packed_set, studio)
    cache = client.app.state.perception
    form = {**data, "bin_model": "tote.stl:mm"}
    first = client.post("/api/perceive", files=files, data=form, headers=auth)
    assert first.status_code == 200, first.text
    built = cache.builds
    assert built == len(data["model"]) + 1  # the boxes and the tote
    second = client.post("/api/perceive", files=files, data=form, headers=auth)
    assert second.status_code == 200, second.text
    assert cache.builds == built  # the second call built no model
    assert cache.hits >= built and second.json()["cache"]["builds"] == built
    assert second.json()["parts"] == first.json()["parts"]  # and finds the same parts

    # an upload shares the cache: the same models, nothing built
    upload = client.post("/api/scenes", files=files, data=form, headers=auth)
    assert upload.status_code == 201, upload.text
    assert cache.builds == built

    # a model file changed in place is a new entry (its mtime is part of the key)
    mesh_file = studio.data_dir / "models" / data["model"][0].split("=")[1].split(":")[0]
    stat = mesh_file.stat()
    os.utime(mesh_file, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    third = client.post("/api/perceive", files=files, data=form, headers=auth)
    assert third.status_code == 200 and cache.builds == built + 1


def test_bad_inputs_are_refused_with_what_to_fix(client, auth, studio, packed_set):
    files, data, _ = _form(packed_set, studio)
    depth_only = {"file": files["file"]}
    cases = [
        ({"file": ("scan.npz", b"PK")}, data, "one of .ply, .pcd, .png"),
        ({"file": ("depth.png", b"")}, data, "empty"),
        (depth_only, {**data, "intrinsics": "1,2,3"}, "fx,fy,cx,cy"),
        (depth_only, {**data, "depth_scale": "0.001"}, "depth scale"),
        (depth_only, {k: v for k, v in data.items() if k != "depth_scale"}, "depth-scale"),
        (depth_only, {**data, "model": ["box=/etc/passwd"]}, "models folder"),
        (depth_only, {**data, "model": ["box=nothing"]}, "built-in part"),
        (depth_only, {**data, "bin_model": "../token.stl"}, "models folder"),
        (depth_only, {**data, "bin": "box"}, "bin"),
        (depth_only, {**data, "min_confidence": "2"}, "min_confidence"),
        ({"file": ("scan.ply", b"ply\nformat nonsense\n")}, {}, "ply"),
        ({"file": files["file"], "color": ("rgb.png", b"not a png")}, data, "colour"),
    ]
    for case_files, form, words in cases:
        r = client.post("/api/perceive", files=case_files, data=form, headers=auth)
        assert 400 <= r.status_code < 500, (words, r.status_code, r.text)
        assert words.lower() in r.json()["detail"].lower(), (words, r.json()["detail"])
    assert client.post("/api/perceive", files=files, data=data).status_code == 401
    wrong = {"Authorization": "Bearer nope"}
    assert client.post("/api/perceive", files=files, data=data, headers=wrong).status_code == 403
    assert studio.store.list_scenes() == []
