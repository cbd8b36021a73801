"""Finding the container in the scan: ``--bin auto``, ``--bin-model tote.stl``, ``--roi``.

Whatever holds the parts is found from its *walls*, not from large planes: the level tops of
tightly packed parts form one flat patch wider than any part, and removing large planes
deletes them. So:

1. **up**: the dominant normal bundle of the scan (tops, rims, ground and floor all face up);
2. **walls**: points whose normals are horizontal; their directions (mod 90°) give the
   container's orientation, and along each of the four inward directions the outermost
   strong peak of wall points is an inner wall: together, the opening;
3. **floor**: only the lowest horizontal level inside, and only within 22 mm of the ground
   around the container (when that is seen), is floor; a dark floor that returns no depth
   leaves nothing to remove. A flat patch inside the walls above that is content, never bin.

Content = inside the opening (less a margin), above the floor, below the rim + 15 cm.
``--bin-model`` registers a container mesh (initialised from the same wall fit) and removes
what lies on its surface or outside it; ``--roi`` crops to a pixel rectangle or a box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.perception.errors import PerceptionError
from twin.perception.linalg import dot, transform
from twin.perception.models import dominant_direction

FLOOR_ABOVE_GROUND = 0.022  # m: a KLT's floor is 17.5 mm thick; a part top lies higher


@dataclass(frozen=True)
class ContainerFit:
    """A container's opening in the camera frame: ``pose`` maps the container frame (origin
    at the centre of the opening on the ground/floor level, z up) to the camera."""

    pose: np.ndarray
    half_inner: tuple[float, float]
    floor: float | None  # height of the floor (container frame z), None: not seen
    rim: float  # height of the rim

    def content(self, points: np.ndarray, *, wall_margin: float = 0.004) -> np.ndarray:
        """Mask of camera-frame points inside the opening, off floor and walls."""
        inv = np.linalg.inv(self.pose)
        local = transform(points, inv[:3, :3], inv[:3, 3])
        hx, hy = self.half_inner
        keep = (np.abs(local[:, 0]) < hx - wall_margin) & (np.abs(local[:, 1]) < hy - wall_margin)
        keep &= local[:, 2] < self.rim + 0.15
        if self.floor is not None:
            keep &= local[:, 2] > self.floor + 0.0028
        return keep


def _normals(points: np.ndarray, k: int = 12) -> np.ndarray:
    from scipy.spatial import cKDTree

    _, idx = cKDTree(points).query(points, k=min(k, len(points)))
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    n = vecs[:, :, 0]
    n[np.einsum("ij,ij->i", n, points) > 0] *= -1  # towards the camera at the origin
    return n


def _voxel(points: np.ndarray, size: float) -> np.ndarray:
    ijk = np.floor(points / size).astype(np.int64)
    ijk -= ijk.min(axis=0)
    span = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]
    _, first = np.unique(key, return_index=True)
    return points[np.sort(first)]


def _outer_peak(values: np.ndarray, bin_size: float = 0.004, strength: float = 0.3) -> float:
    """The outermost (largest) histogram peak with at least ``strength`` × the largest."""
    if len(values) == 0:
        raise PerceptionError("no container wall found in the scan (try --roi or --bin-model)")
    lo = values.min()
    counts = np.bincount(((values - lo) / bin_size).astype(int))
    smooth = np.convolve(np.pad(counts, 1), np.ones(3), "valid")  # len(counts), even if < 3
    strong = np.flatnonzero(smooth >= strength * smooth.max())
    run = [int(strong[-1])]  # the outermost run of strong bins; the wall is its densest bin
    while len(run) < len(strong) and strong[-len(run) - 1] == run[-1] - 1:
        run.append(int(strong[-len(run) - 1]))
    peak = max(run, key=lambda i: counts[i])
    return float(lo + (peak + 0.5) * bin_size)


def find_container(points: np.ndarray, *, voxel: float = 0.007) -> ContainerFit:
    """The container's opening from its walls (see the module docstring)."""
    pts = _voxel(points, voxel)
    if len(pts) < 200:
        raise PerceptionError("too few points to find the container (try --roi)")
    normals = _normals(pts)
    up, _ = dominant_direction(normals, max_deg=20.0)  # normals face the camera: up = towards it
    s = dot(pts, up)  # height along up (grows towards the camera)
    # orientation: wall normals (horizontal) folded mod 90°
    a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    wall = np.abs(dot(normals, up)) < 0.25
    if wall.sum() < 50:
        raise PerceptionError("no container wall found in the scan (try --roi or --bin-model)")
    ang = np.arctan2(dot(normals[wall], b), dot(normals[wall], a))
    folded = np.mod(ang, np.pi / 2) * 4  # 4θ: the four wall directions coincide
    theta = np.arctan2(np.sin(folded).sum(), np.cos(folded).sum()) / 4
    ex = np.cos(theta) * a + np.sin(theta) * b
    ey = np.cross(up, ex)
    wp, wn = pts[wall], normals[wall]
    guess = np.median(pts, axis=0)
    bounds = []
    for axis in (ex, ey):
        c = float(guess @ axis)
        pos, facing = dot(wp, axis) - c, dot(wn, axis)
        plus = _outer_peak(pos[(facing < -0.7) & (pos > 0)])  # an inner wall faces inward
        minus = -_outer_peak(-pos[(facing > 0.7) & (pos < 0)])
        bounds.append((minus + c, plus + c))
    (x0, x1), (y0, y1) = bounds
    hx, hy = (x1 - x0) / 2, (y1 - y0) / 2
    if min(hx, hy) < 0.03:
        raise PerceptionError("the container found is under 6 cm wide: no opening (try --roi)")
    centre = ((x0 + x1) / 2) * ex + ((y0 + y1) / 2) * ey
    lx, ly = dot(pts, ex) - centre @ ex, dot(pts, ey) - centre @ ey
    inside = (np.abs(lx) < hx - 0.01) & (np.abs(ly) < hy - 0.01)
    around = (np.abs(lx) < hx + 0.04) & (np.abs(ly) < hy + 0.04)
    flat = np.abs(dot(normals, up)) > 0.9
    opening = (np.abs(lx) < hx) & (np.abs(ly) < hy)
    rim_pts = s[around & ~opening]  # walls' tops are the highest points around the opening
    ground_pts = s[~around & flat]
    ground = float(np.median(ground_pts)) if len(ground_pts) > 100 else None
    floor = None
    if (inside & flat).any() and ground is not None:
        lowest = float(np.percentile(s[inside & flat], 2))
        if lowest < ground + FLOOR_ABOVE_GROUND:
            floor = lowest
    inner = s[inside] if inside.any() else s
    base = ground if ground is not None else float(inner.min())
    rim = float(np.percentile(rim_pts, 97)) if len(rim_pts) else float(np.percentile(inner, 99))
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([ex, ey, up])
    pose[:3, 3] = centre - (centre @ up) * up + base * up
    return ContainerFit(pose, (hx, hy), None if floor is None else floor - base, rim - base)


@dataclass(frozen=True)
class ContainerModel:
    """A known container's mesh (its frame: origin at the centre of the inner floor, z up)."""

    points: np.ndarray  # surface samples, m
    lo: np.ndarray  # bounding box of the mesh
    hi: np.ndarray

    @classmethod
    def from_file(cls, path, units: str = "m") -> ContainerModel:
        import trimesh

        from twin.perception.io import unit_scale

        try:
            mesh = trimesh.load(path, force="mesh")
        except Exception as exc:  # trimesh raises many types for malformed files
            raise PerceptionError(f"cannot read the container mesh {path}: {exc}") from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) < 4:
            raise PerceptionError(f"{path} holds no usable triangle mesh")
        mesh.apply_scale(unit_scale(units))
        extent = float(np.ptp(mesh.vertices, axis=0).max())
        if not 0.05 <= extent <= 3.0:
            raise PerceptionError(
                f"container mesh {path} is {extent:.3f} m across: give its unit (--bin-model "
                "FILE:mm)"
            )
        pts, _ = trimesh.sample.sample_surface_even(mesh, 40000, seed=0)
        return cls(_voxel(np.asarray(pts), 0.004), mesh.bounds[0], mesh.bounds[1])

    def register(self, points: np.ndarray, fit: ContainerFit) -> np.ndarray:
        """Container → camera pose: the wall fit's pose, refined by ICP (four yaw turns)."""
        import open3d as o3d

        scene = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(_voxel(points, 0.004)))
        model = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        best, best_fit = fit.pose, -1.0
        floor_shift = np.eye(4)
        floor_shift[2, 3] = -self.lo[2]  # the mesh's bottom on the ground
        for k in range(4):
            turn = np.eye(4)
            c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
            turn[:2, :2] = [[c, -s], [s, c]]
            init = fit.pose @ floor_shift @ turn
            reg = o3d.pipelines.registration.registration_icp(
                model,
                scene,
                0.01,
                init,
                o3d.pipelines.registration.TransformationEstimationPointToPoint(),
                o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30),
            )
            if reg.fitness > best_fit:
                best, best_fit = np.asarray(reg.transformation), reg.fitness
        return best

    def content(self, points: np.ndarray, pose: np.ndarray, tol: float = 0.008) -> np.ndarray:
        """Points inside the container's footprint, off its surface, below its top + 15 cm."""
        from scipy.spatial import cKDTree

        inv = np.linalg.inv(pose)
        local = transform(points, inv[:3, :3], inv[:3, 3])
        keep = np.all((local[:, :2] > self.lo[:2]) & (local[:, :2] < self.hi[:2]), axis=1)
        keep &= (local[:, 2] > self.lo[2]) & (local[:, 2] < self.hi[2] + 0.15)
        idx = np.flatnonzero(keep)
        dist, _ = cKDTree(self.points).query(local[idx], k=1, distance_upper_bound=tol)
        keep[idx[np.isfinite(dist)]] = False
        return keep


def crop_roi(points: np.ndarray, roi, intrinsics=None) -> np.ndarray:
    """Mask of points in ``roi``: 4 numbers = a pixel rectangle u0,v0,u1,v1 (needs
    intrinsics), 6 = a camera-frame box xmin,ymin,zmin,xmax,ymax,zmax in metres."""
    vals = [float(v) for v in (roi.split(",") if isinstance(roi, str) else roi)]
    if len(vals) == 4:
        if intrinsics is None:
            raise PerceptionError("a pixel --roi u0,v0,u1,v1 needs a depth image or --intrinsics")
        u = points[:, 0] / points[:, 2] * intrinsics.fx + intrinsics.cx
        v = points[:, 1] / points[:, 2] * intrinsics.fy + intrinsics.cy
        return (u >= vals[0]) & (v >= vals[1]) & (u < vals[2]) & (v < vals[3])
    if len(vals) == 6:
        lo, hi = np.array(vals[:3]), np.array(vals[3:])
        return np.all((points >= lo) & (points <= hi), axis=1)
    raise PerceptionError(
        f"--roi takes 4 numbers (pixels u0,v0,u1,v1) or 6 (camera-frame box in m), got {roi!r}"
    )
