"""The version rule: a registered env id names one set of reward, observation and action defaults.

Reports, stored demos and trained policies name the env id they were made in, so what an id
means must never drift. :func:`env_defaults` collects every default that shapes what an env
version rewards, observes or does with an action (the :class:`twin.env_config.EnvConfig`
defaults, the observation layout, the grasp planner's and the kinematics' constants, the
starting state's box, the version's own constructor defaults and, for v2, the lift check's
settings);
:func:`fingerprint` hashes them. ``twin.ENV_FINGERPRINTS`` stores the fingerprint beside each
registered id and ``tests/twin/test_versions.py`` fails when one no longer matches.

Changing such a default therefore means: keep the old id's defaults (or stop registering it,
as v0 was), register a new id (``avstudio/BinPicking-v3``) with the new defaults, add its
fingerprint to ``twin.ENV_FINGERPRINTS`` and a line to the env docstring's version history.
Where the cache lives (``fill_cache_dir``) is not part of a version.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
from typing import Any

import numpy as np

from twin import env as env_v1
from twin import env_v2, grasping, held_grasp, kinematics, observation, start_state
from twin.env_config import EnvConfig
from twin.lift_check import CONTACT_SEEN, FINGER_MASS, LIFT_HEIGHT, MAX_SLIP, LiftSettings
from twin.parts import PartSpec
from twin.scene import _spec_digest

NOT_VERSIONED = ("fill_cache_dir",)  # EnvConfig fields that do not change what an env means


def env_defaults(env_class: type[env_v1.BinPickingEnv]) -> dict[str, Any]:
    """Every default of ``env_class`` (BinPickingEnv or a subclass) that a version fixes."""
    config = EnvConfig()
    fields = {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(config)
        if f.name not in NOT_VERSIONED and f.name != "scene"
    }
    scene = config.scene
    fields["scene"] = {
        "parts": [_part(spec) for spec in scene.part_specs()],
        "carrier": _plain(scene.carrier),
        "gripper": _plain(scene.gripper),
        "friction": scene.friction,
    }
    arguments = {
        name: p.default
        for name, p in inspect.signature(env_class).parameters.items()
        if p.default is not inspect.Parameter.empty and name not in ("config", "render_mode")
    }
    out: dict[str, Any] = {
        "config": fields,
        "arguments": arguments,
        "reward_terms": list(env_class.REWARD_TERMS),
        "observation": {
            "size": observation.OBS_SIZE,
            "bound": observation.OBS_BOUND,
            "neighbours": observation.N_NEIGHBOURS,
            "approach_at": observation.APPROACH_AT,
            "absent_neighbour": observation.ABSENT.tolist(),
            "pregrasp_distance": grasping.PREGRASP_DISTANCE,
            "max_approach_tilt": grasping.MAX_APPROACH_TILT,
            "clearances": list(grasping.CLEARANCES),
        },
        "action": {"z_range": list(kinematics.Z_RANGE), "max_tilt_deg": kinematics.MAX_TILT_DEG},
        "start": {"tcp_box": start_state.START_BOX, "tcp_down": start_state.START_DOWN},
    }
    if issubclass(env_class, env_v2.BinPickingEnvV2):
        out["lift"] = {
            **_plain(LiftSettings()),
            "height": LIFT_HEIGHT,
            "contact_seen": CONTACT_SEEN,
            "max_slip": MAX_SLIP,
            "finger_mass": FINGER_MASS,
        }
    goal_rule = getattr(env_class, "GOAL_RULE", None)
    if goal_rule is not None:  # v3 on: where the goal grasp comes from
        out["goal"] = {
            "rule": goal_rule,
            "depths": list(held_grasp.DEPTHS),
            "max_lift_checks": held_grasp.MAX_LIFT_CHECKS,
            "noise_offset": held_grasp.NOISE_OFFSET,
            "stage_short": held_grasp.STAGE_SHORT,
            "safe_height": held_grasp.SAFE_HEIGHT,
        }
    return out


def _part(spec: PartSpec) -> list[Any]:
    """A default part slot: its geometry's digest, grasp area and density."""
    return [_spec_digest(spec), _plain(spec.grasp), spec.density]


def _plain(value: Any) -> Any:
    """JSON-ready values that do not depend on numpy's or dataclasses' repr."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"{type(value).__name__} is not a versioned default")


def fingerprint(defaults: dict[str, Any]) -> str:
    """A short stable hash of ``defaults`` (canonical JSON; floats as Python writes them)."""
    text = json.dumps(_plain(defaults), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def env_fingerprint(env_class: type[env_v1.BinPickingEnv]) -> str:
    """The fingerprint of ``env_class``'s versioned defaults."""
    return fingerprint(env_defaults(env_class))
