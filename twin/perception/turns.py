"""Which face is up on a box with a nearly square section: the visible top's measured width.

A 110 × 42 × 40 mm box lying on its 110 × 40 side shows a 110 × 42 top; turned 90° about its
long axis it shows a 110 × 40 top in the same plane. Depth cannot tell them apart (the same
plane, ICP fits both) and the floor under a dark tote returns nothing, but the top's outline
can: the colour camera sees the whole top (also where depth drops out on glossy or dark
surfaces), and 2 mm are 1.6 px at 0.7 m, measured here over the whole length of the box.

:func:`resolve_turn` finds the model faces that the camera-facing one could be mistaken for
(in-plane size within a few mm, either way round), measures the top's width and length on
the top plane from the segment's colour region (pixel footprints summed per slice across the
box, median over the slices: an occluded or merged slice does not move it), and puts up the
face whose size fits best. It abstains, keeping the pose given, when the measurement fits no
face (a neighbour of the same colour merged into the region) or fits two equally well: the
estimator's own ranking (ICP fit, visibility) decides then.
"""

from __future__ import annotations

import numpy as np

from twin.perception.io import Intrinsics
from twin.perception.models import PartModel

CONFUSABLE = 0.004  # m: faces whose in-plane sizes differ by less are told apart here
SLICE = 0.006  # m along the measured axis per slice
MAX_MISFIT = 0.0015  # m: a width further from every face than this is no evidence
MIN_MARGIN = 0.0006  # m: the best face must fit this much better than the next


def exact_faces(model: PartModel) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float, float]]:
    """Per large face: (outward normal, main axis, centre, length, width) from the mesh's
    planar facet with that normal (exact for a box; the surface samples fall short of the
    edges by up to their spacing and tilt the normal by up to 1°, as much as there is to
    tell), else from the samples on the face."""

    def build():
        mesh = model.mesh
        facet_normals = np.asarray(mesh.facets_normal) if len(mesh.facets) else np.zeros((0, 3))
        out = []
        for normal, offset, axis in model.faces:
            j = int(np.argmax(facet_normals @ normal)) if len(facet_normals) else -1
            if j >= 0 and facet_normals[j] @ normal > 0.99:  # the mesh's own planar face
                normal = facet_normals[j]
                on = mesh.vertices[np.unique(mesh.faces[mesh.facets[j]])]
                offset = float(np.mean(on @ normal))
                flat = on - on.mean(axis=0)
                flat -= np.outer(flat @ normal, normal)
                axis = np.linalg.svd(flat, full_matrices=False)[2][0]
            else:
                on = model.points[np.abs(model.points @ normal - offset) < 0.0015]
            other = np.cross(normal, axis)
            a, b = on @ axis, on @ other
            centre = (a.min() + a.max()) / 2 * axis + (b.min() + b.max()) / 2 * other
            out.append((normal, axis, centre + offset * normal, float(np.ptp(a)), float(np.ptp(b))))
        return out

    return model.memo("exact_faces", build)


def _face_table(model: PartModel) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) normals and (F, 3) centres of the exact faces (cached, for :func:`_facing`)."""
    return model.memo(
        "exact_face_table",
        lambda: (
            np.array([f[0] for f in exact_faces(model)]).reshape(-1, 3),
            np.array([f[2] for f in exact_faces(model)]).reshape(-1, 3),
        ),
    )


def _facing(model: PartModel, pose: np.ndarray) -> int:
    """Index of the large face that faces the camera most squarely under ``pose``."""
    normals, centres = _face_table(model)
    if len(normals) == 0:
        return -1
    rot, t = pose[:3, :3], pose[:3, 3]
    pc = centres @ rot.T + t
    cos = -np.einsum("ij,ij->i", normals @ rot.T, pc) / np.linalg.norm(pc, axis=1)
    best = int(np.argmax(cos))
    return best if cos[best] > 0.0 else -1


def _turns_from(model: PartModel, k: int) -> list[tuple[np.ndarray, float, float]]:
    """(model-frame transform X, width, length) per confusable face with face ``k`` up: the
    candidate pose is ``pose @ X`` (the same face place, whatever the pose; cached)."""

    def build():
        faces = exact_faces(model)
        fn, fu, fc, fl, fw = faces[k]
        frame = np.column_stack([fu, np.cross(fn, fu), fn])
        out = [(np.eye(4), fw, fl)]
        for i, (gn, gu, gc, gl, gw) in enumerate(faces):
            if i == k:
                continue
            gv = np.cross(gn, gu)
            for axis_to, length, width in ((gu, gl, gw), (gv, gw, gl)):  # either way round
                if abs(length - fl) > CONFUSABLE or abs(width - fw) > CONFUSABLE:
                    continue
                if any(abs(width - w) < 3e-4 and abs(length - ln) < 3e-4 for _, w, ln in out):
                    continue  # a size already there (the opposite face): nothing more to decide
                best = None
                for s in (1.0, -1.0):  # the nearer of the two 180° choices about the normal
                    src = np.column_stack([s * axis_to, np.cross(gn, s * axis_to), gn])
                    turn = frame @ src.T  # model frame: face i's place taken by face k's
                    closeness = float(np.trace(turn))
                    if best is None or closeness > best[0]:
                        best = (closeness, turn)
                x = np.eye(4)
                x[:3, :3] = best[1]
                x[:3, 3] = fc - best[1] @ gc
                out.append((x, width, length))
        return out

    return model.memo(f"turns_from_{k}", build)


def turn_candidates(model: PartModel, pose: np.ndarray) -> list[tuple[np.ndarray, float, float]]:
    """(pose, width, length) with each confusable face up in the camera-facing face's place,
    the given pose first; width and length along the given face's main axis and across it."""
    k = _facing(model, pose)
    if k < 0:
        return []
    return [
        (pose if j == 0 else pose @ x, w, ln) for j, (x, w, ln) in enumerate(_turns_from(model, k))
    ]


def measure_top(
    pose: np.ndarray, model: PartModel, region, intrinsics: Intrinsics
) -> tuple[float, float] | None:
    """(width, length) in m of the colour region on the camera-facing face's plane, along
    that face's cross axis and main axis; None when the region does not cover it."""
    k = _facing(model, pose)
    if k < 0 or region is None:
        return None
    fn, fu, fc, fl, fw = exact_faces(model)[k]
    rot, t = pose[:3, :3], pose[:3, 3]
    n, u, c = rot @ fn, rot @ fu, rot @ fc + t
    v = np.cross(n, u)
    v0, u0, mask = region
    rows, cols = np.nonzero(mask)
    d = np.stack(
        [
            (cols + u0 - intrinsics.cx) / intrinsics.fx,
            (rows + v0 - intrinsics.cy) / intrinsics.fy,
            np.ones(len(rows)),
        ],
        axis=1,
    )
    nd = d @ n
    ok = nd < -1e-3  # rays that meet the plane from the front
    d, nd = d[ok], nd[ok]
    depth = (n @ c) / nd
    rel = d * depth[:, None] - c
    a, b = rel @ u, rel @ v
    area = depth**2 / (intrinsics.fx * intrinsics.fy * -nd)  # a pixel's footprint on the plane
    width = _sliced_extent(b, a, area, fw, fl)
    length = _sliced_extent(a, b, area, fl, fw)
    if width is None:
        return None
    return width, (length if length is not None else fl)


def _sliced_extent(across, along, area, size, size_along) -> float | None:
    """Median over slices along the face of (region area in the slice) / slice length: the
    face's extent ``across``, counted up to ``size``/2 + 8 mm either side of its centre."""
    half = 0.4 * size_along
    keep = (np.abs(along) < half) & (np.abs(across) < size / 2 + 0.008)
    n_slices = max(int(2 * half / SLICE), 1)
    idx = np.minimum(((along[keep] + half) / (2 * half) * n_slices).astype(int), n_slices - 1)
    sums = np.bincount(idx, weights=area[keep], minlength=n_slices) / (2 * half / n_slices)
    filled = sums[sums > 0.5 * size]
    if len(filled) < max(2, n_slices // 2):
        return None
    return float(np.median(filled))


def resolve_turn(
    pose: np.ndarray, model: PartModel, region, intrinsics: Intrinsics
) -> tuple[np.ndarray, bool]:
    """(pose, decided): the candidate whose top size fits the measured one, or the pose given
    (decided False) when the measurement is missing or does not single one out."""
    cands = turn_candidates(model, pose)
    if len(cands) < 2:
        return pose, False
    measured = measure_top(pose, model, region, intrinsics)
    if measured is None:
        return pose, False
    mw, ml = measured
    misfit = np.array([abs(mw - w) + 0.25 * abs(ml - length) for _, w, length in cands])
    order = np.argsort(misfit)
    if misfit[order[0]] > MAX_MISFIT or misfit[order[1]] - misfit[order[0]] < MIN_MARGIN:
        return pose, False
    return cands[order[0]][0], True
