"""Real-robot hand-off: TCP targets as ROS 2 `geometry_msgs/msg/PoseStamped` on a Zenoh key.

zenoh-bridge-ros2dds maps the ROS 2 topic `/avstudio/robot/tcp_target` to the Zenoh key
`avstudio/robot/tcp_target` (the default here) and carries the payload as is, so what we put is
the message in CDR, exactly as a ROS 2 publisher would write it (little-endian, with the 4-byte
encapsulation header; 84 bytes for frame id "world"). A robot-side ROS 2 node subscribes to
the topic; see docs/closed_loop.md for the bridge command.

    handoff = TcpTargetPublisher(session, frame_id="base_link", base_from_world=(p, wxyz))
    handoff.publish(position, wxyz, source="policy")      # or source="operator"
    handoff.publish_pose_matrix(*env.unwrapped.tcp_pose())  # the twin's (position, R)

Poses come in the twin's world frame (metres, MuJoCo's w, x, y, z quaternions); an optional
fixed `base_from_world` transform maps them to the robot's base frame first. The stamp is wall
time. Non-finite numbers and zero quaternions are refused with `HandoffError` (a robot must
never receive NaN); quaternions are normalised. The source ("policy" / "operator") travels as
a Zenoh attachment, so a bridge ignores it and Zenoh-side tools can still tell them apart.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

from server.core.errors import Invalid

DEFAULT_KEY = "avstudio/robot/tcp_target"
MESSAGE_TYPE = "geometry_msgs/msg/PoseStamped"
SOURCES = ("policy", "operator")
_TYPES = get_typestore(Stores.ROS2_HUMBLE)
_Time = _TYPES.types["builtin_interfaces/msg/Time"]
_Header = _TYPES.types["std_msgs/msg/Header"]
_Point = _TYPES.types["geometry_msgs/msg/Point"]
_Quaternion = _TYPES.types["geometry_msgs/msg/Quaternion"]
_Pose = _TYPES.types["geometry_msgs/msg/Pose"]
_PoseStamped = _TYPES.types[MESSAGE_TYPE]


class HandoffError(Invalid, ValueError):
    """A pose that must not reach a robot (NaN, inf, zero quaternion, wrong shape)."""


def _vector(values: Any, n: int, name: str) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise HandoffError(f"{name} must be {n} numbers") from None
    if array.shape != (n,) or not np.all(np.isfinite(array)):
        raise HandoffError(f"{name} must be {n} finite numbers, got {values!r}")
    return array


def _unit_quat(wxyz: Any) -> np.ndarray:
    quat = _vector(wxyz, 4, "wxyz")
    norm = float(np.linalg.norm(quat))
    if norm < 1e-9:
        raise HandoffError("wxyz is a zero quaternion")
    return quat / norm


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _rotate(quat: np.ndarray, vector: np.ndarray) -> np.ndarray:
    conj = quat * np.array([1.0, -1.0, -1.0, -1.0])
    return _quat_mul(_quat_mul(quat, np.concatenate([[0.0], vector])), conj)[1:]


def _mat_to_wxyz(rotation: Any) -> np.ndarray:
    m = np.asarray(rotation, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise HandoffError("rotation must be a finite 3×3 matrix")
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return _unit_quat(q)


def pose_stamped_cdr(
    position: Sequence[float], wxyz: Sequence[float], frame_id: str, stamp: float
) -> bytes:
    """One `geometry_msgs/msg/PoseStamped` in ROS 2 CDR (serialized with rosbags)."""
    p = _vector(position, 3, "position")
    w, x, y, z = _unit_quat(wxyz)
    if not math.isfinite(stamp) or stamp < 0:
        raise HandoffError(f"stamp must be a finite time >= 0, got {stamp!r}")
    sec = int(stamp)
    nanosec = min(round((stamp - sec) * 1e9), 999_999_999)
    message = _PoseStamped(
        header=_Header(stamp=_Time(sec=sec, nanosec=nanosec), frame_id=str(frame_id)),
        pose=_Pose(
            position=_Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=_Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
        ),
    )
    return bytes(_TYPES.serialize_cdr(message, MESSAGE_TYPE))


class TcpTargetPublisher:
    """Puts TCP targets on `key` as PoseStamped CDR; see the module docstring."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str = DEFAULT_KEY,
        *,
        frame_id: str = "world",
        base_from_world: tuple[Sequence[float], Sequence[float]] | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.key, self.frame_id, self.clock = key, frame_id, clock
        self._publisher = session.declare_publisher(
            key,
            encoding=zenoh.Encoding.APPLICATION_CDR.with_schema(MESSAGE_TYPE),
            congestion_control=zenoh.CongestionControl.DROP,  # the newest target is what counts
        )
        self._offset = self._rotation = None
        if base_from_world is not None:
            self._offset = _vector(base_from_world[0], 3, "base_from_world position")
            self._rotation = _unit_quat(base_from_world[1])
        self.published = 0

    def to_base(self, position: Sequence[float], wxyz: Sequence[float] | np.ndarray) -> tuple:
        """A world-frame pose in the robot base frame (unchanged without `base_from_world`)."""
        p, q = _vector(position, 3, "position"), _unit_quat(wxyz)
        if self._rotation is None:
            return p, q
        return _rotate(self._rotation, p) + self._offset, _quat_mul(self._rotation, q)

    def publish(
        self, position: Sequence[float], wxyz: Sequence[float] | np.ndarray, source: str = "policy"
    ) -> bytes:
        """Put one target; returns the CDR bytes sent."""
        if source not in SOURCES:
            raise HandoffError(f"source must be one of {SOURCES}, not {source!r}")
        p, q = self.to_base(position, wxyz)
        payload = pose_stamped_cdr(p, q, self.frame_id, self.clock())
        self._publisher.put(payload, attachment=json.dumps({"source": source}).encode())
        self.published += 1
        return payload

    def publish_pose_matrix(self, position: Sequence[float], rotation: Any, source: str = "policy"):
        """Like `publish`, from a rotation matrix (what `BinPickingEnv.tcp_pose()` returns)."""
        return self.publish(position, _mat_to_wxyz(rotation), source)

    def close(self) -> None:
        self._publisher.undeclare()
