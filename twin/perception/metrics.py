"""Pose error metrics that respect the part's symmetries.

- :func:`add_s` (ADD-S, Hinterstoisser et al.): mean distance from each model point under the
  estimate to the *closest* model point under the truth. Blind to every symmetry, real or not:
  a flange disc turned upside down can pass, since only its hub moves.
- :func:`add_sym`: ADD (mean distance between the *same* model points) minimised over the
  part's true symmetry group: 0 for any symmetric twin of the truth, large for a flip the part
  does not have. Stricter than ADD-S.
- :func:`pose_errors`: translation error of the symmetry centre and the rotation angle to the
  nearest symmetric twin of the truth (for a continuous axis: the angle between the axes).

Poses are 4×4 model → frame transforms (any common frame).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from twin.perception.models import PartModel


def _apply(pose: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ pose[:3, :3].T + pose[:3, 3]


def add_s(model: PartModel, estimate: np.ndarray, truth: np.ndarray) -> float:
    """ADD-S in metres."""
    est = _apply(estimate, model.points)
    dist, _ = cKDTree(_apply(truth, model.points)).query(est, k=1)
    return float(dist.mean())


def add_sym(model: PartModel, estimate: np.ndarray, truth: np.ndarray) -> float:
    """ADD minimised over the symmetry group, in metres."""
    truth_pts = _apply(truth, model.points)
    best = np.inf
    for g in model.symmetry.group():
        est = _apply(estimate @ g, model.points)
        best = min(best, float(np.linalg.norm(est - truth_pts, axis=1).mean()))
    return best


def rotation_error(model: PartModel, r_est: np.ndarray, r_true: np.ndarray) -> float:
    """Angle (rad) from ``r_est`` to the nearest rotation equivalent to ``r_true``."""
    sym = model.symmetry
    best = np.pi
    for d in sym.discrete:
        if sym.axis is not None:
            a_est, a_true = r_est @ d @ sym.axis, r_true @ sym.axis
            angle = np.arccos(np.clip(a_est @ a_true, -1.0, 1.0))
        else:
            rel = (r_est @ d).T @ r_true
            angle = np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
        best = min(best, float(angle))
    return best


def pose_errors(model: PartModel, estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(translation error of the symmetry centre in m, symmetry-aware rotation error in rad)."""
    c = model.symmetry.centre
    t_err = float(np.linalg.norm(_apply(estimate, c[None])[0] - _apply(truth, c[None])[0]))
    return t_err, rotation_error(model, estimate[:3, :3], truth[:3, :3])


def symmetry_group(model: PartModel, given: np.ndarray | None = None) -> np.ndarray:
    """(G, 4, 4) symmetry transforms of the model frame: ``given`` (a dataset's models_info)
    or the model's own group (found on its samples)."""
    return model.symmetry.group() if given is None or len(given) == 0 else np.asarray(given)


def mssd(
    model: PartModel, estimate: np.ndarray, truth: np.ndarray, group: np.ndarray | None = None
) -> float:
    """Maximum symmetry-aware surface distance (BOP's MSSD), in metres.

    The largest distance between the *same* model points, minimised over the symmetries: a
    box turned 90° about its long axis is caught even when its cross-section is nearly square
    (ADD-S lets it pass), unless that turn is one of its symmetries.
    """
    truth_pts = _apply(truth, model.points)
    best = np.inf
    for g in symmetry_group(model, group):
        est = _apply(estimate @ g, model.points)
        best = min(best, float(np.linalg.norm(est - truth_pts, axis=1).max()))
    return best


def rotation_error_group(estimate: np.ndarray, truth: np.ndarray, group: np.ndarray) -> float:
    """Angle (rad) from the estimate's rotation to the nearest symmetric twin of the truth's."""
    rel = np.einsum("gji,jk->gik", estimate[:3, :3] @ group[:, :3, :3], truth[:3, :3])
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos.max(), -1.0, 1.0)))
