"""The cloud file parsers: real files read back, and hostile headers refused before allocation."""

from __future__ import annotations

import struct

import numpy as np
import open3d as o3d
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.security.hostile_files import bomb_png
from twin.perception import PerceptionError
from twin.perception.cloud_files import MAX_POINTS, lzf_decompress, parse_cloud
from twin.perception.io import MAX_DEPTH_PIXELS, load_cloud, load_depth, save_cloud_ply

PTS = np.random.default_rng(0).uniform(-0.2, 0.2, (300, 3)) + np.array([0, 0, 0.7])
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _o3d_bytes(tmp_path, suffix: str, **kwargs) -> bytes:
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(PTS))
    cloud.normals = o3d.utility.Vector3dVector(PTS / np.linalg.norm(PTS, axis=1, keepdims=True))
    cloud.colors = o3d.utility.Vector3dVector(np.abs(PTS))
    path = tmp_path / f"scan{suffix}"
    assert o3d.io.write_point_cloud(str(path), cloud, **kwargs)
    return path.read_bytes()


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts"])
@pytest.mark.parametrize("mode", ["binary", "ascii", "compressed"])
def test_files_open3d_writes_read_back(tmp_path, suffix, mode):
    kwargs = {"write_ascii": mode == "ascii", "compressed": mode == "compressed"}
    points = parse_cloud(_o3d_bytes(tmp_path, suffix, **kwargs), suffix, f"scan{suffix}")
    np.testing.assert_allclose(points, PTS, atol=1e-6)


def test_a_mesh_ply_gives_its_vertices_and_skips_the_faces():
    head = (
        "ply\nformat binary_little_endian 1.0\ncomment made by hand\nelement vertex 3\n"
        "property float x\nproperty float y\nproperty float z\nproperty uchar red\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    verts = np.zeros(3, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1")])
    verts["x"], verts["z"] = [0, 1, 2], 0.5
    face = struct.pack("<Biii", 3, 0, 1, 2)
    points = parse_cloud(head.encode() + verts.tobytes() + face, ".ply", "mesh.ply")
    np.testing.assert_allclose(points, [[0, 0, 0.5], [1, 0, 0.5], [2, 0, 0.5]])


def test_a_big_endian_ply_reads_back():
    head = (
        "ply\r\nformat binary_big_endian 1.0\r\nelement vertex 2\r\nproperty double x\r\n"
        "property double y\r\nproperty double z\r\nend_header\r\n"
    )
    body = np.array([[1, 2, 3], [4, 5, 6]], ">f8").tobytes()
    np.testing.assert_array_equal(
        parse_cloud(head.encode() + body, ".ply", "be.ply"), [[1, 2, 3], [4, 5, 6]]
    )


def test_the_header_line_that_aborted_open3d_is_refused():
    line = "comment " + "A" * 1200
    head = f"ply\nformat ascii 1.0\n{line}\nelement vertex 1\nproperty float x\nend_header\n"
    with pytest.raises(PerceptionError, match="header line is over 1024 bytes"):
        load_cloud(head.encode() + b"0 0 0\n", filename="long.ply")


def test_a_header_declaring_20m_vertices_is_refused_before_allocation():
    head = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 20000000\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    with pytest.raises(PerceptionError, match=f"at most {MAX_POINTS:,}"):
        load_cloud(head.encode(), filename="big.ply")
    within = head.replace("20000000", "1000000").encode()
    with pytest.raises(PerceptionError, match="holds only 12 bytes"):
        load_cloud(within + bytes(12), filename="short.ply")
    ascii_head = head.replace("binary_little_endian", "ascii").replace("20000000", "1000")
    with pytest.raises(PerceptionError, match="truncated"):
        load_cloud(ascii_head.encode() + b"0.5 0.5 0.5\n" * 600, filename="short.ply")


BIN = "ply\nformat binary_little_endian 1.0\nelement vertex 1\n"
XYZ = "property float x\nproperty float y\nproperty float z\n"


@pytest.mark.parametrize(
    "header, why",
    [
        (BIN + "property half x\nend_header\n", "not supported"),
        (BIN + "property float x\nend_header\n", "x, y and z"),
        (BIN + "property list uchar float w\n" + XYZ + "end_header\n", "scalars"),
        (BIN + XYZ + XYZ + "end_header\n", "x, y and z"),
        ("ply\nformat utf8 1.0\nelement vertex 1\n" + XYZ + "end_header\n", "format"),
        ("ply\nformat ascii 1.0\nelement vertex -3\nend_header\n", "not a count"),
        ("ply\nformat ascii 1.0\nelement face 2\nend_header\n", "no vertex element"),
        ("ply\nformat ascii 1.0\nelement vertex 1\n", "never ends"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nbogus line\nend_header\n", "is not PLY"),
    ],
)
def test_malformed_ply_headers_are_refused_with_the_reason(header, why):
    with pytest.raises(PerceptionError, match=why):
        parse_cloud(header.encode() + bytes(64), ".ply", "bad.ply")


def test_pcd_counts_are_checked_against_the_bytes():
    head = (
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
        "POINTS {n}\nDATA {mode}\n"
    )
    with pytest.raises(PerceptionError, match=f"at most {MAX_POINTS:,}"):
        parse_cloud(head.format(n=10**9, mode="binary").encode(), ".pcd", "big.pcd")
    with pytest.raises(PerceptionError, match="holds only 24 bytes"):
        parse_cloud(head.format(n=1000, mode="binary").encode() + bytes(24), ".pcd", "short.pcd")
    lie = head.format(n=10, mode="binary_compressed").encode() + struct.pack("<II", 5, 10**8)
    with pytest.raises(PerceptionError, match="do not fit 10 points"):
        parse_cloud(lie + bytes(5), ".pcd", "lie.pcd")
    packed = head.format(n=1000, mode="binary_compressed").encode()
    with pytest.raises(PerceptionError, match="cannot hold 12000 bytes"):
        parse_cloud(packed + struct.pack("<II", 20, 12000) + bytes(20), ".pcd", "ratio.pcd")
    wrong = head.format(n=1, mode="binary").replace("WIDTH 1", "WIDTH 7").encode()
    with pytest.raises(PerceptionError, match="POINTS"):
        parse_cloud(wrong + bytes(12), ".pcd", "wh.pcd")


def test_lzf_overruns_are_refused():
    assert lzf_decompress(b"\x02abc\x20\x02", 6, "x") == b"abcabc"  # literal, then a back reference
    for bad in (b"\x05ab", b"\x20\x05", b"\x02abc\xe0"):
        with pytest.raises(PerceptionError, match="corrupt"):
            lzf_decompress(bad, 6, "x")


def test_a_text_row_over_the_limit_is_refused_before_numpy_reads_it():
    head = f"ply\nformat ascii 1.0\nelement vertex 1\n{XYZ}end_header\n"
    with pytest.raises(PerceptionError, match="row is over 4096 bytes"):
        parse_cloud(head.encode() + b"0 " * 1_000_000 + b"\n", ".ply", "wide.ply")
    with pytest.raises(PerceptionError, match="row is over 4096 bytes"):
        parse_cloud(b"1 2 3\n" + b"4" * 5000, ".xyz", "wide.xyz")


def test_xyz_rows_must_be_numbers():
    with pytest.raises(PerceptionError, match="not numbers"):
        parse_cloud(b"1 2 3\n4 five 6\n", ".xyz", "scan.xyz")
    np.testing.assert_array_equal(
        parse_cloud(b"2\n1 2 3\n4 5 6\n", ".pts", "s.pts"), [[1, 2, 3], [4, 5, 6]]
    )


@FUZZ
@given(st.binary(max_size=400), st.sampled_from([".ply", ".pcd", ".xyz", ".pts"]))
def test_random_bytes_give_points_or_a_perception_error(data, suffix):
    prefix = {".ply": b"ply\nformat ascii 1.0\n", ".pcd": b"FIELDS x y z\n"}.get(suffix, b"")
    try:
        points = parse_cloud(prefix + data, suffix, "fuzz")
    except PerceptionError:
        return
    assert points.ndim == 2 and points.shape[1] == 3 and len(points) <= MAX_POINTS


@FUZZ
@given(st.integers(0, 200), st.binary(min_size=1, max_size=8), st.integers(0, 3))
def test_mutated_valid_files_give_points_or_a_perception_error(at, junk, which):
    base = [save_cloud_ply(PTS[:20]), _ascii_ply(), _pcd_binary(), _pcd_compressed()][which]
    data = base[:at] + junk + base[at + len(junk) :]
    suffix = ".ply" if which < 2 else ".pcd"
    try:
        points = parse_cloud(data, suffix, "fuzz")
    except PerceptionError:
        return
    assert points.shape[1] == 3 and len(points) <= 20


def _ascii_ply() -> bytes:
    rows = "".join(f"{x} {y} {z}\n" for x, y, z in PTS[:20])
    head = "ply\nformat ascii 1.0\nelement vertex 20\n" + XYZ + "end_header\n"
    return head.encode() + rows.encode()


def _pcd_head(mode: str) -> bytes:
    return (
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 20\nHEIGHT 1\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 20\nDATA {mode}\n"
    ).encode()


def _pcd_binary() -> bytes:
    return _pcd_head("binary") + PTS[:20].astype("<f4").tobytes()


def _pcd_compressed() -> bytes:
    raw = np.ascontiguousarray(PTS[:20].T, "<f4").tobytes()  # fields one after another
    literal = b"".join(
        bytes([len(c) - 1]) + c for c in (raw[i : i + 32] for i in range(0, len(raw), 32))
    )
    return _pcd_head("binary_compressed") + struct.pack("<II", len(literal), len(raw)) + literal


def test_the_hand_made_compressed_pcd_reads_back():
    np.testing.assert_allclose(parse_cloud(_pcd_compressed(), ".pcd", "c.pcd"), PTS[:20], atol=1e-6)


# -- depth PNGs ------------------------------------------------------------------------------
def test_a_9000_square_png_is_refused_from_its_header():
    png = bomb_png(9000, 9000)
    assert len(png) < 300_000
    with pytest.raises(PerceptionError, match=f"at most {MAX_DEPTH_PIXELS:,} pixels"):
        load_depth(png, filename="d.png", depth_scale=0.001, intrinsics="500,500,4500,4500")


def test_a_tiny_png_claiming_14000_square_is_refused():
    png = bomb_png(14000, 14000, rows=0)
    assert len(png) < 100
    with pytest.raises(PerceptionError, match="pixels"):
        load_depth(png, filename="d.png", depth_scale=0.001, intrinsics="500,500,7000,7000")
    liar = bomb_png(4000, 4000, rows=0)  # within the cap, but 60 bytes cannot hold it
    with pytest.raises(PerceptionError, match="its header is wrong"):
        load_depth(liar, filename="d.png", depth_scale=0.001, intrinsics="500,500,2000,2000")


def test_a_truncated_png_is_a_perception_error():
    png = bomb_png(64, 48)
    for cut in (20, 40, len(png) - 30):
        with pytest.raises(PerceptionError, match="not a readable PNG"):
            load_depth(png[:cut], filename="d.png", depth_scale=0.001, intrinsics="50,50,32,24")
