"""Pose hypotheses, ICP refinement and visibility-aware scoring of one part instance.

- :func:`hypotheses`: a few initial poses from the instance's principal frame aligned with the
  model's, turned about the main axis and flipped end for end, deduplicated under the model's
  symmetry (a rod needs 2, a disc 4, an unsymmetric bracket 16). The translation puts the
  centroid of the model's camera-facing surface on the instance's centroid.
- :func:`plane_hypotheses`: for parts with flat faces at an angle (an L-bracket), poses
  from the instance's one or two dominant planes matched to the model's faces.
- ICP refines them: :func:`twin.perception.icp.icp_batch`.
- :class:`DepthGrid` + :func:`score`: the hypothesis is rendered into a coarse depth grid
  (z-buffered model samples, back faces culled) and compared with what the camera saw there:
  confirmed cells count for it, cells where the camera saw *through* the hypothesised surface
  count against it, occluded and missing cells are neutral. This is what tells a right pose
  from a flipped or slid one on flat partial views, where ICP fitness cannot.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from twin.perception.io import Intrinsics
from twin.perception.linalg import covariance_frame, dot, transform
from twin.perception.metrics import rotation_error
from twin.perception.models import PartModel, dominant_direction

MATCH_TOLERANCE = 0.005  # m: linear match weight 1 → 0 over this depth difference
FREE_SPACE_TOLERANCE = 0.006  # m: seen this far behind the hypothesis = violation


@dataclass
class DepthGrid:
    """The observed depth on a coarse pinhole grid (camera frame), 0 where nothing was seen."""

    intrinsics: Intrinsics
    width: int
    height: int
    z: np.ndarray  # (height, width) float32

    @classmethod
    def from_points(
        cls,
        points: np.ndarray,
        intrinsics: Intrinsics | None = None,
        image_size: tuple[int, int] | None = None,
        pitch: float = 0.002,
    ) -> DepthGrid:
        """Bin the camera-frame points into cells about ``pitch`` m wide at their median depth.

        With the sensor's intrinsics the grid is that image, subsampled; without (a bare cloud)
        a virtual pinhole camera at the origin looking along +z is used, so the cloud must be
        in the frame of the sensor that took it.
        """
        z_med = float(np.median(points[:, 2]))
        if intrinsics is not None:
            step = max(1, round(pitch * intrinsics.fx / z_med))
            intr = Intrinsics(
                intrinsics.fx / step,
                intrinsics.fy / step,
                (intrinsics.cx + 0.5) / step - 0.5,
                (intrinsics.cy + 0.5) / step - 0.5,
            )
            if image_size is not None:
                width, height = -(-image_size[0] // step), -(-image_size[1] // step)
            else:
                width = height = 0
        else:
            f = z_med / pitch
            x, y = points[:, 0] / points[:, 2], points[:, 1] / points[:, 2]
            intr = Intrinsics(f, f, -f * x.min() + 1, -f * y.min() + 1)
            width = height = 0
        u, v = _project(intr, points)
        if width == 0:
            width, height = int(u.max()) + 2, int(v.max()) + 2
        ok = (u >= 0) & (u < width) & (v >= 0) & (v < height) & (points[:, 2] > 0)
        z = np.full(width * height, np.inf, np.float32)
        np.minimum.at(z, v[ok] * width + u[ok], points[ok, 2].astype(np.float32))
        z[~np.isfinite(z)] = 0.0
        return cls(intr, width, height, z.reshape(height, width))

    @cached_property
    def buffer(self) -> np.ndarray:
        """A flat scratch z-buffer of the grid's size, all inf (render restores it)."""
        return np.full(self.width * self.height, np.inf)

    @cached_property
    def tags(self) -> np.ndarray:
        """A flat scratch int array of the grid's size (contents undefined between uses)."""
        return np.zeros(self.width * self.height, np.int64)

    @cached_property
    def marks(self) -> np.ndarray:
        """A flat scratch bool array of the grid's size, all False (users restore it)."""
        return np.zeros(self.width * self.height, bool)

    def cells(self, points: np.ndarray) -> np.ndarray:
        """Flat cell index of each camera-frame point (-1 outside the grid)."""
        u, v = _project(self.intrinsics, points)
        ok = (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)
        return np.where(ok, v * self.width + u, -1)


def _project(intr: Intrinsics, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = np.maximum(points[:, 2], 1e-6)
    u = np.floor(points[:, 0] / z * intr.fx + intr.cx + 0.5).astype(np.int64)
    v = np.floor(points[:, 1] / z * intr.fy + intr.cy + 0.5).astype(np.int64)
    return u, v


def _samples(model: PartModel, coarse: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, normals, n·p per sample) that a hypothesis is rendered from (cached)."""

    def build():
        pts, nrm = (
            (model.points, model.normals) if coarse else (model.render_points, model.render_normals)
        )
        return pts, nrm, np.einsum("ij,ij->i", nrm, pts)

    return model.memo("render_coarse" if coarse else "render_fine", build)


def render(
    grid: DepthGrid, model: PartModel, pose: np.ndarray, *, coarse: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(flat cells, depths) of the model's visible surface under ``pose`` (model → camera).

    Back faces are culled before anything moves (a sample faces the camera where
    n·(R p + t) = n·p + n·(Rᵀ t) < 0 in the model frame), then a z-buffer keeps the nearest
    sample per cell; the cells it touched are found and reset without a sort.
    """
    rot, t = pose[:3, :3], pose[:3, 3]
    pts, nrm, offsets = _samples(model, coarse)
    pts = transform(pts[dot(nrm, rot.T @ t) < -offsets], rot, t)
    cells = grid.cells(pts)
    ok = cells >= 0
    cells, depth = cells[ok], pts[ok, 2]
    if len(cells) == 0:
        return cells, depth
    zbuf = grid.buffer
    np.minimum.at(zbuf, cells, depth)
    won = np.flatnonzero(zbuf[cells] == depth)  # each touched cell's nearest sample(s)
    tag = grid.tags
    tag[cells[won]] = won  # of tied samples, one writes last: one winner per cell
    won = won[tag[cells[won]] == won]
    used = cells[won]
    zbuf[used] = np.inf
    return used, depth[won]


@dataclass(frozen=True)
class Score:
    """How well a pose hypothesis agrees with the depth the camera saw."""

    value: float  # confirmed cells (weighted) minus violations: ranks hypotheses
    matched: float  # weighted confirmed cells
    violations: int  # cells where the camera saw through the hypothesised surface
    observable: int  # predicted cells that were neither occluded nor missing
    coverage: float  # fraction of the instance's cells the hypothesis explains

    @property
    def fit(self) -> float:
        return self.matched / self.observable if self.observable else 0.0

    @property
    def confidence(self) -> float:
        return float(np.clip(self.fit * self.coverage, 0.0, 1.0))


def score(
    grid: DepthGrid,
    model: PartModel,
    pose: np.ndarray,
    instance_cells: np.ndarray,
    *,
    coarse: bool = False,
) -> Score:
    """Score ``pose`` against the grid; ``instance_cells`` are the instance's unique cells.

    ``coarse``: render the sparser ICP samples (to rank hypotheses; the counts run lower).
    """
    cells, pred = render(grid, model, pose, coarse=coarse)
    if len(cells) == 0:
        return Score(-np.inf, 0.0, 0, 0, 0.0)
    obs = grid.z.ravel()[cells]
    seen = obs > 0
    delta = obs - pred
    weight = np.where(seen, np.maximum(1.0 - np.abs(delta) / MATCH_TOLERANCE, 0.0), 0.0)
    violation = seen & (delta > FREE_SPACE_TOLERANCE)
    if violation.any():  # not on the outline: edge pixels drop out, cells mix both sides
        violation &= _interior(grid, cells)
    occluded = seen & (delta < -MATCH_TOLERANCE)
    observable = int((seen & ~occluded).sum())
    matched = float(weight.sum())
    n_violations = int(violation.sum())
    coverage = 0.0
    if len(instance_cells):
        explained = cells[weight > 0.3]
        mark = grid.marks
        mark[explained] = True
        coverage = float(mark[instance_cells].mean())
        mark[explained] = False
    return Score(matched - 1.5 * n_violations, matched, n_violations, observable, coverage)


def _interior(grid: DepthGrid, cells: np.ndarray) -> np.ndarray:
    """Which rendered ``cells`` have all four neighbours rendered too (not on the outline)."""
    mark = grid.marks
    mark[cells] = True
    w = grid.width
    inside = np.ones(len(cells), bool)
    for step in (1, -1, w, -w):
        inside &= mark.take(cells + step, mode="clip")
    mark[cells] = False
    return inside


def principal_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid, 3×3 right-handed axes as columns by decreasing spread, extents)."""
    centroid, axes = covariance_frame(points)
    return centroid, axes, np.ptp(transform(points - centroid, axes.T), axis=0)


def _rx(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


_FLIP = np.diag([-1.0, -1.0, 1.0])  # end for end: 180° about the third axis


def _turns(model: PartModel, dedupe_deg: float) -> np.ndarray:
    """(K, 3, 3) rotations L: the hypotheses are ``instance axes @ L``, turned about the main
    axis and flipped, distinct under the model's symmetry (which a common left factor does not
    change, so the choice is made once per model)."""

    def build() -> np.ndarray:
        m_axes, _ = model.principal
        step = np.pi / 2 if model.symmetry.axis is not None else np.pi / 4
        rotations: list[np.ndarray] = []
        for flip in (np.eye(3), _FLIP):
            for k in range(round(2 * np.pi / step)):
                rot = _rx(k * step) @ flip @ m_axes.T
                if all(
                    rotation_error(model, rot, other) > np.deg2rad(dedupe_deg)
                    for other in rotations
                ):
                    rotations.append(rot)
        return np.array(rotations)

    return model.memo(f"turns_{dedupe_deg}", build)


def hypotheses(points: np.ndarray, model: PartModel, *, dedupe_deg: float = 20.0) -> list:
    """Initial poses (model → camera) for one instance's camera-frame ``points``."""
    centroid, s_axes, s_ext = principal_frame(points)
    rots = s_axes @ _turns(model, dedupe_deg)
    _, m_ext = model.principal
    slides = [0.0]
    if m_ext[0] > 2.5 * m_ext[1]:  # elongated: the instance may be any stretch of the part
        gap = max(m_ext[0] - s_ext[0], 0.0) / 2
        if gap > 0.01:
            slides = [0.0, -gap, gap]
    rots = np.repeat(rots, len(slides), axis=0)
    shifts = np.tile(np.outer(slides, s_axes[:, 0]), (len(rots) // len(slides), 1))
    return list(anchored(rots, model, centroid, shifts))


def _frame_from(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frame (columns) with first axis ``a`` and second in the plane of a, b."""
    a = a / np.linalg.norm(a)
    b = b - (b @ a) * a
    b /= np.linalg.norm(b) + 1e-12
    return np.column_stack([a, b, np.cross(a, b)])


def _face_frames(model: PartModel) -> tuple[np.ndarray, np.ndarray, dict]:
    """The model's face frames, cached: (|cos| between faces (F, F), (F, 3, 3) frames of
    (normal, main axis), {(i, j): frame of normals i, j})."""

    def build():
        normals = np.array([f for f, _, _ in model.faces])
        pairs = {
            (i, j): _frame_from(normals[i], normals[j])
            for i in range(len(normals))
            for j in range(len(normals))
            if i != j
        }
        singles = np.array([_frame_from(f, fu) for f, _, fu in model.faces])
        return np.abs(normals @ normals.T), singles, pairs

    return model.memo("face_frames", build)


def plane_hypotheses(points: np.ndarray, normals: np.ndarray, model: PartModel) -> list:
    """Initial poses for a flat-faced part from the instance's one or two dominant planes.

    Two planes at the angle of two model faces (an L-bracket's legs) fix the rotation; each
    face pair that fits is one hypothesis, its translation set by the two plane offsets and
    the centroid along the fold. The dominant plane alone (the second may be a sliver or
    noise) adds: each large face on it, its main axis along the patch's main axis or across
    it, both ways. Observed normals face the camera, like the faces
    they show.
    """
    faces = model.faces
    if not faces:
        return []
    n1, in1 = dominant_direction(normals)
    if len(in1) < 0.25 * len(points):
        return []
    e1 = float(np.median(dot(points[in1], n1)))
    rest = np.flatnonzero(dot(normals, n1) < np.cos(np.deg2rad(35.0)))
    n2, in2 = dominant_direction(normals[rest])
    in2 = rest[in2]
    centroid = points.mean(axis=0)
    cosines, singles, pairs = _face_frames(model)
    offsets = np.array([d for _, d, _ in faces])
    poses = []
    if len(in2) >= max(0.1 * len(points), 15) and abs(n1 @ n2) < 0.5:
        e2 = float(np.median(dot(points[in2], n2)))
        obs = _frame_from(n1, n2)
        fits = [ij for ij in pairs if abs(cosines[ij] - abs(n1 @ n2)) <= 0.3]
        if fits:
            rots = obs @ np.array([pairs[ij] for ij in fits]).transpose(0, 2, 1)
            paired = anchored(rots, model, centroid)
            # exact plane offsets along both normals, centroid along the fold
            a = np.array([n1, n2, obs[:, 2]])
            b = np.zeros((len(fits), 3))
            b[:, 0] = e1 - offsets[[i for i, _ in fits]]
            b[:, 1] = e2 - offsets[[j for _, j in fits]]
            b[:, 2] = paired[:, :3, 3] @ obs[:, 2]
            paired[:, :3, 3] = np.linalg.solve(a, b.T).T
            poses.append(paired)
    in_plane = points[in1] - points[in1].mean(axis=0)
    in_plane -= np.outer(dot(in_plane, n1), n1)
    _, _, vt = np.linalg.svd(in_plane, full_matrices=False)
    u = vt[0]
    angles = np.array([0.0, np.pi / 2, np.pi, 1.5 * np.pi])
    targets = np.outer(np.cos(angles), u) + np.outer(np.sin(angles), np.cross(n1, u))
    observed = np.array([_frame_from(n1, target) for target in targets])  # (4, 3, 3)
    rots = (observed[None] @ singles.transpose(0, 2, 1)[:, None]).reshape(-1, 3, 3)
    single = anchored(rots, model, centroid)
    lift = (e1 - np.repeat(offsets, len(angles))) - single[:, :3, 3] @ n1
    single[:, :3, 3] += lift[:, None] * n1
    poses.append(single)
    return list(np.concatenate(poses))


def anchored(rots: np.ndarray, model: PartModel, centroid: np.ndarray, shifts=0.0) -> np.ndarray:
    """(H, 4, 4) poses with rotations ``rots`` (H, 3, 3) whose camera-facing surface is
    centred on ``centroid`` (then moved by ``shifts``, (H, 3) or 0)."""
    view = centroid / np.linalg.norm(centroid)
    pts, nrm = model.points[::4], model.normals[::4]  # every 4th sample is plenty here
    facing = (nrm @ (np.transpose(rots, (0, 2, 1)) @ view).T < 0).astype(float)  # (M, H)
    count = facing.sum(axis=0)
    visible = (facing.T @ pts) / np.maximum(count, 1.0)[:, None]
    visible[count == 0] = model.points.mean(axis=0)
    poses = np.tile(np.eye(4), (len(rots), 1, 1))
    poses[:, :3, :3] = rots
    poses[:, :3, 3] = centroid - np.einsum("hij,hj->hi", rots, visible) + shifts
    return poses
