"""Rigid transforms of point arrays without BLAS.

``points @ rot.T`` on a few hundred thousand points goes to a multi-threaded BLAS gemm; on a
busy two-core machine its threads wait on each other and the product takes 10–100× longer
than the arithmetic. Three broadcast multiply-adds do the same work on one core, always.
"""

from __future__ import annotations

import numpy as np


def transform(points: np.ndarray, rot: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """``points @ rot.T + t`` for (N, 3) points, a 3×3 ``rot`` and an optional (3,) ``t``."""
    out = points[:, :1] * rot[:, 0] + points[:, 1:2] * rot[:, 1] + points[:, 2:3] * rot[:, 2]
    if t is not None:
        out += t
    return out


def apply(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points mapped by a 4×4 pose."""
    return transform(points, pose[:3, :3], pose[:3, 3])


def to_local(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) points brought into the frame of a 4×4 pose: ``(points - t) @ rot``."""
    return transform(points - pose[:3, 3], pose[:3, :3].T)


def dot(points: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``points @ v`` for (N, 3) points and a (3,) vector."""
    return points[:, 0] * v[0] + points[:, 1] * v[1] + points[:, 2] * v[2]


def covariance_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid, 3×3 right-handed principal axes as columns by decreasing spread)."""
    centroid = points.mean(axis=0)
    c = points - centroid
    scatter = np.empty((3, 3))
    for i in range(3):
        for j in range(i, 3):
            scatter[i, j] = scatter[j, i] = float(np.dot(c[:, i], c[:, j]))
    _, vecs = np.linalg.eigh(scatter)
    axes = vecs[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return centroid, axes


def rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """3×3 rotation by ``angle`` about ``axis`` (Rodrigues; no MuJoCo needed)."""
    a = np.asarray(axis, dtype=float)
    a = a / (np.linalg.norm(a) + 1e-300)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """3×3 rotation of a unit quaternion (w, x, y, z), MuJoCo's order; normalised first."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
