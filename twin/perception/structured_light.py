"""A structured-light depth camera for the twin: what such sensors lose and distort.

Built on the twin's ray-cast sensor (:class:`twin.sensor.VirtualSensor`, run noiseless for
the true surface and labels), then, per pixel:

- **no depth on dark or specular surfaces**: the projected pattern is not seen back on a
  surface of low albedo (the tote's dark floor) or where a glossy surface mirrors the
  projector away (near-normal incidence on a specular part);
- **grazing angles**: returns vanish between 65° and 80° of incidence;
- **projector shadows**: the projector sits ``baseline`` m beside the camera (+x); a surface
  point the projector cannot see (behind a box edge, from the projector) has no depth;
- **flying pixels**: pixels at a depth jump take a depth between the two sides;
- **noise and quantization**: Gaussian noise growing with z², depth rounded to the
  disparity step (∝ z²) and to the PNG unit.

The colour image (aligned with depth, same intrinsics) shades each part's own colour by the
surface normal, with sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.scene import Scene
from twin.sensor import LABEL_FLOOR, LABEL_NONE, DepthCamera, DepthFrame, NoiseModel, VirtualSensor


@dataclass(frozen=True)
class StructuredLight:
    baseline: float = 0.08  # m, projector to camera along +x
    grazing_deg: tuple[float, float] = (65.0, 80.0)
    sigma_base: float = 0.0003  # m
    sigma_quadratic: float = 0.0012  # m per m²
    disparity_step: float = 0.0004  # m of depth per quantum at 1 m (scales with z²)
    flying_fraction: float = 0.6  # of edge pixels that take a mixed depth
    dark_floor: bool = True  # the tote's floor returns no depth
    specular_labels: tuple[int, ...] = ()  # part slots with a glossy surface
    part_colours: dict[int, tuple[int, int, int]] = field(default_factory=dict)


def camera_640(height: float = 0.75) -> DepthCamera:
    """A 640×480 structured-light camera ``height`` m above the floor, looking down."""
    return DepthCamera(640, 480, 570.0, 570.0, pose=DepthCamera.overhead_pose(height))


class StructuredLightSensor:
    """``capture(data, seed) -> (DepthFrame, rgb)`` with structured-light behaviour."""

    def __init__(
        self, scene: Scene, camera: DepthCamera | None = None, sl: StructuredLight | None = None
    ):
        self.scene = scene
        self.sl = sl or StructuredLight()
        self.base = VirtualSensor(scene, camera or camera_640(), NoiseModel.none())
        self.camera = self.base.camera

    def capture(self, data, seed: int | None = 0) -> tuple[DepthFrame, np.ndarray]:
        frame = self.base.capture(data, seed)
        rng = np.random.default_rng(seed)
        clean = frame.depth.astype(np.float64)
        labels = frame.labels
        normals = _normals(clean, self.camera)
        depth = clean.copy()
        valid = clean > 0
        sl = self.sl
        # incidence angle between the viewing ray and the surface
        h, w = clean.shape
        cam = self.camera
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones((h, w))], -1)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        cos = np.abs(np.sum(rays * normals, axis=-1))
        angle = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
        lo, hi = sl.grazing_deg
        p_drop = np.clip((angle - lo) / (hi - lo), 0.0, 1.0)
        lost = rng.random((h, w)) < p_drop
        if sl.dark_floor:  # the tote's floor (inside its walls), not the ground around it
            world = rays / rays[..., 2:3] * clean[..., None] @ cam.pose[:3, :3].T + cam.pose[:3, 3]
            hx, hy = self.scene.config.carrier.half_inner
            inside = (np.abs(world[..., 0]) < hx) & (np.abs(world[..., 1]) < hy)
            lost |= (labels == LABEL_FLOOR) & inside
        for slot in sl.specular_labels:
            lost |= (labels == slot) & (angle < 12.0) & (rng.random((h, w)) < 0.6)
        lost |= self._shadowed(clean, valid)
        # flying pixels: at a depth jump, a pixel takes a depth between its two sides
        pad = np.pad(clean, 1, mode="edge")
        neigh = np.stack([pad[1:-1, :-2], pad[1:-1, 2:], pad[:-2, 1:-1], pad[2:, 1:-1]])
        far = neigh.max(axis=0)
        jump = valid & (far - clean > 0.01) & (neigh.min(axis=0) > 0)
        fly = jump & (rng.random((h, w)) < sl.flying_fraction)
        mix = rng.uniform(0.1, 0.9, (h, w))
        depth = np.where(fly, clean + mix * (far - clean), depth)
        # noise, disparity quantization
        sigma = sl.sigma_base + sl.sigma_quadratic * depth**2
        depth = depth + rng.normal(size=(h, w)) * sigma
        step = sl.disparity_step * depth**2
        depth = np.where(step > 0, np.round(depth / np.maximum(step, 1e-9)) * step, depth)
        depth[~valid | lost] = 0.0
        out = DepthFrame(
            depth.astype(np.float32),
            labels,
            cam,
            frame.part_names,
            frame.part_poses,
            frame.in_bin,
            frame.visible_fraction,
        )
        return out, self._colour(labels, normals, rays, rng)

    def _shadowed(self, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Pixels whose surface point the projector (``baseline`` along +x) cannot see."""
        cam = self.camera
        h, w = depth.shape
        flat = np.flatnonzero(valid.ravel())
        z = depth.ravel()[flat]
        vv, uu = np.divmod(flat, w)
        x = (uu - cam.cx) / cam.fx * z - self.sl.baseline  # in the projector's frame
        y = (vv - cam.cy) / cam.fy * z
        pu = np.round(x / z * cam.fx + cam.cx).astype(np.int64)
        pv = np.round(y / z * cam.fy + cam.cy).astype(np.int64)
        inside = (pu >= 0) & (pu < w) & (pv >= 0) & (pv < h)
        key = np.where(inside, pv * w + pu, 0)
        nearest = np.full(h * w, np.inf)
        np.minimum.at(nearest, key[inside], z[inside])
        # a projector pixel lights the nearest surface only; allow for the pixel footprint
        shadow = inside & (z > nearest[key] + 0.004 + 0.01 * z)
        out = np.zeros(h * w, bool)
        out[flat[shadow]] = True
        return out.reshape(h, w)

    def _colour(self, labels, normals, rays, rng) -> np.ndarray:
        h, w = labels.shape
        base = np.zeros((h, w, 3))
        base[:] = (60, 62, 66)  # background
        base[labels == LABEL_FLOOR] = (25, 25, 28)  # the dark tote floor (and the ground)
        base[labels == -3] = (40, 70, 110)  # blue tote walls
        for slot, spec in enumerate(self.scene.specs):
            colour = self.sl.part_colours.get(slot)
            if colour is None:
                colour = tuple(int(255 * c) for c in spec.rgba[:3])
            base[labels == slot] = colour
        shade = 0.35 + 0.65 * np.abs(np.sum(rays * normals, axis=-1))
        shade[labels == LABEL_NONE] = 1.0
        img = base * shade[..., None] + rng.normal(scale=3.0, size=(h, w, 3))
        return np.clip(img, 0, 255).astype(np.uint8)


def _normals(depth: np.ndarray, cam: DepthCamera) -> np.ndarray:
    """Per-pixel unit normals (camera frame, facing the camera) from a depth image.

    One-sided differences, the smoother side per axis: a central difference across a depth
    edge would tilt (and darken) the last pixel row of every top."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    pts = np.stack([(u - cam.cx) / cam.fx * depth, (v - cam.cy) / cam.fy * depth, depth], -1)

    def one_sided(axis: int) -> np.ndarray:
        fwd = np.diff(pts, axis=axis, append=np.take(pts, [-1], axis=axis))
        bwd = np.diff(pts, axis=axis, prepend=np.take(pts, [0], axis=axis))
        use_fwd = np.abs(fwd[..., 2]) <= np.abs(bwd[..., 2])
        return np.where(use_fwd[..., None], fwd, bwd)

    n = np.cross(one_sided(1), one_sided(0))
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    n[n[..., 2] > 0] *= -1
    return n
