import numpy as np
import pytest
import trimesh

from twin.gripper import Gripper
from twin.parts import BUILTIN_PARTS, PartError, load_part_file, resolve_part, shifting_rod


def test_shifting_rod_matches_the_benchmark_part():
    rod = shifting_rod()
    extent = np.ptp(rod.mesh().vertices, axis=0)
    assert 0.150 <= extent.max() <= 0.220
    assert 0.015 <= sorted(extent)[1] <= 0.030  # collar diameter
    # the grasp band stays between the collars, leaving room for a finger's half width
    collar_inner_face = 0.050 - 0.005
    assert rod.grasp.half_length + Gripper().finger_width / 2 <= collar_inner_face
    # the fingers close across the shaft: grasp y axis runs along the rod (part x)
    assert np.allclose(rod.grasp.matrix[:, 1], [1, 0, 0])
    assert rod.grasp.free_axis == "y"


@pytest.mark.parametrize("name", sorted(BUILTIN_PARTS))
def test_every_builtin_part_declares_a_reachable_grasp_area(name):
    spec = resolve_part(name)
    centre = np.asarray(spec.grasp.center)
    assert np.linalg.norm(centre) < spec.bounding_radius
    rot = spec.grasp.matrix
    assert np.allclose(rot.T @ rot, np.eye(3)) and np.isclose(np.linalg.det(rot), 1.0)
    opening = Gripper().opening
    # the part's cross-section at the grasp fits between the open fingers
    mesh = spec.mesh()
    local = (mesh.vertices - centre) @ rot
    near = local[np.abs(local[:, 2]) < 0.004]
    if len(near):
        assert np.abs(near[:, 0]).max() < opening / 2


def test_parts_differ_in_character():
    sizes = {n: np.sort(np.ptp(resolve_part(n).mesh().vertices, axis=0)) for n in BUILTIN_PARTS}
    aspect = {n: s[2] / s[0] for n, s in sizes.items()}
    assert aspect["shifting_rod"] > 5  # long and slender
    assert aspect["flange_disc"] < 3  # flat and round
    assert {resolve_part(n).grasp.free_axis for n in BUILTIN_PARTS} == {"y", "z", None}


def test_unknown_part_name_lists_the_known_ones():
    with pytest.raises(PartError, match="shifting_rod"):
        resolve_part("gear_wheel")


def test_convex_part_file_is_one_piece(tmp_path):
    path = tmp_path / "block.stl"
    trimesh.creation.box(extents=(40, 30, 20)).export(path)
    spec = load_part_file(path, unit="mm")
    assert len(spec.pieces) == 1
    assert np.allclose(np.ptp(spec.mesh().vertices, axis=0), (0.04, 0.03, 0.02))
    assert spec.grasp.half_length > 0


def test_concave_part_file_is_split_into_convex_pieces(tmp_path):
    leg_a = trimesh.creation.box(extents=(0.1, 0.02, 0.02))
    leg_b = trimesh.creation.box(extents=(0.02, 0.1, 0.02))
    leg_b.apply_translation((0.04, 0.04, 0.0))
    ell = trimesh.boolean.union([leg_a, leg_b])
    path = tmp_path / "ell.obj"
    ell.export(path)
    spec = load_part_file(path, "ell")
    assert spec.name == "ell"
    assert len(spec.pieces) >= 2
    hull_volume = sum(trimesh.convex.convex_hull(p.vertices).volume for p in spec.pieces)
    assert hull_volume < 1.3 * ell.volume  # far tighter than the single convex hull
    assert ell.convex_hull.volume > 1.5 * ell.volume


def test_part_file_errors_are_clear(tmp_path):
    with pytest.raises(PartError, match="not found"):
        load_part_file(tmp_path / "missing.stl")
    bad = tmp_path / "garbage.stl"
    bad.write_bytes(b"\x00\x01 this is not a mesh" * 3)
    with pytest.raises(PartError, match=r"garbage\.stl"):
        load_part_file(bad)
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(PartError, match="unsupported part file type"):
        load_part_file(text)
    big = tmp_path / "big.stl"
    trimesh.creation.box(extents=(40, 30, 20)).export(big)
    with pytest.raises(PartError, match="wrong --unit"):
        load_part_file(big, unit="m")
    with pytest.raises(PartError, match="unknown unit"):
        load_part_file(big, unit="furlong")
