"""A virtual depth camera for the twin: pinhole ray casting with a realistic noise model.

The camera renders the twin's bin without OpenGL: every geom of the MuJoCo scene except the
gripper becomes a triangle mesh in an ``open3d`` ray-casting scene, and one ray per pixel
gives the z-depth. Camera frame convention (OpenCV): x right, y down, z forward (the viewing
direction); ``DepthCamera.pose`` maps camera coordinates to world (= bin) coordinates.

Noise (:class:`NoiseModel`, the defaults are an industrial stereo camera at ~0.75 m):

- depth noise along the ray, Gaussian with ``sigma = base + quadratic × z²`` (≈ 0.7 mm at
  0.75 m): stereo depth error grows with the square of the distance;
- dropouts at grazing angles: a pixel whose surface is seen at an incidence angle between
  ``grazing_deg[0]`` and ``grazing_deg[1]`` is lost with a probability rising linearly from 0
  to 1 (and always lost beyond);
- dropouts at depth edges: pixels next to a depth jump larger than ``edge_jump`` (the mixed
  pixels of real sensors) are lost with probability ``edge_dropout``.

Lost pixels have depth 0. A :class:`DepthFrame` carries the depth image, the noiseless label
image (which part slot, floor or wall each pixel shows), the ground-truth part poses and each
part's visible fraction (pixels seen in the scene / pixels it would show alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from twin.scene import FLOOR, GRIPPER, PART, Scene

LABEL_NONE, LABEL_FLOOR, LABEL_WALL = -1, -2, -3


@dataclass(frozen=True)
class DepthCamera:
    """A pinhole depth camera: image size, intrinsics (pixels) and pose (camera → world)."""

    width: int = 1024
    height: int = 768
    fx: float = 900.0
    fy: float = 900.0
    cx: float | None = None  # default: image centre
    cy: float | None = None
    pose: np.ndarray = field(default_factory=lambda: DepthCamera.overhead_pose(0.75))

    def __post_init__(self) -> None:
        if self.cx is None:
            object.__setattr__(self, "cx", (self.width - 1) / 2)
        if self.cy is None:
            object.__setattr__(self, "cy", (self.height - 1) / 2)
        pose = np.asarray(self.pose, dtype=float)
        if pose.shape != (4, 4) or not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), 1e-6):
            raise ValueError("camera pose must be a 4x4 rigid transform (camera -> world)")
        object.__setattr__(self, "pose", pose)
        if not (self.width > 0 and self.height > 0 and self.fx > 0 and self.fy > 0):
            raise ValueError("camera width, height, fx and fy must be > 0")

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels."""
        return (float(self.fx), float(self.fy), float(self.cx), float(self.cy))

    @property
    def matrix(self) -> np.ndarray:
        """The 3×3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @staticmethod
    def overhead_pose(height: float, xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Camera ``height`` m above the bin floor looking straight down, image x = bin x."""
        pose = np.eye(4)
        pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
        pose[:3, 3] = (xy[0], xy[1], height)
        return pose

    @staticmethod
    def looking_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
        """Pose of a camera at ``eye`` looking at ``target`` (a scan pose of a wrist camera)."""
        eye, target = np.asarray(eye, float), np.asarray(target, float)
        z = target - eye
        z /= np.linalg.norm(z)
        x = np.cross(z, np.asarray(up, float))
        if np.linalg.norm(x) < 1e-6:
            x = np.cross(z, [1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        pose[:3, 3] = eye
        return pose

    def rays(self) -> np.ndarray:
        """(H·W, 6) rays in world coordinates: origin, direction with unit z-depth."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        d = np.stack(
            [(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u, float)], -1
        ).reshape(-1, 3)
        rot, origin = self.pose[:3, :3], self.pose[:3, 3]
        out = np.empty((d.shape[0], 6), np.float32)
        out[:, :3] = origin
        out[:, 3:] = d @ rot.T
        return out


@dataclass(frozen=True)
class NoiseModel:
    """Depth noise and dropouts (see the module docstring); ``NoiseModel.none()`` is exact."""

    sigma_base: float = 0.00025  # m
    sigma_quadratic: float = 0.0008  # m per m² of depth
    grazing_deg: tuple[float, float] = (72.0, 84.0)
    edge_jump: float = 0.008  # m
    edge_dropout: float = 0.5

    @classmethod
    def none(cls) -> NoiseModel:
        return cls(0.0, 0.0, (90.0, 90.0), np.inf, 0.0)

    def sigma(self, depth: np.ndarray) -> np.ndarray:
        return self.sigma_base + self.sigma_quadratic * depth**2


@dataclass
class DepthFrame:
    """One capture: depth image (m, 0 = no return), labels, camera and ground truth."""

    depth: np.ndarray  # (H, W) float32 z-depth
    labels: np.ndarray  # (H, W) int16: part slot >= 0, LABEL_FLOOR, LABEL_WALL, LABEL_NONE
    camera: DepthCamera
    part_names: list[str]  # per slot
    part_poses: np.ndarray  # (n_parts, 4, 4) true part → world transforms
    in_bin: np.ndarray  # (n_parts,) bool
    visible_fraction: np.ndarray  # (n_parts,) pixels seen / pixels seen alone (0 outside)

    def points(self, frame: str = "world", region: tuple | None = None) -> np.ndarray:
        """Valid pixels as an (N, 3) float32 cloud in the ``world`` or ``camera`` frame.

        ``region`` = ((xmin, ymin, zmin), (xmax, ymax, zmax)) keeps world points inside that box.
        """
        pts, _ = self.points_and_pixels(frame, region)
        return pts

    def points_and_pixels(self, frame: str = "world", region: tuple | None = None):
        """Like :meth:`points`, plus the flat pixel index of each point."""
        if frame not in ("world", "camera"):
            raise ValueError(f"frame must be 'world' or 'camera', not {frame!r}")
        cam = self.camera
        flat = np.flatnonzero(self.depth.ravel() > 0)
        z = self.depth.ravel()[flat].astype(float)
        v, u = np.divmod(flat, cam.width)
        pc = np.column_stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z])
        pw = pc @ cam.pose[:3, :3].T + cam.pose[:3, 3]
        if region is not None:
            lo, hi = np.asarray(region[0]), np.asarray(region[1])
            keep = np.all((pw >= lo) & (pw <= hi), axis=1)
            pc, pw, flat = pc[keep], pw[keep], flat[keep]
        return (pw if frame == "world" else pc).astype(np.float32), flat


def slc_region(scene: Scene, margin: float = 0.01) -> tuple:
    """World box of the SLC area: the bin's outer footprint, from below its floor to its rim."""
    klt = scene.config.carrier
    ox, oy = klt.outer_length / 2 + margin, klt.outer_width / 2 + margin
    return ((-ox, -oy, -klt.floor_thickness - margin), (ox, oy, klt.inner_height + 0.2))


class VirtualSensor:
    """Renders depth frames of a twin scene with a :class:`DepthCamera` and a :class:`NoiseModel`.

    The triangle meshes of the geoms are made once per scene; each :meth:`capture` poses them
    at the current ``data.qpos`` (it runs ``mj_kinematics``, which changes nothing else).
    """

    def __init__(
        self, scene: Scene, camera: DepthCamera | None = None, noise: NoiseModel | None = None
    ) -> None:
        self.scene = scene
        self.camera = camera or DepthCamera()
        self.noise = noise if noise is not None else NoiseModel()
        self._geoms = [g for g in range(scene.model.ngeom) if scene.geom_category[g] != GRIPPER]
        self._local = {g: _geom_mesh(scene.model, g) for g in self._geoms}
        self._rays = self.camera.rays()

    def capture(
        self, data: mujoco.MjData, seed: int | None = 0, *, with_visibility: bool = True
    ) -> DepthFrame:
        import open3d as o3d

        scene, cam = self.scene, self.camera
        mujoco.mj_kinematics(scene.model, data)  # poses from qpos (a reset leaves them stale)
        rc = o3d.t.geometry.RaycastingScene()
        label_of = []
        part_geoms: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        for g in self._geoms:
            verts, tris = self._local[g]
            world = verts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
            rc.add_triangles(
                o3d.core.Tensor(world.astype(np.float32)), o3d.core.Tensor(tris.astype(np.uint32))
            )
            cat = scene.geom_category[g]
            if cat == PART:
                slot = int(scene.geom_part[g])
                label_of.append(slot)
                part_geoms.setdefault(slot, []).append((world, tris))
            else:
                label_of.append(LABEL_FLOOR if cat == FLOOR else LABEL_WALL)
        hit = rc.cast_rays(o3d.core.Tensor(self._rays), nthreads=0)
        t = hit["t_hit"].numpy()
        gid = hit["geometry_ids"].numpy()
        normals = hit["primitive_normals"].numpy()
        ok = np.isfinite(t)
        labels = np.full(t.shape, LABEL_NONE, np.int16)
        labels[ok] = np.asarray(label_of, np.int16)[gid[ok]]
        depth = np.where(ok, t, 0.0).astype(np.float32)  # unit-z rays: t is the z-depth
        clean = depth.reshape(cam.height, cam.width).copy()
        depth = self._add_noise(clean, normals, ok, np.random.default_rng(seed))
        labels = labels.reshape(cam.height, cam.width)
        n = scene.n_parts
        poses = np.tile(np.eye(4), (n, 1, 1))
        for i, body in enumerate(scene.part_body):
            poses[i, :3, :3] = data.xmat[body].reshape(3, 3)
            poses[i, :3, 3] = data.xpos[body]
        klt = scene.config.carrier
        hx, hy = klt.half_inner
        in_bin = (
            (np.abs(poses[:, 0, 3]) < hx)
            & (np.abs(poses[:, 1, 3]) < hy)
            & (poses[:, 2, 3] > -0.01)
            & (poses[:, 2, 3] < klt.inner_height)
        )
        visible = np.zeros(n)
        if with_visibility:
            visible = self._visibility(labels, part_geoms, in_bin)
        return DepthFrame(
            depth,
            labels,
            cam,
            [s.name for s in scene.specs],
            poses,
            in_bin,
            visible,
        )

    def _add_noise(self, depth, normals, ok, rng) -> np.ndarray:
        noise = self.noise
        h, w = depth.shape
        out = depth.copy()
        valid = depth > 0
        if noise.sigma_base > 0 or noise.sigma_quadratic > 0:
            out[valid] += rng.normal(size=int(valid.sum())) * noise.sigma(out[valid])
        lo, hi = np.deg2rad(noise.grazing_deg)
        if lo < np.pi / 2:
            dirs = self._rays[:, 3:]
            cos = np.abs(np.einsum("ij,ij->i", normals, dirs)) / np.linalg.norm(dirs, axis=1)
            angle = np.arccos(np.clip(cos, 0.0, 1.0)).reshape(h, w)
            p_drop = np.clip((angle - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
            out[valid & (rng.random((h, w)) < p_drop)] = 0.0
        if np.isfinite(noise.edge_jump) and noise.edge_dropout > 0:
            d = np.where(valid, depth, np.inf)
            edge = np.zeros((h, w), bool)
            with np.errstate(invalid="ignore"):
                jump_v = np.abs(np.diff(d, axis=0)) > noise.edge_jump  # inf - inf: no edge
                jump_u = np.abs(np.diff(d, axis=1)) > noise.edge_jump
            edge[1:] |= jump_v
            edge[:-1] |= jump_v
            edge[:, 1:] |= jump_u
            edge[:, :-1] |= jump_u
            out[edge & valid & (rng.random((h, w)) < noise.edge_dropout)] = 0.0
        return out

    def _visibility(self, labels, part_geoms, in_bin) -> np.ndarray:
        """Per part: pixels it shows in the scene / pixels it would show alone."""
        import open3d as o3d

        cam = self.camera
        world_to_cam = np.linalg.inv(cam.pose)
        counts = np.bincount(labels[labels >= 0].ravel(), minlength=len(in_bin))
        out = np.zeros(len(in_bin))
        for slot, pieces in part_geoms.items():
            if not in_bin[slot]:
                continue
            verts = np.concatenate([v for v, _ in pieces])
            pc = verts @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
            if (pc[:, 2] <= 0).any():
                continue
            u = pc[:, 0] / pc[:, 2] * cam.fx + cam.cx
            v = pc[:, 1] / pc[:, 2] * cam.fy + cam.cy
            u0, u1 = max(int(u.min()) - 1, 0), min(int(u.max()) + 2, cam.width)
            v0, v1 = max(int(v.min()) - 1, 0), min(int(v.max()) + 2, cam.height)
            if u0 >= u1 or v0 >= v1:
                continue
            rc = o3d.t.geometry.RaycastingScene()
            for world, tris in pieces:
                rc.add_triangles(
                    o3d.core.Tensor(world.astype(np.float32)),
                    o3d.core.Tensor(tris.astype(np.uint32)),
                )
            idx = (np.arange(v0, v1)[:, None] * cam.width + np.arange(u0, u1)[None, :]).ravel()
            hit = rc.cast_rays(o3d.core.Tensor(self._rays[idx]), nthreads=0)
            alone = int(np.isfinite(hit["t_hit"].numpy()).sum())
            out[slot] = counts[slot] / alone if alone else 0.0
        return out


def _geom_mesh(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (geom frame) and triangles of one geom."""
    import trimesh

    kind, size = model.geom_type[g], model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size)
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=48)
    elif kind == mujoco.mjtGeom.mjGEOM_PLANE:
        sx, sy = (size[0] or 5.0), (size[1] or 5.0)
        verts = np.array([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0]], float)
        return verts, np.array([[0, 1, 2], [0, 2, 3]])
    elif kind == mujoco.mjtGeom.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        return model.mesh_vert[va : va + vn].astype(float), model.mesh_face[fa : fa + fn].copy()
    elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0])
    else:
        raise ValueError(f"the depth sensor cannot render geom type {kind}")
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
