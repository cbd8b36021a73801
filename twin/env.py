"""The bin-picking twin as a Gymnasium environment: ``avstudio/BinPicking-v1``."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from twin.contacts import most_telling, place_gripper
from twin.env_config import EnvConfig
from twin.fill import Fill, FillPool, default_cache_dir
from twin.grasping import GraspTarget, grasp_frame
from twin.kinematics import ActionLimits, apply_action
from twin.observation import OBS_BOUND, OBS_SIZE, Observation, nearest_neighbours
from twin.rotations import quat_axes, quat_to_mat
from twin.scene import Scene, SceneConfig, parse_parts
from twin.start_state import draw_estimate_noise, draw_fill, draw_target, draw_tcp_start


class BinPickingEnv(gym.Env):
    """Move the TCP of an open two-finger gripper into the grasp area of a target part.

    A KLT 4147 bin holds a physics-settled fill of parts (default: 10 shifting rods). One part
    is the **target**, drawn at reset the way a bin-picking cell ranks its candidates: among the
    most accessible parts, those whose best collision-free, roughly top-down grasp keeps the
    largest clearance from neighbours and walls (checked once per fill;
    ``target_selection="any"`` draws among all parts with any collision-free grasp). The agent
    moves the gripper's TCP; parts do not move during an episode (the gripper is kinematic and
    any contact ends the episode), so a step costs forward kinematics plus gripper-vs-world
    collision tests.

    ## Action space
    ``Box(-1, 1, (6,), float32)``, deltas in the bin frame (x along the bin's long side, z up):

    | index | meaning | unit at 1.0 |
    |---|---|---|
    | 0-2 | TCP translation dx, dy, dz | ``max_translation`` m (default 0.01); length capped there |
    | 3-5 | TCP rotation as a rotation vector about the bin axes | ``max_rotation`` rad (0.1) |

    With ``action_mode="single_axis"`` (the paper's mode) only the component of largest
    magnitude is applied: each step is a single translation or rotation along one axis. The
    TCP stays inside the bin's inner footprint and between -0.02 m (fingertips in the
    floor) and 0.35 m; a rotation that would tilt the
    approach axis more than 75° from straight down is not applied. These rules are
    :func:`twin.kinematics.apply_action` (its constants live there), which the studio's policy
    preview uses too.

    ## Observation space
    ``Box(-10, 10, (69,), float32)``; positions in metres, "bin frame" = origin at the centre
    of the inner floor, "TCP frame" = the gripper's (x closing, y finger width, z approach):

    | index | meaning | frame |
    |---|---|---|
    | 0-2 | TCP position | bin |
    | 3-5, 6-8 | TCP x axis (closing direction), TCP z axis (approach) | bin |
    | 9-11 | estimated target position (part origin) | bin |
    | 12-14, 15-17 | estimated target part x axis, z axis | bin |
    | 18-20 | vector from the TCP to the goal grasp point (see below) | bin |
    | 21-23 | rotation vector from the TCP to the goal grasp orientation | bin |
    | 24 | distance to the goal grasp point (norm of 18-20) | m |
    | 25 | angle to the goal grasp orientation (norm of 21-23) | rad |
    | 26-30 | TCP clearance to the walls -x, +x, -y, +y and to the floor | m |
    | 31 | elapsed fraction of the episode, t / max_steps | - |
    | 32-59 | 4 nearest other parts (nearest to the target first), 7 values each | see below |
    | 60-62 | vector from the TCP to the goal's pre-grasp point (10 cm back on the approach) | bin |
    | 63-65 | the TCP's offset from the goal's approach line (18-20 across that line) | bin |
    | 66-68 | approach axis of the goal grasp (the TCP z axis it asks for, pointing in) | bin |

    Each neighbour: centre relative to the TCP (3, bin frame), main axis (3, bin frame, sign
    chosen so that its z component is >= 0), bounding radius (1, m). Relative vectors are in
    the bin frame, the frame actions are given in, so that "move along obs[18:21]" is a move.
    The layout's constants and its construction are :mod:`twin.observation`.

    The goal grasp is the one a grasp planner would hand the robot: when the fill was made,
    each part got its most natural grasp whose straight approach from 10 cm back keeps the most
    clearance from everything else (:func:`twin.grasping.plan_fill_grasps`); the observation
    shows that grasp as seen through the pose estimate (its orientation, or the 180° twin about
    the approach axis, whichever is nearer). Success accepts the whole grasp area, not only
    the goal pose. The planner also hands over the approach (60-68): the straight line into
    the grasp that it checked for clearance, as a pre-grasp point and an offset from the line,
    so that "line up, then go in along the axis" needs no geometry inside the policy.

    Absent neighbours (fewer parts in the bin) read as 1 m away with radius 0. The estimate is
    the true pose disturbed once per episode by the camera noise model: Gaussian position noise
    ``pose_noise_position`` (m per axis) and a rotation about a random axis with a Gaussian
    angle ``pose_noise_angle`` (rad). Success is judged on the true pose.

    ## Rewards
    The reward is the sum of the terms :meth:`_reward` returns; ``info["reward_terms"]``
    reports them every step:

    - ``success``: ``+success_reward`` (1.0) when the TCP is within the target's grasp area
      (position within the part's ``position_tolerance`` of the allowed segment and orientation
      within its ``angle_tolerance``) without contact: the episode terminates.
    - ``collision``: ``-collision_penalty`` (0.1) on any contact of the gripper with the floor,
      a wall or a part (the target included): the episode terminates.
    - ``shaping`` (dense, on by default): ``dense_scale (5) × (phi(s') - phi(s))`` with
      ``phi = -(distance + dense_angle_weight × angle)`` on the goal grasp error (obs 24, 25);
      switch it at run time with :meth:`set_dense_reward` (the paper turns it off at 2/3 of
      training).

    ## Starting State
    A fill drawn uniformly from the pool (``pool_size`` fills settled by physics from
    ``pool_seed``, cached on disk), or a freshly settled one with ``{"fresh_fill": True}``.
    The target is drawn uniformly among the parts of largest grasp clearance (``"any"``: among
    all parts with a collision-free grasp; no such part: among all parts in the bin). The
    pose estimate is disturbed once (see above). The TCP starts uniformly in x ∈ [-0.08,
    0.08], y ∈ [-0.06, 0.06], z ∈ [0.20, 0.25] m (bin frame), pointing straight down, its
    closing axis at a yaw uniform in [-π, π]. ``t`` = 0. Drawn by :mod:`twin.start_state`.

    ## Episode End
    Terminated on success or collision; truncated after ``max_steps`` (200) steps. One step is
    one control period of ``control_dt`` = 0.04 s, so grasp duration = steps × 0.04 s.

    ## Arguments
    ``gymnasium.make(ENV_ID, **kwargs)`` or ``BinPickingEnv(config, **kwargs)``; every keyword
    is a :class:`twin.env_config.EnvConfig` field (ranges: ``OPTION_RANGES`` there):

    | argument | default | meaning |
    |---|---|---|
    | ``scene`` | 10 shifting rods in a KLT 4147 | :class:`twin.scene.SceneConfig` |
    | ``parts`` | - | shorthand for ``scene.parts``: names, ``{name: n}`` or ``"rod:8,disc:2"`` |
    | ``max_steps`` | 200 | truncation limit |
    | ``control_dt`` | 0.04 s | robot time of one step |
    | ``max_translation``, ``max_rotation`` | 0.01 m, 0.1 rad | a step at action 1.0 |
    | ``action_mode`` | ``"full"`` | or ``"single_axis"`` (the paper's) |
    | ``target_selection`` | ``"accessible"`` | or ``"any"`` graspable part |
    | ``success_reward``, ``collision_penalty`` | 1.0, 0.1 | sparse reward terms |
    | ``dense_reward``, ``dense_scale``, ``dense_angle_weight`` | on, 5.0, 0.3 m/rad | shaping |
    | ``pose_noise_position``, ``pose_noise_angle`` | 2 mm, 2° | camera noise of the estimate |
    | ``pool_size``, ``pool_seed`` | 64, 0 | the fills reset draws from |
    | ``fill_cache_dir`` | ``"default"`` | fill cache folder (``None``: memory only) |

    A change of any default here, of the observation layout or of the action kinematics is a
    new env version: ``twin.ENV_DEFAULTS`` holds each registered version's fingerprint of
    them and ``tests/twin/test_versions.py`` fails until a changed one is registered anew.

    ## Info
    ``is_success``, ``collision`` (``None``, ``"floor"``, ``"wall"``, ``"part"`` or
    ``"target"``), ``distance`` and ``angle_error`` (true pose), ``target`` (part slot),
    ``reward_terms`` (zeros at reset).

    ## Reset options
    ``{"snapshot": Snapshot}`` restores a saved scene exactly; ``{"fresh_fill": True}`` settles a
    new fill instead of drawing from the pool; ``{"fill_index": i}`` picks a pool fill;
    ``{"target": slot}`` picks the target part.

    ## Version history
    v0: first version, 60 observations. v1: observations 60-68 (the planned approach) added;
    v0 is no longer registered, and demos recorded in v0 are refused for their shape.
    ``info["reward_terms"]`` was added to v1 later without a new version: rewards,
    observations and dynamics are unchanged to the bit.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}
    REWARD_TERMS: ClassVar[tuple[str, ...]] = ("success", "collision", "shaping")

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any
    ) -> None:
        # Vector-env helpers (SB3's make_vec_env) pass a render_mode; the twin draws nothing
        # itself (the studio shows it in viser), so the value is kept and render() says so.
        self.render_mode = render_mode
        if "parts" in overrides:  # convenience: parts=... instead of scene=SceneConfig(parts=...)
            base = overrides.get("scene") or (config.scene if config else SceneConfig())
            overrides["scene"] = dataclasses.replace(
                base, parts=parse_parts(overrides.pop("parts"))
            )
        self.config = (config or EnvConfig()).replace(**overrides)
        cfg = self.config
        self.scene = Scene(cfg.scene)
        cache = cfg.fill_cache_dir if cfg.fill_cache_dir != "default" else default_cache_dir()
        self.pool = FillPool(self.scene, cfg.pool_size, cfg.pool_seed, cache)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.control_dt = cfg.control_dt
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (OBS_SIZE,), np.float32)
        self.dense_reward = cfg.dense_reward
        self._radii = np.array([s.bounding_radius for s in self.scene.specs])
        self._axes = np.array([s.main_axis for s in self.scene.specs])
        self._limits_of: tuple[EnvConfig, ActionLimits] | None = None
        self._observation = Observation(cfg.scene.carrier.half_inner)
        self._fill: Fill | None = None
        self._t = 0

    # -- public helpers --------------------------------------------------------------------
    def set_dense_reward(self, enabled: bool) -> None:
        """Switch dense approach shaping on or off (takes effect from the next step)."""
        self.dense_reward = bool(enabled)

    def replay_state(self) -> np.ndarray:
        """The per-step state needed to replay an episode: TCP position (3) + quaternion (4)."""
        return np.array(self._p + self._q)

    @property
    def action_limits(self) -> ActionLimits:
        """What :func:`twin.kinematics.apply_action` needs of this env's config (cached)."""
        if self._limits_of is None or self._limits_of[0] is not self.config:
            self._limits_of = (self.config, ActionLimits.of(self.config))
        return self._limits_of[1]

    @property
    def target(self) -> int:
        return self._target

    @property
    def fill(self) -> Fill:
        return self._fill

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation matrix (columns: closing, finger width, approach axes)."""
        return np.array(self._p), np.array(self._tcp_axes).T

    def target_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """True pose (position, rotation) of the target part."""
        return self._true_pos.copy(), self._true_rot.copy()

    def place_tcp(self, position, rotation) -> np.ndarray:
        """Put the TCP at a pose directly (scene set-up and tests; not an episode's motion).

        Returns the observation there; the next ``step`` judges contact and success from it.
        """
        rot = np.asarray(rotation, dtype=float)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot).ravel())
        self._p = np.asarray(position, dtype=float).tolist()
        self._q = quat.tolist()
        self._tcp_axes = quat_axes(self._q)
        obs = self._observe()
        self._last_potential = self._potential()
        return obs

    def snapshot(self):
        from twin.snapshot import Snapshot

        return Snapshot.from_env(self)

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"snapshot", "fresh_fill", "fill_index", "target"}
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; "
                "use snapshot, fresh_fill, fill_index or target"
            )
        if options.get("snapshot") is not None:
            options["snapshot"].restore(self)
            return self._observe(), self._info(None, False)
        rng, cfg = self.np_random, self.config
        fill = draw_fill(rng, self.pool, bool(options.get("fresh_fill")), options.get("fill_index"))
        target = self._draw_target(rng, fill, options.get("target"))
        est_pos, est_rot = draw_estimate_noise(rng, cfg.pose_noise_position, cfg.pose_noise_angle)
        start, start_quat = draw_tcp_start(rng)
        self._start_episode(fill, target, est_pos, est_rot, start, start_quat, 0)
        return self._observe(), self._info(None, False)

    def step(self, action):
        move = apply_action(self.action_limits, self._p, self._q, action)
        self._p = p = move.position
        if move.axes is not None:
            self._q, self._tcp_axes = move.wxyz, move.axes
        self._t += 1
        collision = self._collide()
        _, ty, tz = self._tcp_axes
        _, dist, _, angle = self._true_target.error(p, ty, tz)
        area = self._area
        success = (
            collision is None
            and dist <= area.position_tolerance
            and (angle <= area.angle_tolerance)
        )
        obs = self._observe()
        terms = self._reward(collision, success)
        terminated = success or collision is not None
        truncated = not terminated and self._t >= self.config.max_steps
        info = self._info(collision, success, terms, error=(dist, angle))
        return obs, _total(terms), terminated, truncated, info

    def render(self):
        if self.render_mode is not None:
            raise RuntimeError(
                "BinPickingEnv has no offscreen renderer; watch episodes in the "
                "studio's viser scene"
            )

    # -- internals -------------------------------------------------------------------------
    def _draw_target(self, rng: np.random.Generator, fill: Fill, requested: Any) -> int:
        """The episode's target slot (a version may draw among other candidates)."""
        return draw_target(rng, fill, self.config.target_selection, self.scene.n_parts, requested)

    def _start_episode(self, fill, target, est_pos, est_rot, tcp_pos, tcp_quat, t) -> None:
        """Set up an episode; also the path a snapshot restores through."""
        self._fill, self._target, self._t = fill, target, t
        mujoco.mj_resetData(self.model, self.data)
        fill.apply(self.scene, self.data)
        self._est_noise = (np.asarray(est_pos, float), np.asarray(est_rot, float))
        self._true_pos = fill.qpos[target, :3].copy()
        self._true_rot = quat_to_mat(fill.qpos[target, 3:])
        self._est_pos = self._true_pos + self._est_noise[0]
        self._est_rot = self._est_noise[1] @ self._true_rot
        self._area = self.scene.specs[target].grasp
        self._true_g_pos, self._true_g_rot = grasp_frame(self._area, self._true_pos, self._true_rot)
        self._est_g_pos, self._est_g_rot = grasp_frame(self._area, self._est_pos, self._est_rot)
        self._neighbours, n_pos, n_axes = nearest_neighbours(fill, target, self._axes)
        self._true_target = GraspTarget(self._area, self._true_g_pos, self._true_g_rot)
        planned = None
        if fill.clearance[target] > 0:  # the fill's collision-free plan, seen through the estimate
            local = fill.grasp[target]
            planned = (
                self._est_pos + self._est_rot @ local[:3],
                self._est_rot @ quat_to_mat(local[3:]),
            )
        self._est_target = GraspTarget(self._area, self._est_g_pos, self._est_g_rot, planned)
        self._p = np.asarray(tcp_pos, float).tolist()
        self._q = np.asarray(tcp_quat, float).tolist()
        self._tcp_axes = quat_axes(self._q)
        radii = self._radii[self._neighbours]
        self._observation.start(self._est_pos, self._est_rot, n_pos, n_axes, radii)
        self._approach = self._est_target.approach
        self._last_potential = 0.0
        self._observe()
        self._last_potential = self._potential()

    def _collide(self) -> str | None:
        """The most telling contact of the gripper at the TCP pose, or ``None``."""
        n = place_gripper(self.scene, self.data, self._p, self._q)
        return most_telling(self.scene, self._target, self.data.contact, range(n)) if n else None

    def _observe(self) -> np.ndarray:
        """The observation now (a copy); keeps the goal error the shaping potential reads."""
        elapsed = self._t / self.config.max_steps
        obs, dist, angle = self._observation.write(
            self._p, self._q, self._tcp_axes, self._est_target, self._approach, elapsed
        )
        self._est_err = (dist, angle)
        return obs

    def _potential(self) -> float:
        dist, angle = self._est_err
        return -(dist + self.config.dense_angle_weight * angle)

    # -- reward and info -------------------------------------------------------------------
    def _reward(self, collision: str | None, success: bool) -> dict[str, float]:
        """The step's reward terms (the reward is their sum); updates the shaping potential.

        Called after ``_observe`` (the potential reads its goal error). With shaping off the
        potential is not updated: switching it back on shapes from the last shaped state.
        """
        cfg = self.config
        shaping = 0.0
        if self.dense_reward:
            potential = self._potential()
            shaping = cfg.dense_scale * (potential - self._last_potential)
            self._last_potential = potential
        return {
            "success": cfg.success_reward if success else 0.0,
            "collision": -cfg.collision_penalty if collision is not None and not success else 0.0,
            "shaping": shaping,
        }

    def _info(
        self,
        collision: str | None,
        success: bool,
        terms: dict[str, float] | None = None,
        *,
        error: tuple[float, float] | None = None,
    ) -> dict[str, Any]:
        """The info of a step (and, with no terms yet, of a reset): the one place it is built.

        ``error``: (distance, angle) to the true grasp when the caller has it already.
        """
        if error is None:
            _, ty, tz = self._tcp_axes
            _, dist, _, angle = self._true_target.error(self._p, ty, tz)
        else:
            dist, angle = error
        return {
            "is_success": success,
            "collision": collision,
            "distance": dist,
            "angle_error": angle,
            "target": self._target,
            "reward_terms": terms if terms is not None else dict.fromkeys(self.REWARD_TERMS, 0.0),
        }


def _total(terms: dict[str, float]) -> float:
    """The reward of a step: the sum of its terms (at most one of them is not shaping)."""
    return float(sum(terms.values(), 0.0))
