"""What an operator needs to see of the episode: budget, error to the grasp, clearance, outcome.

Why a module of its own: the viser panel, the REST state and the XR client must show the same
numbers, so they are computed once, in the session's ``state()["feedback"]`` (docs/api.md
``EpisodeFeedback``), from the env's public surface only:

- **budget**: the step, the env's ``max_steps`` and the robot time (steps × ``control_dt``);
- **error to the grasp**: distance and angle of the TCP to the target's grasp area on the
  *true* pose (`twin.grasping.GraspTarget.error`), which is what the env's success test judges,
  with that test's tolerances, so "inside both" means the next step succeeds unless it touches;
- **clearance**: the nearest gap between the gripper and anything it may hit (floor, wall, other
  parts, the target). Parts: MuJoCo's collision with the gripper inflated by :data:`LOOKAHEAD_M`
  on a private copy of the model (`twin.grasping.CollisionProbe`). The bin: MuJoCo's box-box
  test ignores the margin (checked with mujoco 4.0.1: no contact at 0.8 mm, then -3 mm), so
  the gaps to the floor and the four inner walls are measured from the gripper's corners
  (boxes' corners, the wrist's rims): to a wall's inner plane below the rim, to the rim's edge
  above it (`bin_gaps`). A gap
  under :data:`CONTACT_WARNING_M` (:data:`TARGET_WARNING_M` for the target, which the open
  fingers straddle by design, ≈ 17 mm at the grasp) is a warning *before* the collision;
- **outcome**: ``success``, ``collision`` or ``out_of_steps`` once the episode is over, with the
  line the panel shows ("… — press New scene").

One measure costs ≈ 0.3 ms (one ``mj_collision`` of the gripper against the world).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import mujoco
import numpy as np

from twin.contacts import CONTACT_RANK, contact_kind
from twin.grasping import CollisionProbe, GraspTarget, grasp_frame

LOOKAHEAD_M = 0.03  # m: gaps up to this are measured; farther counts as clear
CONTACT_WARNING_M = 0.015  # m: 1.5 full-scale steps from a wall, the floor or another part
TARGET_WARNING_M = 0.005  # m: the fingers straddle the target ≈ 17 mm off at the grasp

Outcome = Literal["success", "collision", "out_of_steps"]
WHAT_WAS_HIT = {
    "target": "the target part",
    "part": "another part",
    "wall": "the bin wall",
    "floor": "the bin floor",
}


@dataclass(frozen=True)
class Clearance:
    """The nearest gap of the gripper to something it may hit."""

    distance_m: float | None  # None: nothing within LOOKAHEAD_M; 0.0 when touching
    nearest: str | None  # "target", "part", "wall" or "floor"
    warning: bool  # nearer than the warning gap for that kind of thing


@dataclass(frozen=True)
class EpisodeFeedback:
    """``state()["feedback"]`` of a session (docs/api.md ``EpisodeFeedback``)."""

    step: int
    max_steps: int
    robot_time_s: float  # step × control_dt: the grasp duration the benchmarks report
    distance_m: float  # TCP to the target's grasp area (true pose)
    angle_deg: float  # orientation error to that grasp area
    position_tolerance_m: float  # what success allows
    angle_tolerance_deg: float
    in_tolerance: bool  # both errors within the tolerances
    clearance: Clearance
    outcome: Outcome | None  # None while the episode runs
    message: str  # the terminal line for a person ("" while it runs); never parsed

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def outcome_of(success: bool, collision: str | None, done: bool) -> Outcome | None:
    """How the episode ended, or None while it runs."""
    if not done:
        return None
    if success:
        return "success"
    return "collision" if collision else "out_of_steps"


def terminal_message(
    outcome: Outcome | None, collision: str | None, step: int, max_steps: int
) -> str:
    """The line the panel shows once the episode is over ("" while it runs)."""
    if outcome == "success":
        return f"Success: grasp reached in {step} steps. Press New scene for the next one."
    if outcome == "collision":
        hit = WHAT_WAS_HIT.get(collision or "", collision or "something")
        return f"Collision with {hit} at step {step}. Press New scene to try again."
    if outcome == "out_of_steps":
        return f"Out of steps ({step}/{max_steps}). Press New scene to try again."
    return ""


def gripper_corners(gripper) -> np.ndarray:
    """(N, 3) points in the TCP frame whose hull is the gripper's collision model."""
    points = []
    for _, half, centre in gripper.boxes():
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        points.append(np.asarray(centre) + signs * np.asarray(half))
    radius, half_len, z = gripper.wrist()
    angles = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    rim = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    for dz in (-half_len, half_len):
        points.append(np.column_stack([rim, np.full(len(rim), z + dz)]))
    return np.concatenate(points)


def bin_gaps(carrier, corners_world: np.ndarray) -> dict[str, float]:
    """The gaps (m, 0 when through) of the gripper's corners to the bin's floor and walls.

    Below the rim a wall's gap is the distance to its inner plane; above it, to the rim's edge
    (or straight down to the rim's top for a corner over the wall).
    """
    hx, hy = carrier.half_inner
    x, y, z = corners_world.T
    above = np.maximum(z - carrier.inner_height, 0.0)
    walls = []
    for inside in (hx - np.abs(x), hy - np.abs(y)):  # > 0: inside that pair of walls
        walls.append(np.where(inside >= 0.0, np.hypot(np.maximum(inside, 0.0), above), above))
    return {
        "floor": max(0.0, float(z.min())),
        "wall": max(0.0, float(np.minimum(*walls).min())),
    }


class FeedbackProbe:
    """Measures `EpisodeFeedback` for one env (its own copy of the model: thread-safe to keep
    beside the env as long as the caller holds the env's lock)."""

    def __init__(self, env) -> None:
        self._probe = CollisionProbe(env.scene)
        self._probe.model.geom_margin[env.scene.gripper_geoms] = LOOKAHEAD_M
        self._corners = gripper_corners(env.config.scene.gripper)
        self._carrier = env.config.scene.carrier
        self._episode_key: tuple[int, bytes] | None = None
        self._grasp: GraspTarget | None = None

    def _follow_episode(self, env) -> GraspTarget:
        """The target's grasp and the parts' poses, reloaded when the episode changed."""
        key = (int(env.target), env.fill.qpos.tobytes())
        if key != self._episode_key or self._grasp is None:
            self._probe.load(env.fill.qpos)
            pos, rot = env.target_pose()
            area = env.scene.specs[env.target].grasp
            g_pos, g_rot = grasp_frame(area, pos, rot)
            # planned=(g_pos, g_rot): no candidate search; error() does not read the plan
            self._grasp = GraspTarget(area, g_pos, g_rot, planned=(g_pos, g_rot))
            self._episode_key = key
        return self._grasp

    def clearance(self, env, position: np.ndarray, rotation: np.ndarray) -> Clearance:
        scene, data, probe = env.scene, self._probe.data, self._probe
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=float).ravel())
        scene.place_gripper(data, position, quat)
        mujoco.mj_kinematics(probe.model, data)
        mujoco.mj_collision(probe.model, data)
        corners = np.asarray(position) + self._corners @ np.asarray(rotation).T
        gaps = [(gap, kind) for kind, gap in bin_gaps(self._carrier, corners).items()]
        for c in data.contact[: data.ncon]:
            gaps.append(
                (max(0.0, float(c.dist)), contact_kind(scene, env.target, c.geom1, c.geom2))
            )
        best: tuple[float, int, str] | None = None
        warning = False
        for gap, kind in gaps:
            if gap >= LOOKAHEAD_M:
                continue
            if best is None or (gap, CONTACT_RANK[kind]) < best[:2]:
                best = (gap, CONTACT_RANK[kind], kind)
            warning = warning or gap < (TARGET_WARNING_M if kind == "target" else CONTACT_WARNING_M)
        if best is None:
            return Clearance(None, None, False)
        return Clearance(round(best[0], 5), best[2], warning)

    def measure(
        self, env, *, step: int, success: bool, collision: str | None, done: bool
    ) -> EpisodeFeedback:
        grasp = self._follow_episode(env)
        position, rotation = env.tcp_pose()
        _, dist, _, angle = grasp.error(
            position.tolist(), rotation[:, 1].tolist(), rotation[:, 2].tolist()
        )
        area = grasp.area
        outcome = outcome_of(success, collision, done)
        max_steps = int(env.config.max_steps)
        return EpisodeFeedback(
            step=step,
            max_steps=max_steps,
            robot_time_s=round(step * float(env.control_dt), 4),
            distance_m=round(float(dist), 5),
            angle_deg=round(math.degrees(angle), 3),
            position_tolerance_m=float(area.position_tolerance),
            angle_tolerance_deg=round(math.degrees(area.angle_tolerance), 3),
            in_tolerance=bool(dist <= area.position_tolerance and angle <= area.angle_tolerance),
            clearance=self.clearance(env, position, rotation),
            outcome=outcome,
            message=terminal_message(outcome, collision, step, max_steps),
        )
