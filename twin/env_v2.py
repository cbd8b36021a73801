"""Twin v2, ``avstudio/BinPicking-v2``: success is a grasp a parallel gripper would hold."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from typing import Any, ClassVar

import mujoco
import numpy as np

from twin.contacts import most_telling
from twin.env import BinPickingEnv, _total
from twin.grasping import CollisionProbe, GraspTarget, candidate_grasps, grasp_frame
from twin.kinematics import apply_action
from twin.lift_check import LiftCheck, LiftResult
from twin.rotations import quat_mul, quat_to_mat, rotvec_quat

_kinematics, _collision = mujoco.mj_kinematics, mujoco.mj_collision
GRASP_DEPTH = (0.002, 0.012)  # m the fingertips reach past the grasp centre (rod: its axis)


class BinPickingEnvV2(BinPickingEnv):
    """Bring an open two-finger gripper to a pose where closing it grasps the target part.

    Everything not said here is as in v1 (:class:`twin.env.BinPickingEnv`: action space,
    observation layout, reset options, info keys); this docstring lists what v2 changes.

    ## Action space
    ``Box(-1, 1, (6,), float32)``: TCP translation (0-2, ``max_translation`` m at 1.0) and
    rotation vector (3-5, ``max_rotation`` rad at 1.0) in the bin frame, as in v1. The TCP is
    the point between the **fingertips**.

    ## Observation space
    ``Box(-10, 10, (69,), float32)``, the v1 layout; the goal grasp point is deeper:

    | index | meaning | frame |
    |---|---|---|
    | 0-2 | TCP (fingertip) position | bin |
    | 3-5, 6-8 | TCP x axis (closing), TCP z axis (approach) | bin |
    | 9-11, 12-14, 15-17 | estimated target origin, its x axis, its z axis | bin |
    | 18-20 | vector TCP -> goal grasp point (v2: 3-7 mm deeper, see below) | bin |
    | 21-23 | rotation vector TCP -> goal orientation (or its 180° twin) | bin |
    | 24, 25 | norms of 18-20 (m) and 21-23 (rad) | - |
    | 26-30 | TCP clearance to the walls -x, +x, -y, +y and the floor | m |
    | 31 | t / max_steps | - |
    | 32-59 | 4 nearest other parts: centre relative to the TCP, main axis, radius | bin |
    | 60-62 | vector TCP -> pre-grasp point (10 cm back from the goal on the approach) | bin |
    | 63-65 | TCP offset from the goal's approach line | bin |
    | 66-68 | approach axis of the goal grasp | bin |

    The goal grasp point is the planned grasp pushed along the approach so that the part's
    cross-section sits between the finger pads: the middle of ``grasp_depth`` (7 mm), or 4.5
    or 3 mm where the open gripper would touch something deeper (checked once per episode on
    the true scene, as the planner's approach check is).

    ## Rewards
    :meth:`_reward` returns the terms; ``info["reward_terms"]`` reports them every step:

    - ``success``: ``+success_reward`` (1.0) when the lift check holds the part.
    - ``collision``: ``-collision_penalty`` (0.1) on a contact anywhere **along the step's
      motion** (the swept test below), not only at its end pose.
    - ``drop``: ``-collision_penalty`` when the grasp pose was reached but the part did not stay
      in the closed fingers during the lift.
    - ``shaping`` (``dense_reward``, on by default): potential-based,
      ``dense_scale × (gamma × phi(s') - phi(s))`` with ``phi = -(distance + dense_angle_weight
      × angle)`` on the estimated goal error (obs 24, 25) and ``phi = 0`` at terminal states, so
      over an episode it sums to ``-dense_scale × phi(s_0)`` discounted (Ng et al. 1999): it
      cannot change which policy is optimal. ``gamma`` must be the learner's discount.

    ## Grasp pose (where the episode ends and the fingers close)
    Without contact, the target's grasp segment (rod: its axis between the collars) lies
    between the finger pads: the fingertips are ``grasp_depth[0]``-``grasp_depth[1]`` (2-12 mm)
    past it along the approach axis, at most ``position_tolerance`` across, orientation within
    ``angle_tolerance``. v1's test (TCP within 10 mm of the axis) accepted fingertips short of
    the shaft.

    ## Lift check
    On reaching the grasp pose the episode terminates and :class:`twin.lift_check.LiftCheck`
    runs MuJoCo physics from the settled fill: the fingers close with 60 N each, the hand rises
    5 cm, and the part must follow within 1 cm with both fingers on it (``info["lift"]``).
    ``is_success`` is that verdict.

    ## Collision along the motion
    Each step's motion (translation and rotation, interpolated) is tested as a sweep: the
    gripper at the middle of an interval, inflated by half the most any gripper point moves
    over it (MuJoCo geom margin), is free -> the whole interval is free; otherwise the interval
    is halved, down to ``sweep_resolution`` (0.5 mm), and a penetration at any tested pose, or
    at the end pose, is a collision. In free space this is one collision query per step.

    ## Starting State
    As v1: a fill from the pool (or a fresh one), the target drawn among the most accessible
    parts, the TCP 20-25 cm above the floor within ±8 × ±6 cm of the centre, pointing down, at
    a random yaw; the target's pose estimate disturbed once by the camera noise.

    ## Episode End
    Terminated on reaching the grasp pose (then ``is_success`` is the lift check's verdict) or
    on a collision; truncated after ``max_steps`` (200).

    ## Arguments
    Every :class:`twin.env_config.EnvConfig` option (``gymnasium.make(ENV_ID_V2, **kwargs)``),
    plus ``gamma`` (0.99, the shaping discount; match the learner's, PPO config default 0.99),
    ``grasp_depth`` ((0.002, 0.012) m) and ``sweep_resolution`` (0.0005 m).
    As for v1, a change of any of these defaults is a new version id (:mod:`twin.versions`).

    ## Info
    v1's keys plus ``grasp_pose`` (the grasp pose was reached), ``lift`` (``None`` or a dict of
    ``held``, ``rise`` m, ``finger_contacts``), ``depth`` (m the fingertips are past the grasp
    segment, true pose) and ``reward_terms``.

    ## Version history
    v0: first version, 60 observations. v1: observations 60-68 (the planned approach).
    v2: success is a held grasp (cross-section between the pads, close-and-lift physics check),
    collision along the motion, potential-based shaping with ``gamma`` and ``phi = 0`` at
    terminals, the goal grasp point 3-7 mm deeper, reward terms in ``info``.
    """

    REWARD_TERMS: ClassVar[tuple[str, ...]] = ("success", "collision", "drop", "shaping")

    def __init__(
        self,
        config=None,
        render_mode: str | None = None,
        *,
        gamma: float = 0.99,
        grasp_depth: tuple[float, float] = GRASP_DEPTH,
        sweep_resolution: float = 0.0005,
        **overrides: Any,
    ) -> None:
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
        lo, hi = (float(v) for v in grasp_depth)
        if not 0.0 <= lo < hi:
            raise ValueError(
                f"grasp_depth must be (min, max) m with 0 <= min < max, got {grasp_depth!r}"
            )
        if sweep_resolution <= 0:
            raise ValueError(f"sweep_resolution must be > 0 m, got {sweep_resolution!r}")
        self.gamma, self.grasp_depth, self.sweep_resolution = (
            float(gamma),
            (lo, hi),
            sweep_resolution,
        )
        self._probe: CollisionProbe | None = None
        super().__init__(config, render_mode, **overrides)
        self._probe = CollisionProbe(self.scene)
        self.lift_check = LiftCheck(self.config.scene)
        self._reach = _gripper_reach(self.model, self.scene.gripper_geoms, self.scene.gripper_body)
        self._margin = -1.0
        g = self.scene.gripper_geoms  # a slice when contiguous (they are): faster to write
        contiguous = len(g) and g[-1] - g[0] + 1 == len(g)
        self._gripper_geoms = slice(int(g[0]), int(g[-1]) + 1) if contiguous else g
        adr = self.scene.gripper_qpos
        self._pose = self.data.qpos[adr : adr + 7]  # a view: the gripper's free joint
        # what the MuJoCo work of a step was (bench/twin_step.py reads these)
        self.counters = {"steps": 0, "collision_queries": 0, "lift_checks": 0, "lift_s": 0.0}

    @property
    def goal_depth(self) -> float:
        """m past the grasp centre this episode's goal puts the fingertips."""
        return self._goal_depth

    # -- gymnasium API ---------------------------------------------------------------------
    def step(self, action):
        p0, q0 = self._p, self._q
        move = apply_action(self.action_limits, p0, q0, action)
        p1, rotvec = move.position, move.rotvec
        self._p = p1
        if move.axes is not None:
            self._q, self._tcp_axes = move.wxyz, move.axes
        self._t += 1
        self.counters["steps"] += 1
        collision = self._sweep(p0, q0, p1, rotvec)
        dist, depth, lateral, angle = self._grasp_error()
        area, (lo, hi) = self._area, self.grasp_depth
        grasp = (
            collision is None
            and lo <= depth <= hi
            and lateral <= area.position_tolerance
            and angle <= area.angle_tolerance
        )
        lift = self._lift() if grasp else None
        held = lift is not None and lift.held
        terminated = grasp or collision is not None
        obs = self._observe()
        terms = self._reward(collision, grasp, lift, terminated)
        truncated = not terminated and self._t >= self.config.max_steps
        # _info()'s keys, built here in one go (every step pays for it; reset uses _info)
        info = {
            "is_success": held,
            "collision": collision,
            "distance": dist,
            "angle_error": angle,
            "target": self._target,
            "reward_terms": terms,
            "grasp_pose": grasp,
            "lift": None if lift is None else vars(lift).copy(),
            "depth": depth,
        }
        return obs, _total(terms), terminated, truncated, info

    # -- reward ----------------------------------------------------------------------------
    def _reward(  # type: ignore[override]  # v2's terms need the grasp and the lift
        self, collision: str | None, grasp: bool, lift: LiftResult | None, terminated: bool
    ) -> dict[str, float]:
        """The step's reward terms (their sum is the reward); updates the shaping potential."""
        cfg = self.config
        potential = 0.0 if terminated else self._potential()
        shaping = cfg.dense_scale * (self.gamma * potential - self._last_potential)
        self._last_potential = potential
        return {
            "success": cfg.success_reward if lift is not None and lift.held else 0.0,
            "collision": -cfg.collision_penalty if collision is not None else 0.0,
            "drop": -cfg.collision_penalty if grasp and not (lift and lift.held) else 0.0,
            "shaping": shaping if self.dense_reward else 0.0,
        }

    # -- internals -------------------------------------------------------------------------
    def _start_episode(self, fill, target, est_pos, est_rot, tcp_pos, tcp_quat, t) -> None:
        super()._start_episode(fill, target, est_pos, est_rot, tcp_pos, tcp_quat, t)
        local_p, local_r, self._goal_depth = self._goal(fill, target)
        est_r = self._est_rot @ local_r
        goal = (self._est_pos + self._est_rot @ local_p + est_r[:, 2] * self._goal_depth, est_r)
        self._est_target = GraspTarget(self._area, self._est_g_pos, self._est_g_rot, goal)
        self._approach = self._est_target.approach
        self._observe()
        self._last_potential = self._potential()

    def _goal(self, fill, target: int) -> tuple[np.ndarray, np.ndarray, float]:
        """The goal grasp in the part's frame (position on the grasp segment, rotation) and
        its depth: the planned grasp (or the most natural one) with the fingertips past the
        grasp centre, as deep as the grasp window allows without touching anything there."""
        true_pos, true_rot = fill.qpos[target, :3], quat_to_mat(fill.qpos[target, 3:])
        if fill.clearance[target] > 0:
            local_p, local_r = fill.grasp[target, :3], quat_to_mat(fill.grasp[target, 3:])
        else:
            area = self.scene.specs[target].grasp
            g_pos, g_rot = grasp_frame(area, true_pos, true_rot)
            cands = candidate_grasps(area, g_pos, g_rot)
            pos, rot = cands[0] if cands else (g_pos, g_rot)
            local_p = true_rot.T @ (pos - true_pos)
            local_r = true_rot.T @ rot
        true_p, true_r = true_pos + true_rot @ local_p, true_rot @ local_r
        return local_p, local_r, self._free_depth(fill, true_p, true_r)

    def _free_depth(self, fill, pos: np.ndarray, rot: np.ndarray) -> float:
        """The deepest of a few depths in the grasp window where the open gripper at the
        grasp touches nothing (the fill's plan checked the approach down to depth 0)."""
        lo, hi = self.grasp_depth
        depths = (0.5 * (lo + hi), 0.25 * (3 * lo + hi), lo + 0.1 * (hi - lo))
        probe = self._probe
        assert probe is not None  # built in __init__
        probe.load(fill.qpos)
        for depth in depths:
            if not probe.collides(pos + rot[:, 2] * depth, rot):
                return depth
        return depths[0]

    def _sweep(self, p0, q0, p1, rotvec) -> str | None:
        """The most telling contact along the motion p0,q0 -> p1 (rotated by rotvec), or None."""
        dp = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]]
        shift = math.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2])
        turn = (
            math.sqrt(rotvec[0] ** 2 + rotvec[1] ** 2 + rotvec[2] ** 2) * self._reach
            if rotvec
            else 0.0
        )
        travel = shift + turn  # the farthest any gripper point moves in the step
        mid = [p0[0] + 0.5 * dp[0], p0[1] + 0.5 * dp[1], p0[2] + 0.5 * dp[2]]
        # One query settles most steps: the middle position at the end orientation, inflated by
        # half the shift and the whole turn, holds every pose of the step.
        hit, near = self._contacts(mid, self._q, 0.5 * shift + turn)
        if not near:
            return None
        if hit is not None and not rotvec:  # then that pose is the step's middle pose
            return hit
        stack = [(0.0, 1.0)]
        while stack:  # bisect: each interval's middle pose inflated by half its travel
            s0, s1 = stack.pop()
            s = 0.5 * (s0 + s1)
            half = 0.5 * (s1 - s0) * travel
            q = quat_mul(rotvec_quat(*(v * s for v in rotvec)), q0) if rotvec else q0
            p = [p0[0] + s * dp[0], p0[1] + s * dp[1], p0[2] + s * dp[2]]
            hit, near = self._contacts(p, q, half)
            if hit is not None:
                return hit
            if near and half > self.sweep_resolution:
                stack += [(s, s1), (s0, s)]  # earlier half first
        # the finest intervals prove their ends only to the resolution: test the end exactly
        return self._contacts(p1, self._q, 0.0)[0]

    def _contacts(self, p, q, margin: float) -> tuple[str | None, bool]:
        """(most telling penetrating contact or None, any contact within ``margin``).

        :func:`twin.contacts.place_gripper`, written out on the env's own qpos view: it runs
        every step, and item writes beat slice writes of small lists.
        """
        self.counters["collision_queries"] += 1
        if margin != self._margin:
            self.model.geom_margin[self._gripper_geoms] = margin
            self._margin = margin
        pose = self._pose
        pose[0], pose[1], pose[2] = p
        pose[3], pose[4], pose[5], pose[6] = q
        m, d = self.model, self.data
        _kinematics(m, d)
        _collision(m, d)
        n = d.ncon
        if n == 0:
            return None, False
        contact = d.contact
        pen: Iterable[int]
        if margin > 0.0:
            pen = np.flatnonzero(contact.dist[:n] <= 0.0)
            if len(pen) == 0:
                return None, True
        else:  # without a margin every reported contact touches
            pen = range(n)
        return most_telling(self.scene, self._target, contact, pen), True

    def _info(self, collision, success, terms=None, *, grasp_error=None, grasp=False, lift=None):
        """v1's info plus the grasp keys; at reset (no terms, no grasp) none of them set yet.

        ``grasp_error``: :meth:`_grasp_error` when the step has it already; ``lift``: the
        :class:`LiftResult` of the step's lift check, if one ran.
        """
        dist, depth, _, angle = grasp_error if grasp_error is not None else self._grasp_error()
        info = super()._info(collision, success, terms, error=(dist, angle))
        info["grasp_pose"] = grasp
        info["lift"] = None if lift is None else vars(lift).copy()
        info["depth"] = depth
        return info

    def _collide(self) -> str | None:
        return self._contacts(self._p, self._q, 0.0)[0]

    def _grasp_error(self) -> tuple[float, float, float, float]:
        """Against the true grasp segment: (distance, m the fingertips are past it along the
        approach, m across it, angle error)."""
        _, ty, tz = self._tcp_axes
        e, dist, _, angle = self._true_target.error(self._p, ty, tz)
        depth = -(e[0] * tz[0] + e[1] * tz[1] + e[2] * tz[2])
        lx, ly, lz = e[0] + tz[0] * depth, e[1] + tz[1] * depth, e[2] + tz[2] * depth
        return dist, depth, math.sqrt(lx * lx + ly * ly + lz * lz), angle

    def _lift(self) -> LiftResult:
        fill, t0 = self._fill, time.perf_counter()
        assert fill is not None  # inside an episode
        result = self.lift_check.check(
            fill.qpos, fill.in_bin, self._target, np.array(self._p), np.array(self._q)
        )
        self.counters["lift_checks"] += 1
        self.counters["lift_s"] += time.perf_counter() - t0
        return result


def _gripper_reach(model: mujoco.MjModel, geoms: np.ndarray, body: int) -> float:
    """The farthest any gripper point lies from the TCP (m): bounds a rotation's sweep."""
    reach = 0.0
    for g in geoms:
        centre = np.asarray(model.geom_pos[g])
        reach = max(reach, float(np.linalg.norm(centre) + model.geom_rbound[g]))
    return reach
