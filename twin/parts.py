"""Industrial parts of the twin: collision pieces, visual mesh and the grasp area of each.

A part is a rigid body made of convex collision pieces. The built-in parts are made of MuJoCo
primitives (cylinders and boxes), which collide faster and more exactly than meshes; parts
loaded from STL/OBJ files are split into convex pieces (CoACD) and collide as convex meshes.

Every part declares one :class:`GraspArea` in its own frame: where the TCP of the two-finger
gripper must be, and how it must be turned, for the part to count as grasped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from twin.errors import TwinError

STEEL_DENSITY = 7850.0  # kg/m^3
ALUMINIUM_DENSITY = 2700.0


class PartError(TwinError, ValueError):
    """A part definition or part file cannot be used."""


@dataclass(frozen=True)
class Piece:
    """One convex collision piece of a part, in the part frame.

    ``kind`` is ``cylinder`` (size = radius, half-length along local z), ``box`` (size =
    half-extents) or ``mesh`` (``vertices`` of a convex hull, size unused).
    """

    kind: Literal["cylinder", "box", "mesh"]
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    vertices: np.ndarray | None = None

    def to_trimesh(self) -> trimesh.Trimesh:
        if self.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=self.size[0], height=2 * self.size[1])
        elif self.kind == "box":
            mesh = trimesh.creation.box(extents=2 * np.asarray(self.size))
        else:
            mesh = trimesh.convex.convex_hull(self.vertices)
        transform = trimesh.transformations.quaternion_matrix(self.quat)
        transform[:3, 3] = self.pos
        mesh.apply_transform(transform)
        return mesh


@dataclass(frozen=True)
class GraspArea:
    """Where a grasp of this part succeeds, in the part frame.

    The grasp frame G has its origin at ``center``; its z axis is the gripper's approach
    direction (palm to fingertips), its x axis the direction in which the fingers close, its y
    axis runs along the fingers' width. The TCP may slide along G's y axis by up to
    ``half_length`` (a rod's band between the collars). ``free_axis`` names an axis of G about
    which any rotation is equally good ("y": a rod can be approached from any side around its
    axis; "z": a round hub can be gripped at any yaw). The gripper is symmetric under a 180°
    turn about its own z axis, so that flip is always allowed.
    """

    center: tuple[float, float, float]
    rotation: tuple[tuple[float, ...], ...]  # 3x3, columns are G's x, y, z in the part frame
    half_length: float = 0.0
    free_axis: Literal["y", "z"] | None = None
    position_tolerance: float = 0.01  # m, distance off the allowed segment
    angle_tolerance: float = np.deg2rad(15.0)  # rad

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6):
            raise PartError("grasp area rotation must be a 3x3 orthonormal matrix")
        if np.linalg.det(rot) < 0:
            raise PartError("grasp area rotation must be right-handed (det = +1)")
        if self.half_length < 0 or self.position_tolerance <= 0 or self.angle_tolerance <= 0:
            raise PartError("grasp area half_length must be >= 0 and tolerances > 0")
        if self.free_axis not in (None, "y", "z"):
            raise PartError(
                f"grasp area free_axis must be 'y', 'z' or None, not {self.free_axis!r}"
            )

    @property
    def matrix(self) -> np.ndarray:
        return np.asarray(self.rotation, dtype=float)


@dataclass(frozen=True)
class PartSpec:
    """A part type: its collision pieces, density, grasp area and a visual mesh."""

    name: str
    pieces: tuple[Piece, ...]
    grasp: GraspArea
    density: float = STEEL_DENSITY
    rgba: tuple[float, float, float, float] = (0.62, 0.64, 0.68, 1.0)
    visual: trimesh.Trimesh | None = field(default=None, compare=False, repr=False)

    def mesh(self) -> trimesh.Trimesh:
        """The visual mesh in the part frame (the union of the pieces unless a file gave one)."""
        if self.visual is not None:
            return self.visual.copy()
        return trimesh.util.concatenate([p.to_trimesh() for p in self.pieces])

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the part origin that holds the whole part."""
        return float(np.linalg.norm(self.mesh().vertices, axis=1).max())

    @property
    def main_axis(self) -> np.ndarray:
        """Unit vector of the longest principal extent, in the part frame."""
        verts = self.mesh().vertices
        _, _, vt = np.linalg.svd(verts - verts.mean(axis=0), full_matrices=False)
        return vt[0] / np.linalg.norm(vt[0])


_X_TO_Z = (np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0)  # turns a z-aligned cylinder onto the x axis
_Z_DOWN_ALONG_X = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))  # G.y = part x, G.z = -z


def shifting_rod() -> PartSpec:
    """The benchmark part: a lorry-differential shifting rod, 200 mm long, Ø 18 mm shaft.

    Two Ø 26 mm collars sit 50 mm either side of the middle and a Ø 24 mm fork boss ends one
    side. The grasp area is the band between the collars: the TCP on the rod axis, anywhere
    within ±28 mm of the middle (collar gap minus a finger's half width), fingers closing
    across the shaft, approached from any side around the axis.
    """
    pieces = (
        Piece("cylinder", (0.009, 0.100), quat=_X_TO_Z),
        Piece("cylinder", (0.013, 0.005), pos=(-0.050, 0.0, 0.0), quat=_X_TO_Z),
        Piece("cylinder", (0.013, 0.005), pos=(0.050, 0.0, 0.0), quat=_X_TO_Z),
        Piece("cylinder", (0.012, 0.0125), pos=(0.0875, 0.0, 0.0), quat=_X_TO_Z),
    )
    grasp = GraspArea(
        center=(0.0, 0.0, 0.0),
        rotation=_Z_DOWN_ALONG_X,
        half_length=0.028,
        free_axis="y",
        position_tolerance=0.01,
    )
    return PartSpec("shifting_rod", pieces, grasp, rgba=(0.55, 0.58, 0.62, 1.0))


def flange_disc() -> PartSpec:
    """A flange disc: Ø 100 × 12 mm plate with a Ø 30 × 30 mm hub on its top face.

    The grasp area is the hub: TCP on the hub axis at mid height, gripper approaching along the
    axis onto the plate, any yaw. Upside down (hub underneath) the part cannot be grasped.
    """
    pieces = (
        Piece("cylinder", (0.050, 0.006)),
        Piece("cylinder", (0.015, 0.015), pos=(0.0, 0.0, 0.021)),
    )
    grasp = GraspArea(
        center=(0.0, 0.0, 0.021),
        rotation=((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
        free_axis="z",
        position_tolerance=0.006,
    )
    return PartSpec(
        "flange_disc", pieces, grasp, density=ALUMINIUM_DENSITY, rgba=(0.75, 0.7, 0.5, 1)
    )


def l_bracket() -> PartSpec:
    """An L-bracket of 6 mm sheet: an 80 × 40 mm base and an 80 × 40 mm upright leg.

    The grasp area is the upright leg's top band: fingers closing across the sheet, TCP 10 mm
    below the top edge, anywhere within ±25 mm along the edge, approached from above the edge.
    """
    pieces = (
        Piece("box", (0.020, 0.040, 0.003), pos=(0.0, 0.0, 0.003)),
        Piece("box", (0.003, 0.040, 0.020), pos=(-0.017, 0.0, 0.026)),
    )
    grasp = GraspArea(
        center=(-0.017, 0.0, 0.036),
        rotation=((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
        half_length=0.025,
        position_tolerance=0.008,
    )
    return PartSpec("l_bracket", pieces, grasp, rgba=(0.3, 0.45, 0.7, 1.0))


BUILTIN_PARTS = {"shifting_rod": shifting_rod, "flange_disc": flange_disc, "l_bracket": l_bracket}

_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def load_part_file(
    path: str | Path,
    name: str | None = None,
    *,
    unit: str = "m",
    grasp: GraspArea | None = None,
    density: float = STEEL_DENSITY,
    max_pieces: int = 16,
) -> PartSpec:
    """Load a user part from an STL/OBJ/PLY file.

    The mesh is centred on its centroid. A convex mesh is one collision piece; a concave one
    is split by CoACD into at most ``max_pieces`` convex pieces. If the decomposition fails,
    the convex hull is used instead (a documented fallback: grasp areas inside concavities
    then cannot be reached). Without an explicit ``grasp``, the grasp area defaults to the
    middle 40 % of the longest principal axis, free about that axis, like a rod.
    """
    path = Path(path)
    if unit not in _UNITS:
        raise PartError(f"unknown unit {unit!r}; use one of {sorted(_UNITS)}")
    if not path.is_file():
        raise PartError(f"part file not found: {path}")
    if path.suffix.lower() not in (".stl", ".obj", ".ply"):
        raise PartError(f"unsupported part file type {path.suffix!r} ({path}); use STL, OBJ or PLY")
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for malformed files
        raise PartError(f"cannot read mesh {path}: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) < 4:
        raise PartError(f"{path} holds no usable triangle mesh")
    mesh = loaded.copy()
    mesh.apply_scale(_UNITS[unit])
    if not np.isfinite(mesh.vertices).all():
        raise PartError(f"{path} has non-finite vertex coordinates")
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if not 0.005 <= extent <= 0.6:
        raise PartError(
            f"{path} is {extent:.4f} m across after unit {unit!r}; parts must be 5 mm to 0.6 m "
            "(wrong --unit?)"
        )
    mesh.apply_translation(-mesh.centroid)
    pieces = _convex_pieces(mesh, max_pieces)
    spec_name = name or path.stem
    if grasp is None:
        grasp = _default_grasp(mesh)
    return PartSpec(spec_name, pieces, grasp, density=density, visual=mesh)


def _convex_pieces(mesh: trimesh.Trimesh, max_pieces: int) -> tuple[Piece, ...]:
    hull = mesh.convex_hull
    if mesh.is_volume and hull.volume > 0 and mesh.volume / hull.volume > 0.97:
        return (Piece("mesh", (), vertices=np.asarray(hull.vertices)),)
    try:
        import coacd

        parts = coacd.run_coacd(
            coacd.Mesh(mesh.vertices, mesh.faces), threshold=0.05, max_convex_hull=max_pieces
        )
        pieces = tuple(Piece("mesh", (), vertices=np.asarray(v)) for v, _ in parts if len(v) >= 4)
        if pieces:
            return pieces
    except Exception:  # decomposition is best effort; the hull below is the documented fallback
        pass
    return (Piece("mesh", (), vertices=np.asarray(hull.vertices)),)


def _default_grasp(mesh: trimesh.Trimesh) -> GraspArea:
    verts = mesh.vertices
    _, _, vt = np.linalg.svd(verts - verts.mean(axis=0), full_matrices=False)
    axis = vt[0]
    length = float(np.ptp(verts @ axis))
    other = vt[2]
    rot = np.column_stack([np.cross(axis, other), axis, other])
    return GraspArea(
        center=(0.0, 0.0, 0.0),
        rotation=tuple(map(tuple, rot)),
        half_length=0.2 * length,
        free_axis="y",
    )


def resolve_part(name_or_spec: str | PartSpec) -> PartSpec:
    """A built-in part by name, or the spec itself."""
    if isinstance(name_or_spec, PartSpec):
        return name_or_spec
    try:
        return BUILTIN_PARTS[name_or_spec]()
    except KeyError:
        raise PartError(
            f"unknown part {name_or_spec!r}; built-in parts are {sorted(BUILTIN_PARTS)}, "
            "or load one with twin.parts.load_part_file"
        ) from None
