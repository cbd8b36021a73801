"""Choosing a grasp that twin v2 would count: free all the way in, and held by the lift check.

Twin v2 (:mod:`twin.env_v2`) ends an episode at the first step whose pose puts the target's
grasp segment between the finger pads (fingertips ``grasp_depth`` past it) and then lets the
close-and-lift physics check (:class:`twin.lift_check.LiftCheck`) decide. The env's goal grasp
is the fill's plan, whose approach was checked down to depth 0 only (not into the window), and
whose depth falls back to 7 mm where every tried depth touches something; some such goals
collide on the last millimetres or slip out of the jaws. An operator who sees the scene picks
another grasp then. :class:`HeldGraspChooser` does that for the scripted demonstrator in v2,
and for twin v3's grasp planner (:mod:`twin.env_v3`, whose goal is therefore its choice):

1. Options, in order: the env's goal (so that demos follow the observation's goal whenever it
   works), then every allowed grasp of the part (:func:`twin.grasping.candidate_grasps`: most
   natural first) at each of ``DEPTHS``.
2. An option is *free* when the gripper touches nothing (contact test, no margin) at poses
   sampled along its straight approach: every 0.5 mm through the window's last step, every
   2 mm over the last 3 cm, every centimetre back to the pre-grasp point and up from there to
   the safe height; at the stage (where the last step starts, 1 mm short of the window) also
   0.4 mm off it across and along the fingers (the demonstrator's noise there; the last step
   itself is exact). The pre-grasp point must lie inside the bin's footprint (the env
   clamps the TCP there).
3. The first free option the lift check holds is chosen (at most ``MAX_LIFT_CHECKS`` checks,
   about 9 ms each); none: the first free one; none free: the env's goal.

Contact tests use no margin on purpose: MuJoCo's geom margin missed a finger 1.7 mm from a
rod's shaft (cylinder vs box) at every margin tried, so a margin "clearance" proves nothing.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from twin.fill import Fill
from twin.grasping import (
    PREGRASP_DISTANCE,
    CollisionProbe,
    GraspPlan,
    candidate_grasps,
    grasp_frame,
)
from twin.rotations import mat_to_quat, mat_to_rotvec, quat_to_mat

DEPTHS = (0.007, 0.0095, 0.0045, 0.003)  # m past the grasp segment, tried in this order
MAX_LIFT_CHECKS = 30
NOISE_OFFSET = 0.0004  # m the stage is also tested off by, across and along the fingers
STAGE_SHORT = 0.001  # m short of the window where the final step starts (the demonstrator's)
SAFE_HEIGHT = 0.20  # m above the bin floor for moves across the bin
_FLIP = np.diag([-1.0, -1.0, 1.0])
Option = tuple[np.ndarray, np.ndarray, float]


class HeldGraspChooser:
    """Picks the grasp (position on the grasp segment, rotation, depth) a v2 episode should go
    for; ``probe`` is the caller's :class:`CollisionProbe` (it is loaded with the fill here)."""

    def __init__(self, env, probe: CollisionProbe) -> None:
        self.env, self.probe = env, probe
        self.lift_checks = 0  # how many lift checks the choices cost (the bench reports it)
        self.choice = ""  # the last choice: goal, other, unheld (free, none held), none (free)

    def choose(
        self,
        plan: GraspPlan,
        depth: float,
        tcp_rot: np.ndarray,
        fill: Fill | None = None,
        target: int | None = None,
    ) -> tuple[GraspPlan, float]:
        """(grasp on the segment, depth) for the env's goal ``plan`` at ``depth``; the TCP's
        rotation ``tcp_rot`` decides which of the two equal gripper turns is checked.

        ``fill`` and ``target`` default to the env's episode; twin v3 passes others while it
        draws a target (before its episode starts)."""
        env = self.env
        fill = env.fill if fill is None else fill
        target = env.target if target is None else target
        lift = getattr(env, "lift_check", None)
        self.probe.load(fill.qpos)
        first_free = None
        checks = 0
        for pos, rot, d in self._options(plan, depth, fill, target):
            if not self.free(pos, rot, d):
                continue
            if first_free is None:
                first_free = (pos, rot, d)
            if lift is None or checks == MAX_LIFT_CHECKS:
                break
            checks += 1
            if self.holds(pos, _nearer_turn(rot, tcp_rot), d, fill, target):
                self.lift_checks += checks
                self.choice = "goal" if pos is plan.position and d == depth else "other"
                return GraspPlan(pos, rot, plan.clearance), d
        self.lift_checks += checks
        if first_free is None:
            self.choice = "none"
            return plan, depth
        self.choice = "unheld"
        return GraspPlan(first_free[0], first_free[1], plan.clearance), first_free[2]

    def _options(
        self, plan: GraspPlan, depth: float, fill: Fill, target: int
    ) -> Iterator[tuple[np.ndarray, np.ndarray, float]]:
        env = self.env
        yield plan.position, plan.rotation, depth
        pos, rot = fill.qpos[target, :3], quat_to_mat(fill.qpos[target, 3:])
        area = env.scene.specs[target].grasp
        g_pos, g_rot = grasp_frame(area, pos, rot)
        lo, hi = env.grasp_depth
        for c_pos, c_rot in candidate_grasps(area, g_pos, g_rot):
            for d in DEPTHS:
                if lo < d <= hi:
                    yield c_pos, c_rot, d

    def free(self, pos: np.ndarray, rot: np.ndarray, depth: float) -> bool:
        """The grasp at ``depth`` and its whole approach touch nothing (see the module doc)."""
        env, probe = self.env, self.probe
        z = rot[:, 2]
        limits = env.action_limits
        pre = pos + z * (depth - PREGRASP_DISTANCE)
        if abs(pre[0]) > limits.half_x or abs(pre[1]) > limits.half_y or pre[2] > limits.z_max:
            return False
        if probe.collides(pos + z * depth, rot):  # the grasp pose (the last step lands on it)
            return False
        stage = env.grasp_depth[0] - STAGE_SHORT
        at_stage = pos + z * stage  # where the last step starts, reached to within its noise
        for axis in (rot[:, 0], rot[:, 1]):
            for sign in (1.0, -1.0):
                if probe.collides(at_stage + axis * (sign * NOISE_OFFSET), rot):
                    return False
        backs = np.concatenate(
            [
                np.arange(depth, stage - 0.0005, -0.0005),
                np.arange(stage, -0.03, -0.002),
                np.arange(-0.03, depth - PREGRASP_DISTANCE, -0.01),
                [depth - PREGRASP_DISTANCE],
            ]
        )
        for s in backs:
            if probe.collides(pos + z * s, rot):
                return False
        for height in np.arange(pre[2] + 0.01, max(SAFE_HEIGHT, pre[2]), 0.01):
            if probe.collides(np.array([pre[0], pre[1], height]), rot):
                return False
        return True

    def holds(
        self,
        pos: np.ndarray,
        rot: np.ndarray,
        depth: float,
        fill: Fill | None = None,
        target: int | None = None,
    ) -> bool:
        """The env's lift check holds the part with the TCP at the grasp pose."""
        env = self.env
        fill = env.fill if fill is None else fill
        target = env.target if target is None else target
        result = env.lift_check.check(
            fill.qpos, fill.in_bin, target, pos + rot[:, 2] * depth, mat_to_quat(rot)
        )
        return bool(result.held)


def _nearer_turn(rot: np.ndarray, tcp_rot: np.ndarray) -> np.ndarray:
    """``rot`` or its 180° twin about the approach, whichever the TCP is nearer to."""
    flipped = rot @ _FLIP
    a = np.linalg.norm(mat_to_rotvec(rot @ tcp_rot.T))
    b = np.linalg.norm(mat_to_rotvec(flipped @ tcp_rot.T))
    return flipped if b < a else rot
