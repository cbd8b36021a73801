"""Score an estimator on a BOP-format dataset: recall and precision of visible instances.

Visibility is BOP's ``visib_fract``: each true instance's model is rendered alone at its true
pose; a rendered pixel is visible when the measured depth there is missing or not more than
``delta`` (15 mm) in front of the rendered surface. An instance counts when at least
``min_visib`` of its rendered pixels are visible.

An estimate *matches* a true instance of its class when ADD-S < 10 % of the diameter
(greedy, best pairs first, each used once); recall = matched visible instances / visible
instances; precision = matched estimates / (matched + unmatched) estimates, where an estimate
matching an instance below ``min_visib`` counts neither way. Rotation-strict: matched *and*
MSSD < 10 % of the diameter under the model's symmetries (from models_info, else found on the
mesh), so a box turned 90° about its long axis fails even when ADD-S lets it pass.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.perception.bop import BopImage, iter_images, read_models, split_dir
from twin.perception.data import Observation
from twin.perception.estimator import PoseEstimator
from twin.perception.io import Intrinsics, depth_to_cloud, load_color, load_depth
from twin.perception.metrics import add_s, mssd, rotation_error_group, symmetry_group
from twin.perception.models import PartModel, get_model


@dataclass(frozen=True)
class EvalConfig:
    min_visib: float = 0.5
    delta: float = 0.015  # m
    add_s_frac: float = 0.1
    mssd_frac: float = 0.1
    limit: int | None = None  # images


def render_depth(model: PartModel, pose: np.ndarray, K: np.ndarray, shape) -> np.ndarray:
    """Z-depth (m, 0 = none) of the model alone at ``pose`` (model → camera)."""
    import open3d as o3d

    h, w = shape
    verts = np.asarray(model.mesh.vertices) @ pose[:3, :3].T + pose[:3, 3]
    out = np.zeros((h, w), np.float32)
    if (verts[:, 2] <= 1e-3).any():
        return out
    u = verts[:, 0] / verts[:, 2] * K[0, 0] + K[0, 2]
    v = verts[:, 1] / verts[:, 2] * K[1, 1] + K[1, 2]
    u0, u1 = max(int(u.min()) - 1, 0), min(int(u.max()) + 2, w)
    v0, v1 = max(int(v.min()) - 1, 0), min(int(v.max()) + 2, h)
    if u0 >= u1 or v0 >= v1:
        return out
    uu, vv = np.meshgrid(np.arange(u0, u1), np.arange(v0, v1))
    dirs = np.stack(
        [(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu, float)], -1
    ).reshape(-1, 3)
    rays = np.hstack([np.zeros_like(dirs), dirs]).astype(np.float32)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(
        o3d.core.Tensor(verts.astype(np.float32)),
        o3d.core.Tensor(np.asarray(model.mesh.faces, np.uint32)),
    )
    t = rc.cast_rays(o3d.core.Tensor(rays), nthreads=1)["t_hit"].numpy()
    out[v0:v1, u0:u1] = np.where(np.isfinite(t), t, 0.0).reshape(v1 - v0, u1 - u0)
    return out


def visib_fract(rendered: np.ndarray, measured: np.ndarray, delta: float) -> float:
    mask = rendered > 0
    if not mask.any():
        return 0.0
    seen = (measured[mask] == 0) | (rendered[mask] - measured[mask] <= delta)
    return float(seen.mean())


def _match(estimates, image: BopImage, models_by_id, cfg: EvalConfig):
    """Greedy ADD-S matching; {gt index: (estimate index, ADD-S)}."""
    pairs = []
    for k, inst in enumerate(image.gt):
        model = models_by_id[inst.obj_id]
        centre = inst.pose[:3, :3] @ model.centre + inst.pose[:3, 3]
        for j, est in enumerate(estimates):
            if est.name != model.name:
                continue
            c = est.pose[:3, :3] @ model.centre + est.pose[:3, 3]
            if np.linalg.norm(c - centre) > 1.1 * model.diameter:
                continue
            pairs.append((add_s(model, est.pose, inst.pose), k, j))
    pairs.sort()
    used_gt: dict[int, tuple[int, float]] = {}
    used_est: set[int] = set()
    for dist, k, j in pairs:
        model = models_by_id[image.gt[k].obj_id]
        if k in used_gt or j in used_est or dist >= cfg.add_s_frac * model.diameter:
            continue
        used_gt[k] = (j, dist)
        used_est.add(j)
    return used_gt


def evaluate_bop(
    root: str | Path,
    estimator: PoseEstimator,
    *,
    split: str | None = None,
    models_dir: str | Path | None = None,
    config: EvalConfig = EvalConfig(),
    observe=None,
    color_estimator: PoseEstimator | None = None,
) -> dict:
    """The scores of ``estimator`` on the BOP set at ``root`` (see the module docstring).

    ``observe(image, depth, intrinsics) -> Observation`` may replace the default
    (depth → camera-frame cloud, unknown bin). ``color_estimator`` runs instead of
    ``estimator`` on images with a colour image (given to it aligned with the depth).
    """
    root = Path(root)
    folder = split_dir(root, split)
    bop_models = read_models(
        folder if split is None else root, Path(models_dir) if models_dir else None
    )
    models_by_id = {i: get_model(m.path, m.name, units="mm") for i, m in bop_models.items()}
    groups = {i: symmetry_group(models_by_id[i], m.symmetries) for i, m in bop_models.items()}
    models = list(models_by_id.values())
    rows, times, n_est, n_tp, n_fp = [], [], 0, 0, 0
    scenes = set()
    for n, image in enumerate(iter_images(folder)):
        if config.limit is not None and n >= config.limit:
            break
        scenes.add(image.scene_id)
        intr = Intrinsics(image.K[0, 0], image.K[1, 1], image.K[0, 2], image.K[1, 2])
        depth, intr = load_depth(image.depth_path, depth_scale=image.depth_scale_m, intrinsics=intr)
        use = estimator
        if observe is not None:
            obs = observe(image, depth, intr)
        else:
            points, pixels = depth_to_cloud(depth, intr)
            color = None
            if color_estimator is not None and image.rgb_path is not None:
                color, use = load_color(image.rgb_path, depth.shape), color_estimator
            obs = Observation(
                points,
                intrinsics=intr,
                image_size=(depth.shape[1], depth.shape[0]),
                color=color,
                pixels=pixels,
            )
        started = time.perf_counter()
        result = use.estimate(obs, models)
        times.append(time.perf_counter() - started)
        estimates = result.estimates
        match = _match(estimates, image, models_by_id, config)
        visib = [
            visib_fract(
                render_depth(models_by_id[g.obj_id], g.pose, image.K, depth.shape),
                depth,
                config.delta,
            )
            for g in image.gt
        ]
        ignored = set()
        for k, inst in enumerate(image.gt):
            model = models_by_id[inst.obj_id]
            if visib[k] < config.min_visib:
                if k in match:
                    ignored.add(match[k][0])
                continue
            row = {
                "scene": image.scene_id,
                "im": image.im_id,
                "class": model.name,
                "visib": round(visib[k], 3),
                "hit": k in match,
                "strict": False,
            }
            if k in match:
                est = estimates[match[k][0]]
                m = mssd(model, est.pose, inst.pose, groups[inst.obj_id])
                row.update(
                    add_s_mm=round(match[k][1] * 1000, 3),
                    mssd_mm=round(m * 1000, 3),
                    r_err_deg=round(
                        float(
                            np.degrees(
                                rotation_error_group(est.pose, inst.pose, groups[inst.obj_id])
                            )
                        ),
                        3,
                    ),
                    strict=m < config.mssd_frac * model.diameter,
                )
            rows.append(row)
        matched = {j for j, _ in match.values()}
        n_est += len(estimates) - len(ignored)
        n_tp += len(matched - ignored)
        n_fp += len(set(range(len(estimates))) - matched)
    return summarize(rows, times, n_est, n_tp, n_fp, len(scenes), config)


def summarize(rows, times, n_est, n_tp, n_fp, n_scenes, config) -> dict:
    def block(rs):
        hits = [r for r in rs if r["hit"]]
        return {
            "visible": len(rs),
            "recall": round(len(hits) / len(rs), 4) if rs else None,
            "rotation_strict_recall": round(sum(r["strict"] for r in rs) / len(rs), 4)
            if rs
            else None,
            "add_s_mm_median": round(float(np.median([r["add_s_mm"] for r in hits])), 3)
            if hits
            else None,
            "mssd_mm_median": round(float(np.median([r["mssd_mm"] for r in hits])), 3)
            if hits
            else None,
            "r_err_deg_median": round(float(np.median([r["r_err_deg"] for r in hits])), 3)
            if hits
            else None,
        }

    out = {
        "scenes": n_scenes,
        "images": len(times),
        **block(rows),
        "estimates": n_est,
        "true_positives": n_tp,
        "false_positives": n_fp,
        "precision": round(n_tp / n_est, 4) if n_est else None,
        "time_s": {
            "mean": round(float(np.mean(times)), 4) if times else None,
            "median": round(float(np.median(times)), 4) if times else None,
            "max": round(float(np.max(times)), 4) if times else None,
        },
        "min_visib": config.min_visib,
        "per_class": {
            c: block([r for r in rows if r["class"] == c])
            for c in sorted({r["class"] for r in rows})
        },
    }
    return out
