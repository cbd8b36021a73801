"""A scripted demonstrator that grasps like a careful operator.

It stands in for people in automated experiments and tests, so it behaves like one: it
looks at the real scene (the true part poses, as an operator in VR sees them), picks a grasp
whose approach is clear of neighbours and walls, moves over it at a safe height while turning
the gripper, descends to a pre-grasp pose and approaches along the grasp axis. Human-like
imperfection comes from a per-episode speed, Gaussian action noise that shrinks near the part,
and hesitations (short pauses). Its actions are env actions, in the env's action space.

In twin v2 (an env with ``goal_depth``) the grasp must hold in the env's close-and-lift
check, and the episode ends at the first step that enters the grasp window (fingertips
``grasp_depth`` past the grasp segment). So the demonstrator, like an operator who knows the
part, chooses a grasp that holds (:class:`HeldGraspChooser`: the env's goal when it does, else
another allowed grasp) and ends its approach with one step from just short of the window to
the chosen depth, never entering the window at its shallow edge. In twin v3 the env's goal
is such a grasp already (``env.held_goal``), and the demonstrator takes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.grasping import (
    PREGRASP_DISTANCE,
    CollisionProbe,
    GraspPlan,
    candidate_grasps,
    grasp_frame,
    plan_grasp,
)
from twin.held_grasp import SAFE_HEIGHT, STAGE_SHORT, HeldGraspChooser
from twin.rotations import mat_to_rotvec, quat_to_mat

STAGE_TOLERANCE = 0.0005  # m: the v2 stage reached (the final step is sized from there)
_FLIP = np.diag([-1.0, -1.0, 1.0])  # 180° about the gripper's z: the same gripper pose
# correction(): how far off its route a pose still counts as on a leg (see its docstring)
APPROACH_CORRIDOR = 0.008  # m from the approach line
DESCENT_CORRIDOR = 0.02  # m from the pre-grasp point's vertical
CORRIDOR_ANGLE = math.radians(10.0)


@dataclass(frozen=True)
class DemonstratorConfig:
    noise: float = 0.12  # action noise SD (action units) far from the part
    hesitation: float = 0.04  # probability per step of starting a pause
    pause_steps: tuple[int, int] = (2, 6)
    speed: tuple[float, float] = (0.45, 0.85)  # fraction of the env's step limits, per episode
    approach_speed: float = 0.6  # further slow-down on the final approach
    tolerance: float = 0.003  # m: waypoint reached
    choose_held: bool = True  # v2: prefer a grasp the lift check holds (HeldGraspChooser)

    def __post_init__(self) -> None:
        if self.noise < 0 or not 0 <= self.hesitation < 1:
            raise ValueError("demonstrator noise must be >= 0 and hesitation in [0, 1)")
        if not 0 < self.speed[0] <= self.speed[1] <= 1 or not 0 < self.approach_speed <= 1:
            raise ValueError("demonstrator speeds must be fractions in (0, 1]")


class ScriptedDemonstrator:
    """Call :meth:`reset` after each ``env.reset``, then :meth:`act` once per step."""

    def __init__(self, env, config: DemonstratorConfig | None = None, seed: int | None = None):
        self.env = getattr(env, "unwrapped", env)
        self.config = config or DemonstratorConfig()
        self.rng = np.random.default_rng(seed)
        self.probe = CollisionProbe(self.env.scene)
        self.chooser = HeldGraspChooser(self.env, self.probe)
        self.plan: GraspPlan | None = None
        self.depth = 0.0  # m past the grasp segment the chosen grasp puts the fingertips (v2)

    def reset(self) -> GraspPlan:
        env, cfg = self.env, self.config
        pos, rot = env.target_pose()
        fill, target = env.fill, env.target
        if fill.clearance[target] > 0:  # the fill already planned this part's clear grasp
            local = fill.grasp[target]
            plan = GraspPlan(
                pos + rot @ local[:3], rot @ quat_to_mat(local[3:]), float(fill.clearance[target])
            )
        else:
            self.probe.load(fill.qpos)
            area = env.scene.specs[target].grasp
            found = plan_grasp(self.probe, area, pos, rot, part=target)
            if found is None:  # no clear approach: try the most natural grasp anyway
                g_pos, g_rot = grasp_frame(area, pos, rot)
                cands = candidate_grasps(area, g_pos, g_rot) or [(g_pos, g_rot)]
                found = GraspPlan(cands[0][0], cands[0][1], 0.0)
            plan = found
        tcp_pos, tcp_rot = env.tcp_pose()
        # v2 asks for the fingertips past the grasp centre (the part between the pads)
        depth = float(getattr(env, "goal_depth", 0.0))
        held_goal = getattr(env, "held_goal", None)  # v3: the planner's goal holds already
        if held_goal is not None:
            plan, depth = held_goal
            self.chooser.choice = "goal"
        elif depth and cfg.choose_held:
            plan, depth = self.chooser.choose(plan, depth, tcp_rot)
        if depth:
            plan = GraspPlan(
                plan.position + plan.rotation[:, 2] * depth, plan.rotation, plan.clearance
            )
        goal_rot = plan.rotation
        if _angle(tcp_rot, goal_rot @ _FLIP) < _angle(tcp_rot, goal_rot):
            goal_rot = goal_rot @ _FLIP
        self.plan, self.depth = GraspPlan(plan.position, goal_rot, plan.clearance), depth
        pre = self.plan.pregrasp
        high = max(SAFE_HEIGHT, tcp_pos[2], pre[2])
        self._waypoints: list[tuple[np.ndarray, float]] = [
            (np.array([pre[0], pre[1], high]), 1.0),
            (pre, 1.0),
        ]
        if depth:  # v2: stop short of the window, then one step to the chosen depth
            short = depth - env.grasp_depth[0] + STAGE_SHORT
            stage = self.plan.position - goal_rot[:, 2] * short
            self._waypoints += [(stage, cfg.approach_speed), (self.plan.position, math.inf)]
        else:
            self._waypoints.append((self.plan.position, cfg.approach_speed))
        self._phase = 0
        self._speed = self.rng.uniform(*cfg.speed)
        self._pause = 0
        return self.plan

    def act(self, observation=None) -> np.ndarray:
        """The next env action (the observation is not needed: the operator sees the scene)."""
        env, cfg, plan = self.env, self.config, self.plan
        if plan is None:
            raise RuntimeError("call reset() after env.reset() before act()")
        tcp_pos, tcp_rot = env.tcp_pose()
        target, phase_speed = self._waypoints[self._phase]
        offset = target - tcp_pos
        turn = mat_to_rotvec(plan.rotation @ tcp_rot.T)
        last = len(self._waypoints) - 1
        # the v2 stage must be reached closely: the final step is sized from there
        tolerance = STAGE_TOLERANCE if self.depth and self._phase == last - 1 else cfg.tolerance
        if (
            self._phase < last
            and np.linalg.norm(offset) < tolerance
            and np.linalg.norm(turn) < math.radians(3.0)
        ):
            self._phase += 1
            target, phase_speed = self._waypoints[self._phase]
            offset = target - tcp_pos
        final_step = math.isinf(phase_speed)
        if final_step:
            self._pause = 0  # the last step is one motion, no pause inside it
        if self._pause > 0:
            self._pause -= 1
            # v2, at the stage 1 mm short of the window: a pause holds still (no drift in)
            still = self.depth and self._phase >= last - 1
            return self._noisy(np.zeros(6), 0.0 if still else 0.2)
        if not final_step and self.rng.random() < cfg.hesitation:
            self._pause = int(self.rng.integers(cfg.pause_steps[0], cfg.pause_steps[1] + 1))
        speed = 1.0 if final_step else self._speed * phase_speed
        action = np.concatenate(
            [
                _limit(offset, env.config.max_translation * speed) / env.config.max_translation,
                _limit(turn, env.config.max_rotation * speed) / env.config.max_rotation,
            ]
        )
        if final_step:  # placed as the grasp was checked (the lift check is that exact)
            return np.clip(action, -1.0, 1.0).astype(np.float32)
        closeness = min(1.0, float(np.linalg.norm(offset)) / 0.05)
        return self._noisy(action, 0.15 + 0.85 * closeness if self._phase < 2 else 0.1)

    def correction(self) -> np.ndarray:
        """The noiseless action the demonstrator would take from the TCP's pose now, with no
        memory of how it got there: labels for states a learner visits (DAgger).

        Its plan (from :meth:`reset`) is the route; the leg is read off the pose, with
        corridors wide enough that a learner a few millimetres off the route is steered back
        onto it rather than sent round again (labels that flip between legs on nearly equal
        observations teach hovering): within ``APPROACH_CORRIDOR`` of the approach line,
        turned to within ``CORRIDOR_ANGLE``, between the pre-grasp point and the stage: on to
        the stage (the last step from there); within ``DESCENT_CORRIDOR`` of the pre-grasp
        point's vertical, above it: down to it; anywhere else: up to the transit height, then
        across over the pre-grasp point. Speeds are the episode's, as in :meth:`act`.
        """
        env, cfg, plan = self.env, self.config, self.plan
        if plan is None:
            raise RuntimeError("call reset() after env.reset() before correction()")
        tcp_pos, tcp_rot = env.tcp_pose()
        turn = mat_to_rotvec(plan.rotation @ tcp_rot.T)
        z, pre = plan.rotation[:, 2], plan.pregrasp
        rel = tcp_pos - plan.position
        along = float(rel @ z)
        lateral = float(np.linalg.norm(rel - along * z))
        turned = np.linalg.norm(turn) < CORRIDOR_ANGLE
        stage, stage_speed = self._waypoints[-2] if self.depth else self._waypoints[-1]
        high = max(SAFE_HEIGHT, float(pre[2]), float(tcp_pos[2]))
        speed = self._speed
        if turned and lateral < APPROACH_CORRIDOR and along >= -PREGRASP_DISTANCE - cfg.tolerance:
            at_stage = np.linalg.norm(stage - tcp_pos) < STAGE_TOLERANCE
            if self.depth and at_stage:
                target, speed = self.plan.position, math.inf
            else:
                target, speed = stage, speed * stage_speed
        elif np.linalg.norm((tcp_pos - pre)[:2]) < DESCENT_CORRIDOR and tcp_pos[2] >= pre[2]:
            target = pre
        elif tcp_pos[2] < high - cfg.tolerance:
            target = np.array([tcp_pos[0], tcp_pos[1], high])  # straight up, out of the pile
        else:
            target = np.array([pre[0], pre[1], high])
        speed = 1.0 if math.isinf(speed) else speed
        offset = target - tcp_pos
        action = np.concatenate(
            [
                _limit(offset, env.config.max_translation * speed) / env.config.max_translation,
                _limit(turn, env.config.max_rotation * speed) / env.config.max_rotation,
            ]
        )
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def _noisy(self, action: np.ndarray, scale: float) -> np.ndarray:
        noise = self.rng.normal(0.0, self.config.noise * scale, 6)
        return np.clip(action + noise, -1.0, 1.0).astype(np.float32)


def _limit(vec: np.ndarray, length: float) -> np.ndarray:
    n = float(np.linalg.norm(vec))
    return vec * (length / n) if n > length else vec


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(mat_to_rotvec(b @ a.T)))
