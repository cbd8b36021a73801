"""Face-driven pose hypotheses: a segment's plane patch matched to the large faces of a model.

A packed part shows one flat top; its plane and 2D extent are matched to every large flat
face of every model (a 110 × 42 mm top is a long box's top, a 42 × 40 mm patch its end),
which fixes the rotation up to the face's own symmetry and the translation from the face
centre. A segment larger than a face (two parts of one colour, merged) is explained one part
at a time: the face anchored in each corner of the segment. The patch's frame is measured
once per segment (:func:`plane_patch`) and shared by every model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.perception.models import PartModel


def face_dims(model: PartModel) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float, float]]:
    """Per large face: (normal, main axis, centre, length, width), model frame (cached)."""

    def build():
        out = []
        for normal, offset, axis in model.faces:
            on = (np.abs(model.points @ normal - offset) < 0.0015) & (model.normals @ normal > 0.95)
            pts = model.points[on]
            other = np.cross(normal, axis)
            a, b = pts @ axis, pts @ other
            centre = (
                (a.min() + a.max()) / 2 * axis + (b.min() + b.max()) / 2 * other + offset * normal
            )
            out.append((normal, axis, centre, float(np.ptp(a)), float(np.ptp(b))))
        return out

    return model.memo("face_dims", build)


@dataclass(frozen=True)
class PlanePatch:
    """A segment's flat patch: centre of its extent, main axis u, cross axis v, normal n."""

    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    length: float
    width: float


def plane_patch(points: np.ndarray, normal: np.ndarray) -> PlanePatch:
    """The patch's main axis (SVD in the plane) and its 1-99 % extents along both axes."""
    centroid = points.mean(axis=0)
    flat = points - centroid
    flat -= np.outer(flat @ normal, normal)
    _, _, vt = np.linalg.svd(flat[:: max(1, len(flat) // 2000)], full_matrices=False)
    u = vt[0] - (vt[0] @ normal) * normal
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    lo_a, hi_a = np.percentile(flat @ u, (1, 99))
    lo_b, hi_b = np.percentile(flat @ v, (1, 99))
    centre = centroid + (lo_a + hi_a) / 2 * u + (lo_b + hi_b) / 2 * v
    return PlanePatch(centre, u, v, normal, float(hi_a - lo_a), float(hi_b - lo_b))


def _face_frames(model: PartModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, 2, 3, 3) per face its frame (main axis, other axis, normal) and the swapped one;
    (F, 3) centres; (F, 2) length and width (cached)."""

    def build():
        frames, centres, dims = [], [], []
        for fn, fu, fc, fl, fw in face_dims(model):
            fv = np.cross(fn, fu)
            frames.append(
                [np.column_stack([fu, fv, fn]), np.column_stack([fv, np.cross(fn, fv), fn])]
            )
            centres.append(fc)
            dims.append((fl, fw))
        return np.array(frames), np.array(centres), np.array(dims)

    return model.memo("face_frames_stack", build)


def face_hypotheses(
    points: np.ndarray,
    normal: np.ndarray,
    model: PartModel,
    slack: float,
    patch: PlanePatch | None = None,
) -> list[np.ndarray]:
    """Poses that put one of the model's faces on the segment's plane patch (``patch``:
    measured once per segment and passed in; else measured here)."""
    p = patch or plane_patch(points, normal)
    frames, centres, dims = _face_frames(model)
    if len(frames) == 0:
        return []
    obs = np.array([np.column_stack([p.u, p.v, p.normal]), np.column_stack([-p.u, -p.v, p.normal])])
    # rots[f, swap, sign] = obs[sign] @ frames[f, swap].T; offsets = rots @ centre[f]
    rots = np.einsum("sij,fwkj->fwsik", obs, frames)
    offsets = np.einsum("fwsik,fk->fwsi", rots, centres)
    picks, shifts = [], []
    for f, (fl, fw) in enumerate(dims):
        for swap in (0, 1):
            ml, mw = (fw, fl) if swap else (fl, fw)
            if p.length < 0.5 * ml and p.width < 0.5 * mw:
                continue  # a scrap: other faces explain it better
            da = max(p.length - ml, 0.0) / 2 if p.length > ml + slack else 0.0
            db = max(p.width - mw, 0.0) / 2 if p.width > mw + slack else 0.0
            anchors = {(sa * da, sb * db) for sa in (-1, 1) for sb in (-1, 1)}
            for sign in (0, 1):
                for oa, ob in anchors:
                    picks.append((f, swap, sign))
                    shifts.append((oa, ob))
    if not picks:
        return []
    idx = tuple(np.array(picks).T)
    sh = np.array(shifts)
    poses = np.tile(np.eye(4), (len(picks), 1, 1))
    poses[:, :3, :3] = rots[idx]
    poses[:, :3, 3] = p.centre + sh[:, :1] * p.u + sh[:, 1:] * p.v - offsets[idx]
    return _distinct_under_symmetry(poses, model)


def _distinct_under_symmetry(poses: np.ndarray, model: PartModel) -> list[np.ndarray]:
    """Drop poses equal to an earlier one up to the model's discrete symmetries (a box's top
    seen one way round and its bottom the other are one pose)."""
    if len(poses) < 2:
        return list(poses)
    group = model.memo("symmetry_group_8", lambda: model.symmetry.group(steps=8))
    # canonical twin of each pose: the symmetric copy whose rotation is nearest identity
    cand = np.einsum("hij,gjk->hgik", poses, group)  # (H, G, 4, 4)
    best = np.argmax(np.trace(cand[..., :3, :3], axis1=-2, axis2=-1), axis=1)
    canon = cand[np.arange(len(poses)), best]
    # equal twins come out of the same arithmetic: equal up to rounding, so a grid key finds
    # them (O(H log H), not the pairwise test; a twin split by a cell border only stays)
    key = np.round(
        np.concatenate(
            [canon[:, :3, :3].reshape(len(poses), -1) * 8.0, canon[:, :3, 3] / 0.003], axis=1
        )
    ).astype(np.int64)
    mix = np.random.default_rng(0).integers(1, 2**61, key.shape[1], dtype=np.int64)
    _, first = np.unique(key @ mix, return_index=True)  # one int per row (wraps: a hash)
    return list(poses[np.sort(first)])
