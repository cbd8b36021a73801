"""Small rotation helpers (quaternions are MuJoCo's w, x, y, z)."""

from __future__ import annotations

import math

import mujoco
import numpy as np


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=float).reshape(9))
    return quat


def mat_to_rotvec(mat: np.ndarray) -> np.ndarray:
    """Rotation vector (axis × angle, angle in [0, pi]) of a rotation matrix."""
    quat = mat_to_quat(mat)
    if quat[0] < 0:
        quat = -quat
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` about the unit ``axis``."""
    x, y, z = (float(v) * angle for v in np.asarray(axis, dtype=float))
    return quat_to_mat(np.array(rotvec_quat(x, y, z)))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed random rotation matrix."""
    quat = rng.normal(size=4)
    return quat_to_mat(quat / np.linalg.norm(quat))


def small_random_rotation(rng: np.random.Generator, sigma: float) -> np.ndarray:
    """A rotation about a random axis by a normally distributed angle (sigma in rad)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return rot_about(axis, float(rng.normal(0.0, sigma)))


def swing(frm: np.ndarray, to: np.ndarray) -> np.ndarray:
    """Rotation vector of the shortest rotation turning unit vector ``frm`` onto ``to``."""
    cross = np.cross(frm, to)
    sin = math.sqrt(float(cross @ cross))
    cos = float(frm @ to)
    if sin < 1e-12:
        if cos > 0:
            return np.zeros(3)
        perp = np.cross(frm, [1.0, 0.0, 0.0])
        if perp @ perp < 1e-6:
            perp = np.cross(frm, [0.0, 1.0, 0.0])
        return perp / np.linalg.norm(perp) * math.pi
    return cross * (math.atan2(sin, cos) / sin)


# -- scalar versions for the env's hot path: plain floats beat numpy on 3-vectors -----------


def quat_mul(a: list[float], b: list[float]) -> list[float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]


def rotvec_quat(x: float, y: float, z: float) -> list[float]:
    """Quaternion of the rotation vector (x, y, z) (axis × angle); the only such conversion."""
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return [1.0, 0.0, 0.0, 0.0]
    s = math.sin(0.5 * angle) / angle
    return [math.cos(0.5 * angle), x * s, y * s, z * s]


def quat_axes(q: list[float]) -> tuple[list[float], list[float], list[float]]:
    """The rotated x, y and z axes (the rotation matrix's columns) of a unit quaternion."""
    w, x, y, z = q
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w * n, x * n, y * n, z * n
    return (
        [1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)],
        [2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)],
        [2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)],
    )


def swing3(a: list[float], b: list[float]) -> tuple[list[float], float]:
    """Scalar :func:`swing`: (rotation vector turning unit ``a`` onto unit ``b``, its angle)."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    sin = math.sqrt(cx * cx + cy * cy + cz * cz)
    cos = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if sin < 1e-12:
        if cos > 0:
            return [0.0, 0.0, 0.0], 0.0
        v = swing(np.asarray(a), np.asarray(b))
        return v.tolist(), math.pi
    angle = math.atan2(sin, cos)
    k = angle / sin
    return [cx * k, cy * k, cz * k], angle


def quat_to_rotvec3(q: list[float]) -> tuple[list[float], float]:
    """Scalar rotation vector (and angle in [0, pi]) of a unit quaternion."""
    w, x, y, z = q
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return [0.0, 0.0, 0.0], 0.0
    angle = 2.0 * math.atan2(s, w)
    k = angle / s
    return [x * k, y * k, z * k], angle


def quat_conj(q: list[float]) -> list[float]:
    return [q[0], -q[1], -q[2], -q[3]]
