"""`apply_action`: the one action → TCP pose rule, the same pose the env steps to."""

from __future__ import annotations

import math

import numpy as np
import pytest

import twin
from twin.kinematics import MAX_TILT_DEG, Z_RANGE, ActionError, ActionLimits, apply_action

LIMITS = ActionLimits(max_translation=0.01, max_rotation=0.1, half_x=0.17, half_y=0.13)
DOWN = [0.0, 1.0, 0.0, 0.0]  # wxyz: 180° about x, the approach axis straight down


@pytest.mark.parametrize("env_class", [twin.BinPickingEnv, twin.BinPickingEnvV2])
@pytest.mark.parametrize("mode", ["full", "single_axis"])
def test_the_env_steps_exactly_to_the_pose_apply_action_gives(env_class, mode):
    env = env_class(fill_cache_dir=None, pool_size=2, action_mode=mode)
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(40):
        state = env.replay_state()
        action = rng.uniform(-1.5, 1.5, 6).astype(np.float32)
        move = apply_action(env.action_limits, state[:3], state[3:], action)
        _, _, terminated, truncated, _ = env.step(action)
        assert env.replay_state().tolist() == [*move.position, *move.wxyz]
        if terminated or truncated:
            env.reset(seed=3)


def test_translation_is_clipped_capped_and_clamped():
    move = apply_action(LIMITS, [0.0, 0.0, 0.2], DOWN, [3, 3, 3, 0, 0, 0])
    step = np.subtract(move.position, [0.0, 0.0, 0.2])
    assert np.linalg.norm(step) == pytest.approx(0.01)
    assert np.allclose(step, 0.01 / math.sqrt(3))
    assert move.wxyz == DOWN and move.axes is None and move.rotvec is None
    assert apply_action(LIMITS, [0.169, -0.129, 0.349], DOWN, [1, -1, 1, 0, 0, 0]).position == [
        0.17,
        -0.13,
        Z_RANGE[1],
    ]
    assert (
        apply_action(LIMITS, [0.0, 0.0, -0.015], DOWN, [0, 0, -1, 0, 0, 0]).position[2]
        == Z_RANGE[0]
    )


def test_single_axis_keeps_the_largest_component():
    limits = ActionLimits(**{**vars(LIMITS), "single_axis": True})
    move = apply_action(limits, [0.0, 0.0, 0.2], DOWN, [0.3, -0.8, 0.5, 0.2, 0.1, 0.0])
    assert np.allclose(move.position, [0.0, -0.008, 0.2]) and move.rotvec is None
    turned = apply_action(limits, [0.0, 0.0, 0.2], DOWN, [0.1, 0.0, 0.0, 0.0, 0.0, -0.9])
    assert turned.position == [0.0, 0.0, 0.2] and turned.rotvec == pytest.approx((0.0, 0.0, -0.09))


def test_a_rotation_past_the_tilt_limit_is_not_applied():
    # tilt the approach axis step by step about x: it stops at the limit, never beyond it
    q = DOWN
    for _ in range(40):
        move = apply_action(LIMITS, [0.0, 0.0, 0.2], q, [0, 0, 0, 1, 0, 0])
        q = move.wxyz
    _, x, y, _ = q
    approach_z = 1 - 2 * (x * x + y * y)
    assert -approach_z >= math.cos(math.radians(MAX_TILT_DEG))
    refused = apply_action(LIMITS, [0.0, 0.0, 0.2], q, [0, 0, 0, 1, 0, 0])
    assert refused.wxyz == list(q) and refused.axes is None and refused.rotvec is None


def test_inputs_are_left_untouched():
    position, wxyz = [0.0, 0.0, 0.2], list(DOWN)
    apply_action(LIMITS, position, wxyz, [1, 0, 0, 0, 0, 1])
    assert position == [0.0, 0.0, 0.2] and wxyz == DOWN


@pytest.mark.parametrize("bad", [[0.0] * 5, [0, 0, math.nan, 0, 0, 0], [math.inf, 0, 0, 0, 0, 0]])
def test_a_bad_action_is_refused_clearly(bad):
    with pytest.raises(ActionError, match="action must"):
        apply_action(LIMITS, [0.0, 0.0, 0.2], DOWN, bad)
