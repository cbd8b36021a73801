"""RGB-D segmentation and face-driven pose hypotheses for packed parts.

Touching parts of one height form one flat surface in depth; what separates them is the
image: a colour or brightness edge, a depth step, a turn of the normal, or the shadow line a
1-4 mm gap leaves. :class:`RgbdEstimator` segments the aligned colour + depth image on all
of these at once (pixel neighbours link only when depth, colour and normal agree), so each
packed top becomes its own segment. Each segment is then explained *by the models*: its
plane and its 2D extent are matched to every large flat face of every model (a 110 × 42 mm
top is a long box's top, a 42 × 40 mm patch its end), which fixes the rotation up to the
face's own symmetry and the translation from the face centre; the principal-axis hypotheses
of :mod:`.register` are added for parts without large faces. One batched ICP per segment and
model, the visibility score of :mod:`.register`, and non-maximum suppression over the whole
scene (an estimate with > 30 % of its surface inside a better one goes), so a part split
into two segments gets one estimate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from twin.perception.container import ContainerModel
from twin.perception.data import Estimate, Observation, PerceptionResult
from twin.perception.estimator import (
    ClassicalEstimator,
    PoseEstimator,
    _near_surface,
    select,
)
from twin.perception.faces import face_dims, face_hypotheses, plane_patch
from twin.perception.icp import icp_batch
from twin.perception.models import PartModel
from twin.perception.prefilter import footprint_rank, footprints, keep_best
from twin.perception.register import DepthGrid, _interior, hypotheses, render, score
from twin.perception.roi import part_mask
from twin.perception.turns import resolve_turn


def segment_image(
    points_img: np.ndarray,
    valid: np.ndarray,
    color: np.ndarray,
    *,
    max_step: float = 0.0025,
    max_color: float = 28.0,
    max_turn_deg: float = 30.0,
    min_pixels: int = 80,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Flat pixel indices of each segment (largest first) and the per-pixel normals.

    Only the bounding box of the valid pixels (the container's content, a fifth of the
    frame) is worked on; links are tested only between valid pixels."""
    h, w = valid.shape
    normals = np.zeros((h, w, 3))
    rows_any, cols_any = np.flatnonzero(valid.any(axis=1)), np.flatnonzero(valid.any(axis=0))
    if len(rows_any) == 0:
        return [], normals
    pad = 8  # the normals' 5 × 5 filter and ±3 px differences reach this far
    r0, r1 = max(rows_any[0] - pad, 0), min(rows_any[-1] + pad + 1, h)
    c0, c1 = max(cols_any[0] - pad, 0), min(cols_any[-1] + pad + 1, w)
    box = (slice(r0, r1), slice(c0, c1))
    p, ok_px, col = points_img[box], valid[box], color[box].astype(np.float32)
    hh, ww = ok_px.shape
    nrm = _image_normals(p, ok_px)
    normals[box] = nrm
    z = p[..., 2]
    cos = np.cos(np.deg2rad(max_turn_deg))
    idx = np.arange(hh * ww).reshape(hh, ww)
    zf, cf, nf = z.ravel(), col.reshape(-1, 3), nrm.reshape(-1, 3)
    rows, cols = [], []
    for da, db in ((0, 1), (1, 0), (0, 2), (2, 0), (1, 1), (1, -1)):
        a = (slice(0, hh - da), slice(max(-db, 0), ww - max(db, 0)))
        b = (slice(da, hh), slice(max(db, 0), ww + min(db, 0)))
        ok = ok_px[a] & ok_px[b]
        if abs(da) + abs(db) > 1:  # across a pixel with no depth (a glossy top's speckle)
            ok &= _gap_between(ok_px, da, db, col, max_color)
        ia, ib = idx[a][ok], idx[b][ok]
        good = np.abs(zf[ia] - zf[ib]) < max_step + 0.002 * zf[ia]
        good &= np.abs(cf[ia] - cf[ib]).max(axis=-1) < max_color
        good &= np.einsum("ij,ij->i", nf[ia], nf[ib]) > cos
        rows.append(ia[good])
        cols.append(ib[good])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(hh * ww, hh * ww))
    _, labels = connected_components(graph, directed=False)
    labels = np.where(ok_px.ravel(), labels, -1)
    counts = np.bincount(labels[labels >= 0])
    order = np.argsort(-counts)
    keep = order[counts[order] >= min_pixels]
    sorter = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[sorter], keep)
    vv, uu = np.divmod(sorter, ww)
    full = (vv + r0) * w + (uu + c0)  # crop → frame pixel index
    return [full[s : s + counts[k]] for s, k in zip(starts, keep, strict=True)], normals


def _gap_between(valid: np.ndarray, da: int, db: int, color=None, max_color=0.0) -> np.ndarray:
    """For the links (da, db) apart: is a pixel between the two ends without depth (and,
    with ``color``, of the near end's colour: a glossy top, not the dark floor in a gap)?

    Specular tops return depth on a scatter of pixels only; their valid pixels rarely touch,
    so links skip one missing pixel (the depth, colour and normal tests still apply)."""
    h, w = valid.shape
    lo, hi = max(-db, 0), w - max(db, 0)
    near = (slice(0, h - da), slice(lo, hi))

    def missing(rows: slice, cols: slice) -> np.ndarray:
        out = ~valid[rows, cols]
        if color is not None:
            out &= np.abs(color[rows, cols] - color[near]).max(axis=-1) < max_color
        return out

    if da == 0 or db == 0:  # straight: the pixel in the middle
        ma, mb = da // 2, db // 2
        return missing(slice(ma, h - da + ma), slice(lo + mb, hi + mb))
    # diagonal: either of the two pixels at the corners
    return missing(slice(0, h - 1), slice(lo + db, hi + db)) | missing(slice(1, h), slice(lo, hi))


def _image_normals(p: np.ndarray, valid: np.ndarray, step: int = 3) -> np.ndarray:
    """Unit normals from central differences ``step`` pixels apart, facing the camera.

    The points are first averaged over 5×5 valid neighbours: depth noise of ~1 mm over a
    few pixels' baseline would turn the normals by 15-20°."""
    from scipy.ndimage import uniform_filter

    wv = valid.astype(np.float64)
    norm = uniform_filter(wv, 5) + 1e-12
    p = np.stack([uniform_filter(p[..., k] * wv, 5) / norm for k in range(3)], -1)
    du = np.zeros_like(p)
    dv = np.zeros_like(p)
    du[:, step:-step] = p[:, 2 * step :] - p[:, : -2 * step]
    dv[step:-step] = p[2 * step :] - p[: -2 * step]
    n = np.cross(du, dv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    flip = np.sum(n * p, axis=-1) > 0
    n[flip] *= -1
    return n


FOREIGN_WEIGHT = 2.0  # per confirmed cell that another segment shows
UNSEEN_WEIGHT = 0.5  # per claimed cell with no depth
IOU_POWER = 4.0  # the top's outline vs the colour region: 42 vs 40 mm wide is IoU 0.95


def _foreign_cells(
    grid: DepthGrid, model: PartModel, pose, owner: np.ndarray, own: int
) -> tuple[int, int]:
    """(cells of another segment, unseen cells) the hypothesis claims.

    Another segment's confirmed cells: a long box laid over a short one and half its
    neighbour (same height, so depth confirms both) collects them; the colour edge between
    the two says they are two parts. Unseen cells (no depth): a larger box over a short one
    and a dark gap; they weigh less (dark and glossy surfaces return nothing either)."""
    cells, pred = render(grid, model, pose, coarse=True)
    if len(cells) == 0:
        return 0, 0
    obs = grid.z.ravel()[cells]
    confirmed = (obs > 0) & (np.abs(obs - pred) < 0.004)
    if confirmed.any():  # not on the outline: a cell there mixes both sides of a gap
        confirmed &= _interior(grid, cells)
    lab = owner[cells[confirmed]]
    return int(((lab >= 0) & (lab != own)).sum()), int((obs == 0).sum())


def _colour_region(seg: np.ndarray, color: np.ndarray, tol: float = 25.0, pad: int = 6):
    """(v0, u0, mask) of the pixels around a segment that share its colour and connect to it
    (with or without depth: the colour camera sees dark and glossy tops too)."""
    from scipy.ndimage import label

    h, w = color.shape[:2]
    v, u = np.divmod(seg, w)
    v0, v1 = max(v.min() - pad, 0), min(v.max() + pad + 1, h)
    u0, u1 = max(u.min() - pad, 0), min(u.max() + pad + 1, w)
    patch = color[v0:v1, u0:u1].astype(np.float32)
    ref = np.median(color.reshape(-1, 3)[seg], axis=0)
    similar = np.abs(patch - ref).max(axis=-1) < tol
    comps, _ = label(similar)
    hits = comps[v - v0, u - u0]
    ids, counts = np.unique(hits[hits > 0], return_counts=True)
    if len(ids) == 0:
        return None
    keep = ids[counts >= 0.2 * len(seg)]
    return v0, u0, np.isin(comps, keep)


def _face_corners(model: PartModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, 3) normals, (F, 3) centres and (F, 4, 3) corners of the model's large faces."""

    def build():
        normals, centres, corners = [], [], []
        for fn, fu, fc, fl, fw in face_dims(model):
            fv = np.cross(fn, fu)
            signs = ((-1, -1), (1, -1), (1, 1), (-1, 1))
            corners.append([fc + a * fl / 2 * fu + b * fw / 2 * fv for a, b in signs])
            normals.append(fn)
            centres.append(fc)
        return np.array(normals), np.array(centres), np.array(corners)

    return model.memo("face_corners", build)


def _top_iou(model: PartModel, pose: np.ndarray, intr, region) -> float:
    """Image IoU of the model face that faces the camera with the segment's colour region:
    a 110 × 40 mm side passed off as the 110 × 42 mm top is 2 mm (1.6 px) too narrow."""
    v0, u0, mask = region
    normals, centres, corner_sets = _face_corners(model)
    rot, t = pose[:3, :3], pose[:3, 3]
    c_cam = centres @ rot.T + t
    facing = -np.einsum("ij,ij->i", normals @ rot.T, c_cam) / np.linalg.norm(c_cam, axis=1)
    best = int(np.argmax(facing))
    if facing[best] <= 0:
        return 0.0
    corners = corner_sets[best] @ rot.T + t
    pu = corners[:, 0] / corners[:, 2] * intr.fx + intr.cx - u0
    pv = corners[:, 1] / corners[:, 2] * intr.fy + intr.cy - v0
    h, w = mask.shape
    vv, uu = np.mgrid[0:h, 0:w]
    pos = np.ones((h, w), bool)
    neg = np.ones((h, w), bool)
    for i in range(4):
        j = (i + 1) % 4
        cross = (pu[j] - pu[i]) * (vv - pv[i]) - (pv[j] - pv[i]) * (uu - pu[i])
        pos &= cross >= 0
        neg &= cross <= 0
    inside = pos | neg  # a convex quad: inside when on one side of every edge
    union = (inside | mask).sum()
    return float((inside & mask).sum() / union) if union else 0.0


@dataclass
class RgbdEstimator(PoseEstimator):
    """Colour + depth segments, face-driven hypotheses, batched ICP, scoring, NMS."""

    bin: str = "auto"
    container: ContainerModel | None = None
    min_confidence: float = 0.35
    min_score: float = 30.0
    icp_points: int = 200
    icp_iterations: int = 6
    icp_prune: tuple[int, float] | None = None  # (iteration, share of the best's inliers)
    refine_top: int | None = None  # coarse-to-fine ICP: hypotheses refined on all points
    coarse_iterations: int = 4
    coarse_stride: int = 3  # every n-th ICP point in the coarse pass
    score_top: int = 1  # per segment and model, by ICP inliers
    slack: float = 0.008  # m a segment may exceed a face (noise, flying pixels)
    max_splits: int = 3  # parts explained one after another in one segment
    resolve_turns: bool = True  # near-square sections: the face up from the top's width
    max_color: float = 16.0  # colour step that separates neighbouring pixels
    prefilter_top: int | None = 3  # face hypotheses per model and segment that go to ICP
    name: str = "rgbd"

    def estimate(self, observation: Observation, models: list[PartModel]) -> PerceptionResult:
        obs = observation
        if obs.color is None or obs.pixels is None or obs.intrinsics is None:
            fallback = ClassicalEstimator(
                bin=self.bin, container=self.container, min_confidence=self.min_confidence
            )
            return fallback.estimate(obs, models)
        timings: dict[str, float] = {}
        t = time.perf_counter()
        mask = part_mask(obs, models, self.bin, self.container)
        timings["roi"] = time.perf_counter() - t
        t = time.perf_counter()
        h, w = obs.color.shape[:2]
        img = np.zeros((h * w, 3))
        img[obs.pixels] = obs.points
        valid = np.zeros(h * w, bool)
        valid[obs.pixels[mask]] = True
        segments, normals = segment_image(
            img.reshape(h, w, 3), valid.reshape(h, w), obs.color, max_color=self.max_color
        )
        normals = normals.reshape(-1, 3)
        grid = DepthGrid.from_points(obs.points, obs.intrinsics, obs.image_size)
        owner = np.full(grid.width * grid.height, -1)  # which segment each grid cell shows
        for k, seg in enumerate(segments):
            c = grid.cells(img[seg])
            owner[c[c >= 0]] = k
        timings["segment"] = time.perf_counter() - t
        t = time.perf_counter()
        found: list[tuple[Estimate, PartModel]] = []
        queue = [(k, seg, 0) for k, seg in enumerate(segments)]
        while queue:
            k_seg, seg, depth = queue.pop(0)
            pts, nrm = img[seg], normals[seg]
            n_mean = nrm.mean(axis=0)
            n_mean /= np.linalg.norm(n_mean) + 1e-12
            sub = np.linspace(0, len(seg) - 1, min(len(seg), self.icp_points)).astype(int)
            cells = np.unique(grid.cells(pts))
            cells = cells[cells >= 0]
            region = _colour_region(seg, obs.color)
            best = None
            starts, which = [], []
            patch = plane_patch(pts, n_mean)
            for i, model in enumerate(models):
                poses = (
                    face_hypotheses(pts, n_mean, model, self.slack, patch) if model.faces else []
                )
                if not poses or len(model.faces) < 2:
                    poses += hypotheses(pts, model)
                starts += poses
                which += [i] * len(poses)
            if starts:
                which_arr, starts_arr = np.array(which), np.array(starts)
                if self.prefilter_top is not None:
                    keep = self._prefilter(
                        patch, pts, models, starts_arr, which_arr, self.prefilter_top
                    )
                    which_arr, starts_arr = which_arr[keep], starts_arr[keep]
                refined, inliers = self._register(pts, nrm, sub, models, starts_arr, which_arr)
                for i, model in enumerate(models):
                    mine = np.flatnonzero(which_arr == i)
                    for k in mine[np.argsort(-inliers[mine])][: self.score_top]:
                        s = score(grid, model, refined[k], cells)
                        foreign, unseen = _foreign_cells(grid, model, refined[k], owner, k_seg)
                        penalty = FOREIGN_WEIGHT * foreign + UNSEEN_WEIGHT * unseen
                        rank = max(s.value - penalty, 0.0) * s.confidence
                        if region is not None and model.faces:
                            iou = _top_iou(model, refined[k], obs.intrinsics, region)
                            rank *= iou**IOU_POWER
                        if best is None or rank > best[0]:
                            best = (rank, s, model, refined[k])
            if best is not None:
                _, s, model, pose = best
                if self.resolve_turns and model.faces:
                    pose, _ = resolve_turn(pose, model, region, obs.intrinsics)
                found.append((Estimate(model.name, s.confidence, pose, len(seg), s.value), model))
                rest = seg[~_near_surface(pts, pose, model, 0.004)]
                if depth < self.max_splits and len(rest) >= max(250, 0.25 * len(seg)):
                    queue.append((k_seg, rest, depth + 1))  # another part in this segment
        timings["register"] = time.perf_counter() - t
        t = time.perf_counter()
        estimates = select(found, self.min_confidence, self.min_score, stride=4)
        timings["select"] = time.perf_counter() - t
        return PerceptionResult(
            estimates, timings, len(obs.points), int(mask.sum()), len(segments), self.name
        )

    def _prefilter(self, patch, pts, models, poses, which, top: int) -> np.ndarray:
        """Indices of the hypotheses worth ICP: of the face-driven ones (models with faces),
        the ``top`` per model whose footprint best covers the patch; the rest all."""
        faced = np.array([bool(models[i].faces) for i in which])
        keep = np.flatnonzero(~faced)
        if faced.any():
            idx = np.flatnonzero(faced)
            rank = footprint_rank(patch, pts, footprints(patch, models, poses[idx], which[idx]))
            keep = np.concatenate([keep, idx[keep_best(rank, which[idx], top)]])
        return np.sort(keep)

    def _register(self, pts, nrm, sub, models, poses, which):
        """Batched ICP of every model's hypotheses in one pass (tables stacked); coarse to
        fine with ``refine_top``: all of them on a third of the points for a few iterations,
        then per model the ``refine_top`` with most inliers on all the points.

        The face hypotheses already lie on the segment's plane, so the coarse pass mostly
        slides them into place; only the few ICP keeps are worth the full point set."""
        if self.refine_top is None:
            return icp_batch(
                pts[sub],
                nrm[sub],
                models,
                poses,
                iterations=self.icp_iterations,
                max_distance=(0.01, 0.003),
                return_inliers=True,
                prune=self.icp_prune,
                which=which,
            )
        coarse = sub[:: self.coarse_stride]
        moved, shares = icp_batch(
            pts[coarse],
            nrm[coarse],
            models,
            poses,
            iterations=self.coarse_iterations,
            max_distance=(0.01, 0.004),
            return_inliers=True,
            which=which,
        )
        keep = np.concatenate(
            [
                (mine := np.flatnonzero(which == i))[np.argsort(-shares[mine])][: self.refine_top]
                for i in range(len(models))
            ]
        )
        fine, fine_shares = icp_batch(
            pts[sub],
            nrm[sub],
            models,
            moved[keep],
            iterations=self.icp_iterations - self.coarse_iterations,
            max_distance=(0.005, 0.003),
            return_inliers=True,
            which=which[keep],
        )
        shares = np.full(len(poses), -1.0)
        shares[keep] = fine_shares
        moved[keep] = fine
        return moved, shares
