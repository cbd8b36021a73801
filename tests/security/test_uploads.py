"""Hostile uploads against a real `avstudio serve` (issue 13, items 3, 4, 8 and 9).

Each attack is refused with a 4xx and a one-line reason, the studio stays alive and healthy,
its peak memory (VmHWM of the server process) grows by under 200 MB, and no scene is stored.
Positive controls at the end: a real snapshot and a real depth scan still become scenes.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path

import numpy as np
import pytest

import twin
from tests.security.conftest import assert_healthy
from tests.security.hostile_files import (
    GIB,
    bomb_png,
    huge_vertex_ply,
    long_header_ply,
    lying_member,
    with_zero_member,
)
from twin.perception.io import save_cloud_ply, save_depth_png
from twin.sensor import VirtualSensor
from twin.snapshot import Snapshot

MEMORY_SLACK_KB = 200 * 1024  # peak RSS an attack may add to the studio
INTR = "500,500,320,240"


def _memory_kb(studio, field: str = "VmHWM") -> int:
    """The studio server process's peak (VmHWM) or current (VmRSS) resident memory, kB."""
    status = Path(f"/proc/{studio.process.pid}/status").read_text()
    line = next(line for line in status.splitlines() if line.startswith(f"{field}:"))
    return int(line.split()[1])


def _upload(studio, name: str, data: bytes, **form):
    return studio.client.post("/api/scenes", files={"file": (name, data)}, data=form, timeout=120)


def _scene_count(studio) -> int:
    return len(studio.get("/api/scenes"))


@pytest.fixture(scope="module")
def snapshot_blob() -> bytes:
    """A real twin snapshot (two rods), as `env.snapshot().to_bytes()` makes it."""
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="shifting_rod:2")
    env.reset(seed=0)
    return env.snapshot().to_bytes()


@pytest.fixture(scope="module")
def warm(studio, snapshot_blob):
    """Load every parser once (open3d, PIL, perception) so that imports are not counted."""
    for name, data in [
        ("w.ply", b"ply\nformat ascii 1.0\nend_header\n"),
        ("w.png", b"\x89PNG\r\n\x1a\n"),
        ("w.npz", b"PK\x05\x06" + bytes(18)),
    ]:
        res = _upload(studio, name, data, depth_scale="0.001", intrinsics=INTR)
        assert res.status_code == 422, res.text
    return studio


@contextlib.contextmanager
def refused(studio, *, status=(413, 422)):
    """Check around one attack: studio healthy, peak memory within slack, nothing stored."""
    before, peak = _scene_count(studio), _memory_kb(studio)
    yield
    assert_healthy(studio)
    grown = _memory_kb(studio) - peak
    assert grown < MEMORY_SLACK_KB, f"the studio's peak memory grew by {grown / 1024:.0f} MB"
    assert _scene_count(studio) == before, "a refused upload was stored"


def _assert_refused(res, *words: str) -> str:
    assert res.status_code in (413, 422), (res.status_code, res.text)
    detail = res.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail and "Traceback" not in detail
    for word in words:
        assert word in detail, detail
    return detail


def test_a_long_ply_header_line_is_refused_and_the_studio_lives(warm):
    data = long_header_ply()
    assert 1100 < len(data) < 1400
    with refused(warm):
        _assert_refused(_upload(warm, "long.ply", data), "header line is over 1024 bytes")


def test_a_ply_header_declaring_20m_vertices_allocates_nothing(warm):
    data = huge_vertex_ply()
    assert len(data) < 130
    with refused(warm):
        _assert_refused(_upload(warm, "big.ply", data), "20,000,000 points")
        within = huge_vertex_ply(1_000_000)  # under the cap, but the bytes are not there
        _assert_refused(_upload(warm, "short.ply", within + bytes(12)), "holds only")


def test_one_20_mb_text_row_is_refused_before_numpy_tokenizes_it(warm):
    head = long_header_ply(0).split(b"end_header\n")[0] + b"end_header\n"
    data = head + b"0 " * 10_000_000 + b"\n"  # numpy's reader took +280 MB for this row
    with refused(warm):
        _assert_refused(_upload(warm, "wide.ply", data), "row is over 4096 bytes")


def test_an_npz_holding_a_1_gib_zero_array_is_refused_before_it_is_inflated(warm, snapshot_blob):
    data = with_zero_member(snapshot_blob, "mj_state", GIB)
    assert len(data) < 2_000_000  # about 1 MB on the wire
    with refused(warm):
        _assert_refused(_upload(warm, "bomb.npz", data), "mj_state", "MB")
        lie = lying_member(snapshot_blob, "fill_qpos")
        _assert_refused(_upload(warm, "lie.npz", lie), "fill_qpos", "zip entry holds")


def test_a_9000_square_png_is_refused_from_its_header(warm):
    data = bomb_png(9000, 9000)
    assert len(data) < 400_000
    with refused(warm):
        res = _upload(warm, "big.png", data, depth_scale="0.001", intrinsics="900,900,4500,4500")
        _assert_refused(res, "9000×9000", "at most")


def test_a_74_byte_png_claiming_14000_square_is_a_422_not_a_500(warm):
    data = bomb_png(14000, 14000, rows=0)
    assert len(data) < 100
    with refused(warm):
        res = _upload(warm, "ihdr.png", data, depth_scale="0.001", intrinsics="900,900,7000,7000")
        _assert_refused(res, "14000×14000")


def _variant(blob: bytes, **changes) -> bytes:
    snap = Snapshot.from_bytes(blob)
    for key, value in changes.items():
        if key in snap.config:
            snap.config[key] = value
        else:
            setattr(snap, key, value)
    return snap.to_bytes()


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"control_dt": 1e-9}, ["control_dt", "[0.001, 1]"]),
        ({"max_steps": 10**12}, ["max_steps", "[1, 100000]"]),
        ({"pool_size": 100_000}, ["pool_size", "[1, 4096]"]),
        ({"success_reward": float("inf")}, ["success_reward"]),
        ({"fill_qpos": "1-D"}, ["fill_qpos", "2×7"]),
        ({"target": 7}, ["target"]),
    ],
)
def test_absurd_snapshot_configs_are_refused_naming_the_field(warm, snapshot_blob, changes, words):
    if changes.get("fill_qpos") == "1-D":
        changes = {"fill_qpos": Snapshot.from_bytes(snapshot_blob).fill_qpos.ravel()}
    data = _variant(snapshot_blob, **changes)
    with refused(warm):
        _assert_refused(_upload(warm, "absurd.npz", data), *words)


def test_a_snapshot_with_500_part_slots_is_refused(warm, snapshot_blob):
    snap = Snapshot.from_bytes(snapshot_blob)
    snap.config["scene"]["parts"] = ["shifting_rod"] * 500
    for name in ("fill_qpos", "fill_in_bin", "fill_clearance", "fill_grasp"):
        arr = getattr(snap, name)
        setattr(snap, name, np.resize(arr, (500, *arr.shape[1:])))
    with refused(warm):
        _assert_refused(_upload(warm, "slots.npz", snap.to_bytes()), "1..64 part slots")


def test_a_stored_malformed_snapshot_gives_422_for_its_thumbnail_and_session(warm, snapshot_blob):
    snap = Snapshot.from_bytes(snapshot_blob)
    snap.fill_qpos = snap.fill_qpos.ravel()  # 1-D: the thumbnail used to raise IndexError
    with warm.store() as store:  # as if written by an older build: the upload refuses it
        scene_id = store.put_scene(snap.to_bytes(), {"source": "test"})
    res = warm.client.get(f"/api/scenes/{scene_id}/thumbnail.png")
    _assert_refused(res, "fill_qpos")
    body = {"mode": "av", "operator": "ana", "scene_id": scene_id}
    res = warm.client.post("/api/sessions", json=body)
    _assert_refused(res, "fill_qpos")
    assert_healthy(warm)


def test_the_model_field_is_no_file_existence_oracle(warm, tmp_path):
    models = warm.data_dir / "models"
    models.mkdir(exist_ok=True)
    outside = tmp_path / "secret.stl"
    outside.write_bytes(b"solid x\nendsolid x\n")
    os.symlink(outside, models / "link.stl")
    ply = save_cloud_ply(np.random.default_rng(0).uniform(0, 0.1, (50, 3)) + np.array([0, 0, 0.7]))
    sources = [
        "/etc/hostname.stl",
        "/nonexistent.stl",
        "../../../../etc/hostname.stl",
        f"../{outside.name}",
        "link.stl",  # a symlink out of the models folder
        "missing.stl",
        str(outside),
    ]
    details = set()
    with refused(warm):
        for source in sources:
            res = _upload(warm, "scan.ply", ply, model=f"x={source}")
            detail = _assert_refused(res, "models folder")
            shown = re.sub(r"'[^']*'", "'…'", detail)  # the echoed NAME and source
            assert str(warm.data_dir) not in shown and str(tmp_path) not in shown
            details.add(shown)
    assert len(details) == 1, details  # one answer, whether the file exists or not


def test_positive_controls_a_snapshot_and_a_depth_scan_become_scenes(warm, snapshot_blob):
    before = _scene_count(warm)
    res = _upload(warm, "scene.npz", snapshot_blob)
    assert res.status_code == 201, res.text
    scene_id = res.json()["scene_id"]
    png = warm.client.get(f"/api/scenes/{scene_id}/thumbnail.png")
    assert png.status_code == 200 and png.content.startswith(b"\x89PNG")

    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="shifting_rod:4")
    env.reset(seed=2)
    sensor = VirtualSensor(env.scene)
    frame = sensor.capture(env.data, seed=2)
    intr = ",".join(str(v) for v in sensor.camera.intrinsics)
    depth = save_depth_png(frame.depth, 0.0001)
    form = {"depth_scale": "0.0001", "intrinsics": intr, "model": "shifting_rod=builtin"}
    res = _upload(warm, "depth.png", depth, **form)
    assert res.status_code == 201, res.text
    assert res.json()["meta"]["n_estimates"] >= 1
    assert _scene_count(warm) == before + 2
    assert_healthy(warm)
