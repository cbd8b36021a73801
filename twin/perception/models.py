"""Known part models: surface samples with normals, principal frame, symmetries, cached features.

A :class:`PartModel` is built once per part type and kept in a process-wide cache (built-in
parts by name, files by path, modification time and unit). Its frame is the frame the poses
are given in: the built-in part's own frame (as in :mod:`twin.parts`), or the mesh file's
frame for a user model (``spec_offset`` maps it to the centred frame of the physics part).
"""

from __future__ import annotations

import dataclasses
import os
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from twin.parts import BUILTIN_PARTS, PartError, PartSpec, load_part_file
from twin.perception.errors import PerceptionError
from twin.perception.io import unit_scale
from twin.perception.linalg import dot, quat_to_mat
from twin.perception.lookup import NearestLookup
from twin.perception.symmetry import Symmetry, find_symmetry, near_symmetries

MODEL_SUFFIXES = (".stl", ".obj", ".ply")
SAMPLE_SPACING = 0.0025  # m between ICP/score samples
RENDER_SPACING = 0.0015  # m between the samples a hypothesis is rendered from


@dataclass
class PartModel:
    """A part type as the estimator sees it (all in metres, model frame)."""

    name: str
    mesh: trimesh.Trimesh
    points: np.ndarray  # (M, 3) surface samples, SAMPLE_SPACING apart
    normals: np.ndarray  # (M, 3) outward unit normals
    render_points: np.ndarray  # denser samples for rendering hypotheses
    render_normals: np.ndarray
    symmetry: Symmetry
    spec: PartSpec | None = field(default=None, repr=False)
    spec_offset: np.ndarray = field(default_factory=lambda: np.eye(4))  # model → spec frame
    source: tuple | None = None  # (path, units) of a mesh file, for its physics part
    _derived: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.points)

    @cached_property
    def lookup(self) -> NearestLookup:
        """Nearest-sample table on a voxel grid around the part (ICP's correspondences)."""
        return NearestLookup.build(self.points, self.normals, self.tree)

    @cached_property
    def faces(self) -> list[tuple[np.ndarray, float, np.ndarray]]:
        """Large flat faces: (outward normal, offset n·x of the face, in-plane main axis).

        Faces of at least a fifth of the largest face's samples; a rod has none, an
        L-bracket four (both sides of both legs). Flat parts get plane hypotheses from them.
        """
        out = []
        left = np.ones(len(self.points), bool)
        for _ in range(8):
            normal, members = dominant_direction(self.normals[left])
            idx = np.flatnonzero(left)[members]
            if not out and len(idx) < 0.1 * len(self.points):
                break
            if out and len(idx) < 0.075 * max(len(m) for *_, m in out):
                break
            left[idx] = False
            if float(np.mean(dot(self.normals[idx], normal))) < 0.995:
                continue  # a curved band (a disc's rim), not a face
            offsets = self.points[idx] @ normal
            on = idx[np.abs(offsets - np.median(offsets)) < 0.002]
            flat = self.points[on] - self.points[on].mean(axis=0)
            flat -= np.outer(flat @ normal, normal)
            _, _, vt = np.linalg.svd(flat, full_matrices=False)
            out.append((normal, float(np.median(offsets)), vt[0], on))
        return [(n, d, u) for n, d, u, _ in out]

    @cached_property
    def near_symmetries(self) -> np.ndarray:
        """(K, 4, 4) turns that *almost* map the part onto itself (see :mod:`.symmetry`)."""
        axes, _ = self.principal
        return near_symmetries(
            self, self.points, self.normals, self.tree, self.symmetry, axes, self.diameter
        )

    def memo(self, key: str, build: Callable[[], Any]) -> Any:
        """A value derived from this model, built once (hypothesis turns, render samples...).

        The model owns the cache, so callers never write into its attributes.
        """
        value = self._derived.get(key)
        if value is None:
            value = self._derived[key] = build()
        return value

    @cached_property
    def centre(self) -> np.ndarray:
        return self.points.mean(axis=0)

    @cached_property
    def diameter(self) -> float:
        """Largest distance between two points of the part (the ADD-S threshold's base)."""
        hull = self.mesh.convex_hull.vertices
        d = np.linalg.norm(hull[:, None] - hull[None], axis=-1)
        return float(d.max())

    @cached_property
    def principal(self) -> tuple[np.ndarray, np.ndarray]:
        """(3×3 axes as columns, largest extent first; (3,) extents along them)."""
        centred = self.points - self.centre
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        axes = vt.T
        if np.linalg.det(axes) < 0:
            axes[:, 2] *= -1
        extents = np.ptp(centred @ axes, axis=0)
        return axes, extents

    @cached_property
    def fpfh(self):
        """open3d FPFH features of the samples (the baseline estimator's model features)."""
        import open3d as o3d

        cloud = self.o3d_cloud
        return o3d.pipelines.registration.compute_fpfh_feature(
            cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=0.0125, max_nn=100)
        )

    @cached_property
    def o3d_cloud(self):
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        cloud.normals = o3d.utility.Vector3dVector(self.normals)
        return cloud

    def physics_spec(self) -> PartSpec:
        """The physics part (collision pieces) for the twin rebuilt from estimates."""
        if self.spec is None:
            if self.source is None:
                raise PerceptionError(f"model {self.name!r} has no physics part")
            path, units = self.source
            try:  # convex decomposition (CoACD) is slow: done only when a twin needs it
                self.spec = load_part_file(path, self.name, unit=units)
            except PartError as exc:
                raise PerceptionError(str(exc)) from None
        return self.spec


def dominant_direction(normals: np.ndarray, max_deg: float = 15.0, probes: int = 64):
    """(mean unit normal, indices) of the largest bundle of ``normals`` within ``max_deg``."""
    if len(normals) == 0:
        return np.array([0.0, 0.0, 1.0]), np.zeros(0, int)
    step = max(1, len(normals) // probes)
    probe = normals[::step]
    cos = sum(np.outer(probe[:, k], normals[:, k]) for k in range(3)) > np.cos(np.deg2rad(max_deg))
    members = np.flatnonzero(cos[int(np.argmax(cos.sum(axis=1)))])
    mean = normals[members].sum(axis=0)
    mean /= np.linalg.norm(mean) + 1e-12
    members = np.flatnonzero(dot(normals, mean) > np.cos(np.deg2rad(max_deg)))
    return mean, members


_CACHE: OrderedDict[tuple, PartModel] = OrderedDict()
CACHE_SIZE = 64  # models kept; the oldest goes first (a cache must not grow per request)


def _cached(key: tuple, build) -> PartModel:
    model = _CACHE.get(key)
    if model is None:
        model = _CACHE[key] = build()
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    _CACHE.move_to_end(key)
    return model


def get_model(
    source: str | os.PathLike | PartSpec,
    name: str | None = None,
    *,
    units: str = "m",
    label: str | None = None,
) -> PartModel:
    """A cached model: a built-in part name (``shifting_rod``...), a PartSpec or a mesh file.

    ``label`` is how messages name a file (the studio passes ``models/<file>``, so no error
    shows an absolute server path); default: the path as given.
    """
    if isinstance(source, PartSpec):
        return _cached(("spec", id(source)), lambda: _from_spec(source))
    if isinstance(source, str) and source in BUILTIN_PARTS:
        model = _cached(("builtin", source), lambda: _from_spec(BUILTIN_PARTS[source]()))
        return model if name in (None, model.name) else _renamed(model, name)
    path = Path(source)
    shown = label or str(path)
    if not path.is_file():
        if isinstance(source, str) and os.sep not in source and not path.suffix:
            raise PerceptionError(
                f"unknown model {source!r}: not a built-in part "
                f"({', '.join(sorted(BUILTIN_PARTS))}) and no such file; give NAME=FILE for a mesh"
            )
        raise PerceptionError(f"model file not found: {shown}")
    scale = unit_scale(units)
    if path.suffix.lower() not in MODEL_SUFFIXES:
        raise PerceptionError(
            f"unsupported model format {path.suffix!r} ({shown}); use STL, OBJ or PLY"
        )
    key = ("file", str(path.resolve()), path.stat().st_mtime_ns, units, name)
    return _cached(key, lambda: _from_file(path, name or path.stem, units, scale, shown))


def _renamed(model: PartModel, name: str) -> PartModel:
    return dataclasses.replace(model, name=name, _derived={})


def _from_file(path: Path, name: str, units: str, scale: float, shown: str) -> PartModel:
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for malformed files
        why = str(exc).replace(str(path), shown).splitlines()[0][:200] if str(exc) else ""
        raise PerceptionError(
            f"cannot read model mesh {shown}: {why or type(exc).__name__}"
        ) from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) < 4:
        raise PerceptionError(f"{shown} holds no usable triangle mesh")
    mesh = loaded.copy()
    mesh.apply_scale(scale)
    if not np.isfinite(mesh.vertices).all():
        raise PerceptionError(f"model {shown} has non-finite vertex coordinates")
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if not 0.005 <= extent <= 0.6:
        raise PerceptionError(
            f"model {shown} is {extent:.4f} m across with units {units!r}; parts must be 5 mm "
            "to 0.6 m: give the right unit (NAME=FILE:mm on the CLI, units='mm')"
        )
    offset = np.eye(4)
    offset[:3, 3] = -mesh.centroid  # load_part_file centres the physics part on the centroid
    model = _build(name, mesh, None, offset)
    model.source = (str(path), units)
    return model


def _inside(piece, pts: np.ndarray) -> np.ndarray:
    """Which points lie strictly inside a collision piece (cylinder, box or convex mesh)."""
    local = (pts - np.asarray(piece.pos)) @ quat_to_mat(np.asarray(piece.quat, float))
    if piece.kind == "cylinder":
        r, h = piece.size[0], piece.size[1]
        return (np.hypot(local[:, 0], local[:, 1]) < r) & (np.abs(local[:, 2]) < h)
    if piece.kind == "box":
        return np.all(np.abs(local) < np.asarray(piece.size), axis=1)
    hull = trimesh.convex.convex_hull(piece.vertices)
    return np.all(
        local @ hull.face_normals.T
        - np.sum(hull.face_normals * hull.vertices[hull.faces[:, 0]], axis=1)
        < 0,
        axis=1,
    )


def _from_spec(spec: PartSpec) -> PartModel:
    if spec.visual is not None:
        return _build(spec.name, spec.visual.copy(), spec, np.eye(4))
    return _build(spec.name, spec.mesh(), spec, np.eye(4), list(spec.pieces))


def _build(name, mesh, spec, offset, pieces=None) -> PartModel:
    points, normals = _surface_samples(mesh, SAMPLE_SPACING, pieces, seed=0)
    rpoints, rnormals = _surface_samples(mesh, RENDER_SPACING, pieces, seed=1)
    if len(points) < 20:
        raise PerceptionError(f"model {name!r} is too small to perceive ({len(points)} samples)")
    symmetry = find_symmetry(points, SAMPLE_SPACING)
    return PartModel(name, mesh, points, normals, rpoints, rnormals, symmetry, spec, offset)


def _surface_samples(mesh, spacing, pieces, seed) -> tuple[np.ndarray, np.ndarray]:
    """Evenly spaced outer-surface samples (samples inside another piece are dropped)."""
    import open3d as o3d

    count = int(4 * mesh.area / spacing**2) + 100
    pts, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    normals = mesh.face_normals[faces]
    if pieces and len(pieces) > 1:
        # a sample on one piece that lies inside another is an inner, unseen face
        probe = pts + 0.0003 * normals  # just outside: still inside a piece = covered
        keep = ~np.any([_inside(piece, probe) for piece in pieces], axis=0)
        pts, normals = pts[keep], normals[keep]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    cloud = cloud.voxel_down_sample(spacing)
    n = np.asarray(cloud.normals)
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    return np.asarray(cloud.points), n
