"""The ``PoseEstimator`` interface and the classical estimator (the FPFH + RANSAC baseline
is :mod:`twin.perception.baseline`).

A learned detector replaces the classical one by implementing :class:`PoseEstimator`:
``estimate(observation, models) -> PerceptionResult``; the rest of the studio (snapshots,
the rebuilt twin, the CLI) only sees the result.

:class:`ClassicalEstimator` stages (their times are reported separately):

1. ``roi``: crop to the known bin's interior, off floor and walls; or, with an unknown bin,
   remove every planar patch larger than the largest part (RANSAC planes).
2. ``downsample``: voxel grid (2.5 mm); a coarse depth grid of *all* points for scoring.
3. ``segment``: normals, connected components.
4. ``register``: per instance (alone and joined with its most linked neighbours: an
   L-bracket's legs arrive cut apart), the models its extents and flatness admit; for
   each, principal-axis and plane hypotheses, one batched ICP, visibility-aware scores;
   the best of every point set and model refined with their near-symmetric twins; each
   model's best pose (score × coverage) competes, the winner (score × confidence) explains
   its points, and what it leaves unexplained is clustered again (merged touching parts
   come apart one at a time); an instance no model fits is cut at sharper creases or split
   evenly.
5. ``select``: estimates under ``min_confidence`` or ``min_score`` go; of two that occupy
   the same space the lower-scoring one goes.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from twin.perception.container import ContainerModel
from twin.perception.data import Estimate, Observation, PerceptionResult
from twin.perception.icp import icp_batch
from twin.perception.linalg import apply, to_local
from twin.perception.models import PartModel, dominant_direction
from twin.perception.register import (
    DepthGrid,
    hypotheses,
    plane_hypotheses,
    principal_frame,
    score,
)
from twin.perception.roi import _part_points
from twin.perception.segment import (
    cluster,
    downsample,
    normals_towards_camera,
    split_evenly,
)


class PoseEstimator(ABC):
    """Detects known parts in an observation and estimates their 6DoF poses."""

    name: str = "estimator"

    @abstractmethod
    def estimate(self, observation: Observation, models: list[PartModel]) -> PerceptionResult:
        """One :class:`Estimate` per detected part (pose model → camera)."""


@dataclass
class ClassicalEstimator(PoseEstimator):
    """Principal-axis hypotheses + normal-compatible ICP + visibility-aware scoring."""

    voxel: float = 0.0025  # m
    link: float = 0.0055  # m: neighbours closer than this belong to one instance
    min_points: int = 40  # smallest instance considered (after downsampling)
    min_confidence: float = 0.35
    min_score: float = 30.0  # cells (2 mm): evidence net of violations; junk scores below
    coarse_points: int = 300
    fine_points: int = 500
    score_top: int = 100  # per point set and model, by ICP inliers
    refine_top: int = 3
    coarse_prune: tuple | None = (3, 0.5)  # after 3 ICP steps, drop those under 0.5 × best
    max_splits: int = 4
    max_neighbours: int = 2  # adjacent instances also tried together with an instance
    seed: int = 0
    bin: str = "planes"  # unknown bin: planes | auto | none (see _part_points)
    container: ContainerModel | None = None  # a known container mesh (--bin-model)
    name: str = "classical"

    def estimate(self, observation: Observation, models: list[PartModel]) -> PerceptionResult:
        timings: dict[str, float] = {}
        t = time.perf_counter()
        part_pts = _part_points(observation, models, self.bin, self.container)
        timings["roi"] = time.perf_counter() - (t0 := t)
        t = time.perf_counter()
        down = downsample(part_pts, self.voxel)
        grid = DepthGrid.from_points(
            observation.points, observation.intrinsics, observation.image_size
        )
        timings["downsample"] = time.perf_counter() - t
        t = time.perf_counter()
        instances = []
        normals = np.zeros_like(down)
        if len(down) >= self.min_points:
            normals = normals_towards_camera(down)
            instances = cluster(down, self.link, self.min_points, normals)
        n_instances = len(instances)
        timings["segment"] = time.perf_counter() - t
        t = time.perf_counter()
        rng = np.random.default_rng(self.seed)
        found: list[tuple[Estimate, PartModel]] = []
        claimed = np.zeros(len(down), bool)
        owner = np.full(len(down), -1)
        for k, idx in enumerate(instances):
            owner[idx] = k
        links = _links(down, self.link) if instances else np.zeros((0, 2), int)
        queue = [(idx, 0) for idx in instances]
        while queue:
            idx, depth = queue.pop(0)
            idx = idx[~claimed[idx]]  # an earlier part may have explained some of its points
            if len(idx) < self.min_points:
                continue
            sets = [idx] + [
                np.concatenate([idx, other])
                for other in _neighbours(idx, owner, claimed, links, self.max_neighbours)
            ]
            fit = self._fit(grid, down, normals, sets, models, rng)
            if fit is None:  # fits no model: several parts that segmentation left joined
                if depth < self.max_splits:
                    for sub in self._split(down[idx], normals[idx], models):
                        owner[idx[sub]] = owner.max() + 1
                        queue.append((idx[sub], depth + 1))
                continue
            estimate, model, members, explained = fit
            found.append((estimate, model))
            if estimate.confidence >= self.min_confidence:
                claimed |= _near_surface(down, estimate.pose, model, 0.004)
            claimed[members[explained]] = True
            rest = idx[~claimed[idx]]
            if depth < self.max_splits and len(rest) >= self.min_points:
                for sub in cluster(down[rest], self.link, self.min_points, normals[rest]):
                    owner[rest[sub]] = owner.max() + 1
                    queue.append((rest[sub], depth + 1))
        timings["register"] = time.perf_counter() - t
        t = time.perf_counter()
        estimates = self._select(found)
        timings["select"] = time.perf_counter() - t
        del t0
        return PerceptionResult(
            estimates, timings, len(observation.points), len(part_pts), n_instances, self.name
        )

    # -- stages -----------------------------------------------------------------------------
    def _fit(self, grid, down, normals, sets, models, rng):
        """Best pose over the candidate point sets (the instance, and it with a neighbour).

        Returns (estimate, model, members, explained): the winning set's point indices and
        which of them the pose explains.
        """
        candidates = []  # (score value, set number, model, pose)
        cells = []
        for k, members in enumerate(sets):
            points = down[members]
            _, _, extents = principal_frame(points)
            _, flat = dominant_direction(normals[members])
            planarity = len(flat) / len(points)
            c = np.unique(grid.cells(points))
            cells.append(c[c >= 0])
            coarse = _subsample(len(points), self.coarse_points, rng)
            for model in models:
                if not _plausible(extents, planarity, model):
                    continue
                poses = hypotheses(points, model)
                if len(model.faces) >= 2:  # flat faces at an angle: planes give the rotation
                    poses = poses + plane_hypotheses(points, normals[members], model)
                poses = np.array(poses)
                poses = poses[_distinct(poses, 0.003, 10.0)]  # plane and axis starts overlap
                refined, inliers = icp_batch(
                    points[coarse],
                    normals[members[coarse]],
                    model,
                    poses,
                    iterations=8,
                    return_inliers=True,
                    prune=self.coarse_prune,
                )
                # only the hypotheses ICP could lock onto are rendered and scored
                keep = np.argsort(-inliers)[: self.score_top]
                keep = keep[inliers[keep] >= 0.6 * inliers.max()]
                keep = keep[_distinct(refined[keep])]  # many starts converge to one pose
                for pose in refined[keep]:
                    s = score(grid, model, pose, cells[k], coarse=True)
                    candidates.append((s.value, k, model, pose))
        if not candidates:
            return None
        candidates.sort(key=lambda c: -c[0])
        # of every point set, the best few and the best of every other model: the class is
        # decided on refined poses (a coarse disc can outscore a coarse bracket on its leg,
        # and a union's coarse fit can look good and refine badly)
        groups: dict[tuple[int, int], list] = {}
        for k in range(len(sets)):
            mine = [c for c in candidates if c[1] == k]
            top = mine[: self.refine_top]
            for model in {id(c[2]): c[2] for c in mine}.values():
                if all(c[2] is not model for c in top):
                    top.append(next(c for c in mine if c[2] is model))
            for _, _, model, pose in top:
                # the pose and its near-symmetric twins (an L-bracket with its legs swapped)
                starts = np.concatenate([pose[None], pose @ model.near_symmetries])
                groups.setdefault((k, id(model)), [model, []])[1].append(starts)
        per_model: dict[int, tuple] = {}  # the best pose of every model
        for (k, _), (model, starts) in groups.items():
            members = sets[k]
            fine = members[_subsample(len(members), self.fine_points, rng)]
            starts = np.concatenate(starts)
            refined = icp_batch(
                down[fine],
                normals[fine],
                model,
                starts[_distinct(starts)],  # one candidate's twin can be another candidate
                iterations=10,
                max_distance=(0.008, 0.003),
            )
            for pose in refined[_distinct(refined)]:
                s = score(grid, model, pose, cells[k])
                mine = per_model.get(id(model))
                if mine is None or _pose_rank(s) > _pose_rank(mine[0]):
                    per_model[id(model)] = (s, k, model, pose)
        best = max(per_model.values(), key=lambda b: _final(b[0]))
        s, k, model, pose = best
        members = sets[k]
        local = to_local(pose, down[members])
        dist, _ = model.tree.query(local, k=1, distance_upper_bound=0.005)
        explained = np.isfinite(dist)
        estimate = Estimate(model.name, s.confidence, pose, int(explained.sum()), s.value)
        return estimate, model, members, explained

    def _split(self, points, normals, models) -> list[np.ndarray]:
        """Pieces of an instance too large for any model: at sharper creases, else evenly."""
        pieces = cluster(
            points, self.link, self.min_points, normals, max_concave_deg=20.0, max_convex_deg=40.0
        )
        if len(pieces) > 1:
            return pieces
        _, _, extents = principal_frame(points)
        size = max(m.principal[1][0] for m in models)
        parts = int(np.clip(np.ceil(extents[0] / size), 2, 4))
        labels = split_evenly(points, parts)
        return [
            np.flatnonzero(labels == j)
            for j in range(parts)
            if (labels == j).sum() >= self.min_points
        ]

    def _select(self, found: list[tuple[Estimate, PartModel]]) -> list[Estimate]:
        return select(found, self.min_confidence, self.min_score)


def select(
    found: list[tuple[Estimate, PartModel]],
    min_confidence: float,
    min_score: float,
    stride: int = 1,
) -> list[Estimate]:
    """Non-maximum suppression: best score first; estimates under the thresholds go, and so
    does one with > 30 % of its surface inside a better one (one part, one estimate).
    ``stride``: every n-th surface sample measures the share (a share needs few)."""
    kept: list[tuple[Estimate, PartModel, float]] = []
    for est, model in sorted(found, key=lambda f: -f[0].score):
        if est.confidence < min_confidence or est.score < min_score:
            continue
        pts = apply(est.pose, model.points[::stride])
        box = pts.min(axis=0), pts.max(axis=0)
        if any(_overlap(pts, box, other, om, reach) > 0.3 for other, om, reach in kept):
            continue
        reach = np.linalg.norm(model.points - model.centre, axis=1).max() + 0.003
        kept.append((est, model, reach))
    return [e for e, _, _ in kept]


def _distinct(poses: np.ndarray, move: float = 0.002, turn_deg: float = 4.0) -> np.ndarray:
    """Indices of the poses that differ from every earlier one (by ``move`` m or a turn)."""
    if len(poses) == 0:
        return np.zeros(0, int)
    t, rot = poses[:, :3, 3], poses[:, :3, :3]
    near = np.sum((t[:, None] - t[None]) ** 2, axis=-1) < move * move
    # cos of the angle between two rotations: (trace(Ra^T Rb) - 1) / 2
    turn = (np.einsum("aij,bij->ab", rot, rot) - 1.0) / 2.0 > np.cos(np.deg2rad(turn_deg))
    same = near & turn
    kept: list[int] = []
    for i in range(len(poses)):
        if not same[i, kept].any():
            kept.append(i)
    return np.array(kept, int)


def _links(points: np.ndarray, link: float) -> np.ndarray:
    """(L, 2) index pairs of points closer than ``link`` (before any crease cut)."""
    from scipy.spatial import cKDTree

    return cKDTree(points).query_pairs(link, output_type="ndarray")


def _neighbours(idx, owner, claimed, links, limit: int, bridge: int = 2) -> list[np.ndarray]:
    """Unclaimed points of the (at most ``limit``) instances most linked to ``idx``.

    Links may pass through up to ``bridge`` unowned points: the points on a crease between
    an L-bracket's legs take no links, so its legs touch only through them.
    """
    inside = np.zeros(len(owner), bool)
    inside[idx] = True
    a, b = links[:, 0], links[:, 1]
    reached = inside.copy()
    frontier = inside.copy()
    found = []
    for step in range(bridge + 1):
        cross = frontier[a] != frontier[b]
        other = np.where(frontier[a[cross]], b[cross], a[cross])
        other = other[~reached[other]]
        reached[other] = True
        owned = other[(owner[other] >= 0) & ~claimed[other]]
        found.append(owned)
        frontier = np.zeros(len(owner), bool)
        frontier[other[owner[other] < 0]] = True  # continue through unowned points only
        if step == bridge or not frontier.any():
            break
    other = np.concatenate(found)
    if len(other) == 0:
        return []
    labels, counts = np.unique(owner[other], return_counts=True)
    order = np.argsort(-counts)[:limit]
    out = []
    for lab in labels[order][counts[order] >= 3]:
        members = np.flatnonzero((owner == lab) & ~claimed & ~inside)
        if len(members):
            out.append(members)
    return out


def _subsample(n: int, k: int, rng=None) -> np.ndarray:
    """``k`` of ``n`` indices, evenly strided (deterministic: a fit never depends on the order
    instances came in)."""
    return np.arange(n) if n <= k else np.linspace(0, n - 1, k).astype(int)


def _plausible(extents: np.ndarray, planarity: float, model: PartModel) -> bool:
    """Can an instance of this spread and flatness be (part of) this model?

    Extents: noise and merged neighbours allowed. Planarity (the share of normals within 15°
    of the dominant one) tells curved parts from flat ones: on the benchmark's instances a
    rod's stays under 0.4 in 95 % of cases, while an L-bracket's is 0.42 or more and a flange
    disc's 0.35 or more in 95 % (its rim seen edge-on is the exception); the margins keep
    the ambiguous ones trying both.
    """
    _, m_ext = model.principal
    if extents[0] > 1.1 * model.diameter + 0.008 or extents[1] > 1.25 * m_ext[1] + 0.008:
        return False
    return planarity < 0.55 if not model.faces else planarity >= 0.3


def _near_surface(points: np.ndarray, pose: np.ndarray, model: PartModel, tol: float) -> np.ndarray:
    """Mask of camera-frame ``points`` within ``tol`` of the model surface under ``pose``."""
    centre = pose[:3, :3] @ model.centre + pose[:3, 3]
    radius = np.linalg.norm(model.points - model.centre, axis=1).max() + tol
    near = np.flatnonzero(np.sum((points - centre) ** 2, axis=1) < radius**2)
    out = np.zeros(len(points), bool)
    if len(near):
        local = to_local(pose, points[near])
        dist, _ = model.tree.query(local, k=1, distance_upper_bound=tol)
        out[near[np.isfinite(dist)]] = True
    return out


def _overlap(points, box, other: Estimate, model: PartModel, reach: float) -> float:
    """Fraction of ``points`` (camera frame; ``box`` their (min, max)) inside or on
    ``other``'s model surface (±3 mm); ``reach``: the model's radius about its centre + 3 mm."""
    centre = other.pose[:3, :3] @ model.centre + other.pose[:3, 3]
    if np.any(centre < box[0] - reach) or np.any(centre > box[1] + reach):
        return 0.0  # no point can come within 3 mm of the other's surface
    local = to_local(other.pose, points)
    dist, _ = model.tree.query(local, k=1, distance_upper_bound=0.003)
    return float(np.isfinite(dist).mean())


def _pose_rank(s) -> float:
    """Which of one model's refined poses wins: evidence, discounted when much of the
    instance is unexplained. Not by fit: a pose a few mm short of the part's true outline (an
    L-bracket with its profile turned) predicts fewer cells and so confirms more of them."""
    return s.value * s.coverage


def _final(s) -> float:
    """Which model wins (of the best poses of each): evidence, discounted when much of the
    predicted surface is unconfirmed or much of the instance unexplained (a flange disc laid
    on an L-bracket's leg collects as many cells as the bracket, at half its confidence)."""
    return s.value * s.confidence
