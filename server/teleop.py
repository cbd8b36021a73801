"""Teleop input mapping: keys, TCP targets and WebXR controller poses become env actions.

Every function returns an action in the env's action space (``Box(-1, 1, (6,))``: translation
xyz then rotation vector xyz, each scaled to the env's per-step limits), so what is recorded is
exactly what the env applied.

- **Keys** (docs/api.md keymap, chosen to avoid viser's W/A/S/D/Q/E/arrow camera keys): one
  full-scale step on one axis per press.
- **Targets** (the viser gizmo, REST ``target``, the XR clutch): :func:`servo_action` moves
  the TCP toward a pose within the per-step limits; :data:`REACHED_POSITION` and
  :data:`REACHED_ANGLE` say when the target counts as reached (then the loop stops stepping).
- **WebXR**: :class:`XrClutch` maps the controller's grip pose (XR ``local-floor``, y up) to a
  world target relative to where the squeeze began: XR x → world x, XR y → world z,
  XR z → world −y.
"""

from __future__ import annotations

import math

import numpy as np

from twin.rotations import mat_to_quat, mat_to_rotvec, quat_to_mat

KEYMAP: dict[str, tuple[int, float, str]] = {
    "I": (0, 1.0, "+x"),
    "K": (0, -1.0, "-x"),
    "J": (1, 1.0, "+y"),
    "L": (1, -1.0, "-y"),
    "U": (2, 1.0, "up (+z)"),
    "O": (2, -1.0, "down (-z)"),
    "Y": (3, 1.0, "roll + (about x)"),
    "H": (3, -1.0, "roll - (about x)"),
    "T": (4, 1.0, "pitch + (about y)"),
    "G": (4, -1.0, "pitch - (about y)"),
    "N": (5, 1.0, "yaw + (about z)"),
    "M": (5, -1.0, "yaw - (about z)"),
}
RECORD_KEY = "R"
REACHED_POSITION = 0.0005  # m: a target closer than this is reached
REACHED_ANGLE = math.radians(0.5)
XR_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class TeleopError(ValueError):
    """An input cannot be turned into an action (unknown key, bad pose)."""


def key_action(key: str) -> np.ndarray:
    """The action of one key press of the keymap (case-insensitive)."""
    entry = KEYMAP.get(key.upper())
    if entry is None:
        keys = " ".join(sorted(KEYMAP))
        raise TeleopError(f"key {key!r} is not in the keymap ({keys}; R toggles recording)")
    axis, sign, _ = entry
    action = np.zeros(6, dtype=np.float32)
    action[axis] = sign
    return action


def servo_action(
    position: np.ndarray,
    rotation: np.ndarray,
    target_position: np.ndarray,
    target_rotation: np.ndarray,
    max_translation: float,
    max_rotation: float,
) -> np.ndarray | None:
    """One step's action from the TCP pose toward a target pose, or None when it is reached.

    Translation and rotation are each scaled down as a whole (direction kept) to the per-step
    limits; the rotation is the world-frame rotation vector the env premultiplies.
    """
    delta = np.asarray(target_position, float) - np.asarray(position, float)
    rotvec = mat_to_rotvec(np.asarray(target_rotation, float) @ np.asarray(rotation, float).T)
    dist, angle = float(np.linalg.norm(delta)), float(np.linalg.norm(rotvec))
    if dist < REACHED_POSITION and angle < REACHED_ANGLE:
        return None
    trans = delta / max_translation
    norm = float(np.linalg.norm(trans))
    if norm > 1.0:
        trans /= norm
    rot = rotvec / max_rotation
    peak = float(np.abs(rot).max())
    if peak > 1.0:
        rot /= peak
    if dist < REACHED_POSITION:
        trans[:] = 0.0
    if angle < REACHED_ANGLE:
        rot[:] = 0.0
    return np.clip(np.concatenate([trans, rot]), -1.0, 1.0).astype(np.float32)


def xyzw_to_matrix(xyzw) -> np.ndarray:
    x, y, z, w = (float(v) for v in xyzw)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-6:
        raise TeleopError("xyzw must be a finite, non-zero quaternion")
    return quat_to_mat(np.array([w, x, y, z]) / norm)


class XrClutch:
    """Relative motion while the squeeze button is held.

    ``update`` takes one XR pose message and returns the world target pose (position,
    rotation matrix) or None when the clutch is open. On the squeeze's rising edge it
    remembers the controller pose and the TCP pose; later poses move the target by the
    controller's motion since then, mapped to the world frame.
    """

    def __init__(self) -> None:
        self._anchor: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def engaged(self) -> bool:
        return self._anchor is not None

    def release(self) -> None:
        self._anchor = None

    def update(
        self, position, xyzw, squeeze: bool, tcp_position: np.ndarray, tcp_rotation: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        if not squeeze:
            self._anchor = None
            return None
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise TeleopError("position must be 3 finite numbers")
        r = xyzw_to_matrix(xyzw)
        if self._anchor is None:
            self._anchor = (p, r, np.asarray(tcp_position, float), np.asarray(tcp_rotation, float))
        p0, r0, t0, tr0 = self._anchor
        target_p = t0 + XR_TO_WORLD @ (p - p0)
        delta_world = XR_TO_WORLD @ (r @ r0.T) @ XR_TO_WORLD.T
        return target_p, delta_world @ tr0


def pose_dict(position: np.ndarray, rotation: np.ndarray) -> dict[str, list[float]]:
    return {"position": np.asarray(position).tolist(), "wxyz": mat_to_quat(rotation).tolist()}
