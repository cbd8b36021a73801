"""Grasp geometry: errors of a TCP pose against a grasp area, and collision-free grasp plans.

Used by the env (success test and observation), by fills (which parts can be grasped at all)
and by the scripted demonstrator (where to go). Poses are (position (3,), rotation (3, 3)) in
the bin frame; a grasp frame's columns are its x (closing), y (finger width), z (approach).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from twin.parts import GraspArea
from twin.rotations import (
    mat_to_quat,
    quat_mul,
    quat_to_mat,
    rot_about,
    swing3,
)
from twin.scene import Scene

DOWN = np.array([0.0, 0.0, -1.0])
MAX_APPROACH_TILT = math.radians(60.0)  # grasps are approached within this angle of straight down
PREGRASP_DISTANCE = 0.10  # m back from the grasp along the approach axis


def grasp_frame(area: GraspArea, part_pos: np.ndarray, part_rot: np.ndarray):
    """The grasp frame (position, rotation) in the bin frame for a part at the given pose."""
    return part_pos + part_rot @ np.asarray(area.center), part_rot @ area.matrix


class GraspTarget:
    """A grasp area placed in the bin frame, with a fast error query for the env's hot path."""

    __slots__ = ("approach", "area", "free", "goal", "hl", "p", "preferred", "x", "y", "z")

    def __init__(self, area: GraspArea, g_pos: np.ndarray, g_rot: np.ndarray, planned=None) -> None:
        self.area, self.free, self.hl = area, area.free_axis, area.half_length
        self.p = np.asarray(g_pos, float).tolist()
        self.x, self.y, self.z = np.asarray(g_rot, float).T.tolist()
        # The pose to steer towards: a planned collision-free grasp (position, rotation) if
        # given, else the most top-down allowed grasp; with its 180° twin about the approach.
        if planned is None:
            cands = candidate_grasps(area, np.asarray(g_pos, float), np.asarray(g_rot, float))
            planned = cands[0] if cands else (np.asarray(g_pos, float), np.asarray(g_rot, float))
        self.goal = np.asarray(planned[0], float).tolist()
        self.approach = np.asarray(planned[1], float)[:, 2].tolist()  # the same for both twins
        q = mat_to_quat(np.asarray(planned[1], float)).tolist()
        self.preferred = (q, quat_mul(q, [0.0, 0.0, 0.0, 1.0]))

    def error(self, tp: list[float], ty: list[float], tz: list[float]):
        """(vector TCP -> nearest grasp point, its length, rotation vector, angle left).

        ``tp`` is the TCP position, ``ty``/``tz`` its y and z axes, all in the bin frame. With
        no free axis the rotation vector is the sum of the approach and finger-axis corrections
        (exact when either is zero, close for small errors).
        """
        p, gy = self.p, self.y
        along = (tp[0] - p[0]) * gy[0] + (tp[1] - p[1]) * gy[1] + (tp[2] - p[2]) * gy[2]
        hl = self.hl
        along = hl if along > hl else (-hl if along < -hl else along)
        e = [
            p[0] + gy[0] * along - tp[0],
            p[1] + gy[1] * along - tp[1],
            p[2] + gy[2] * along - tp[2],
        ]
        dist = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if self.free == "z":
            rot, angle = swing3(tz, self.z)
            return e, dist, rot, angle
        if ty[0] * gy[0] + ty[1] * gy[1] + ty[2] * gy[2] < 0:
            gy = [-gy[0], -gy[1], -gy[2]]
        rot, angle = swing3(ty, gy)
        if self.free is None:
            rot_z, angle_z = swing3(tz, self.z)
            rot = [rot[0] + rot_z[0], rot[1] + rot_z[1], rot[2] + rot_z[2]]
            angle = max(angle, angle_z)
        return e, dist, rot, angle

    def guidance(self, tp: list[float], tq: list[float]):
        """(vector TCP -> goal grasp point, its length, rotation vector to the goal grasp
        orientation or its 180° twin, whichever is nearer, the angle of that rotation).

        The grasp area allows many poses (a rod may be gripped anywhere along its band, from
        any side about its axis); steering towards "any of them" gives a learner no single
        direction, so guidance leads to one definite grasp: the planned one. Every step calls
        this: :func:`quat_mul` (goal x conj(tq)) and :func:`quat_to_rotvec3` are written out
        here, the same operations in the same order, without their calls and lists.
        """
        g = self.goal
        e = [g[0] - tp[0], g[1] - tp[1], g[2] - tp[2]]
        dist = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        bw, bx, by, bz = tq[0], -tq[1], -tq[2], -tq[3]
        best_rot, best_angle = [0.0, 0.0, 0.0], math.inf
        for aw, ax, ay, az in self.preferred:
            w = aw * bw - ax * bx - ay * by - az * bz
            x = aw * bx + ax * bw + ay * bz - az * by
            y = aw * by - ax * bz + ay * bw + az * bx
            z = aw * bz + ax * by - ay * bx + az * bw
            if w < 0:
                w, x, y, z = -w, -x, -y, -z
            s = math.sqrt(x * x + y * y + z * z)
            if s < 1e-12:
                rot, angle = [0.0, 0.0, 0.0], 0.0
            else:
                angle = 2.0 * math.atan2(s, w)
                k = angle / s
                rot = [x * k, y * k, z * k]
            if angle < best_angle:  # the first unless its twin is strictly nearer
                best_rot, best_angle = rot, angle
        return e, dist, best_rot, best_angle


def candidate_grasps(area: GraspArea, g_pos: np.ndarray, g_rot: np.ndarray):
    """Allowed TCP poses of a grasp area, most natural first (near the middle, near vertical)."""
    if area.free_axis == "y":
        # turn about the rod axis so that the approach is as close to straight down as possible
        b, a = g_rot[:, 0] @ DOWN, g_rot[:, 2] @ DOWN
        base = rot_about(g_rot[:, 1], math.atan2(b, a)) @ g_rot
        turns = [(g_rot[:, 1], t) for t in (0.0, 0.26, -0.26, 0.52, -0.52)]
    elif area.free_axis == "z":
        base = g_rot
        turns = [(g_rot[:, 2], k * math.pi / 8) for k in range(8)]
    else:
        base, turns = g_rot, [(g_rot[:, 2], 0.0)]
    slides = [0.0] if area.half_length == 0 else [0.0, 0.5, -0.5, 1.0, -1.0]
    out = []
    for axis, turn in turns:
        rot = rot_about(axis, turn) @ base if turn else base
        if math.acos(min(1.0, float(rot[:, 2] @ DOWN))) > MAX_APPROACH_TILT:
            continue
        for s in slides:
            out.append((g_pos + rot[:, 1] * (s * area.half_length), rot))
    return out


class CollisionProbe:
    """Asks "would the gripper at this pose touch anything?" on a private copy of the model.

    ``clearance`` inflates the gripper (MuJoCo geom margin) so that a plan keeps its distance.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.model = copy.copy(scene.model)
        self.data = mujoco.MjData(self.model)
        self._clearance = -1.0

    def load(self, part_qpos: np.ndarray) -> None:
        for i, adr in enumerate(self.scene.part_qpos):
            self.data.qpos[adr : adr + 7] = part_qpos[i]

    def collides(
        self, pos: np.ndarray, rot: np.ndarray, clearance: float = 0.0, spare: int | None = None
    ) -> bool:
        """Contact, or nearer than ``clearance`` to anything but the ``spare`` part slot (the
        part being grasped, which the fingers straddle closely by design: only a real contact
        with it counts)."""
        if clearance != self._clearance:
            self.model.geom_margin[self.scene.gripper_geoms] = clearance
            self._clearance = clearance
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot).ravel())
        self.scene.place_gripper(self.data, pos, quat)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        d = self.data
        if d.ncon == 0:
            return False
        if spare is None:
            return True
        geom_part = self.scene.geom_part
        for c in d.contact[: d.ncon]:
            if c.dist < 0 or (geom_part[c.geom1] != spare and geom_part[c.geom2] != spare):
                return True
        return False

    def path_free(
        self, pos: np.ndarray, rot: np.ndarray, clearance: float, spare: int | None = None
    ) -> bool:
        """The grasp pose and the straight approach to it from the pre-grasp pose are free."""
        approach = rot[:, 2]
        for back in (0.0, 0.01, 0.025, 0.05, 0.075, PREGRASP_DISTANCE):
            if self.collides(pos - approach * back, rot, clearance, spare):
                return False
        return True


@dataclass(frozen=True)
class GraspPlan:
    """A collision-free grasp pose and the clearance it keeps from neighbours."""

    position: np.ndarray
    rotation: np.ndarray
    clearance: float

    @property
    def pregrasp(self) -> np.ndarray:
        return self.position - self.rotation[:, 2] * PREGRASP_DISTANCE


CLEARANCES = (0.020, 0.012, 0.006, 0.003, 0.001)  # m, most to least comfortable


def plan_grasp(
    probe: CollisionProbe,
    area: GraspArea,
    part_pos: np.ndarray,
    part_rot: np.ndarray,
    part: int | None = None,
) -> GraspPlan | None:
    """The most natural grasp of a part whose approach is free, keeping the most clearance
    from everything else (``part``: the slot being grasped, see :meth:`CollisionProbe.collides`)."""
    g_pos, g_rot = grasp_frame(area, part_pos, part_rot)
    candidates = candidate_grasps(area, g_pos, g_rot)
    for clearance in CLEARANCES:
        for pos, rot in candidates:
            if probe.path_free(pos, rot, clearance, part):
                return GraspPlan(pos, rot, clearance)
    return None


def plan_fill_grasps(scene: Scene, qpos: np.ndarray, in_bin: np.ndarray):
    """Per part slot: the clearance (m) its best collision-free grasp keeps (0: none) and that
    grasp's TCP pose in the part frame (position + quaternion; zeros where there is none)."""
    probe = CollisionProbe(scene)
    probe.load(qpos)
    clearance = np.zeros(scene.n_parts)
    grasp = np.zeros((scene.n_parts, 7))
    for i in np.flatnonzero(in_bin):
        part_rot = quat_to_mat(qpos[i, 3:])
        plan = plan_grasp(probe, scene.specs[i].grasp, qpos[i, :3], part_rot, part=int(i))
        if plan is not None:
            clearance[i] = plan.clearance
            grasp[i, :3] = part_rot.T @ (plan.position - qpos[i, :3])
            grasp[i, 3:] = mat_to_quat(part_rot.T @ plan.rotation)
    return clearance, grasp
