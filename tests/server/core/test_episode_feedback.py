"""Episode feedback on a real env and session: error to the grasp, clearance, outcome, controls.

The numbers are checked against the env's own judgement (``info["distance"]``,
``info["angle_error"]``, ``is_success``, ``collision``), so the panel can never disagree with
the success test it reports on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.core.episode_feedback import (
    CONTACT_WARNING_M,
    LOOKAHEAD_M,
    FeedbackProbe,
    outcome_of,
    terminal_message,
)
from server.core.operator_controls import enabled_controls, why_not_start
from server.core.teleop import KEY_SCALE_RANGE, TeleopError, key_action
from tests.polling import scaled
from tests.server.conftest import make_studio
from twin.demonstrator import ScriptedDemonstrator
from twin.env import BinPickingEnv


@pytest.fixture(scope="module")
def env():
    e = BinPickingEnv(pool_size=2)
    yield e
    e.close()


def _measure(probe: FeedbackProbe, env, info=None, step=0):
    info = info or {}
    return probe.measure(
        env,
        step=step,
        success=bool(info.get("is_success")),
        collision=info.get("collision"),
        done=False,
    )


def test_error_to_the_grasp_is_what_the_env_judges_success_by(env):
    env.reset(seed=4)
    probe = FeedbackProbe(env)
    for action in ([0, 0, -1, 0, 0, 0], [1, 0, 0, 0, 0, 0.5], [0, 1, 0, 0.3, 0, 0]):
        _, _, _, _, info = env.step(np.asarray(action, np.float32))
        fb = _measure(probe, env, info, step=1)
        assert fb.distance_m == pytest.approx(info["distance"], abs=1e-5)
        assert fb.angle_deg == pytest.approx(math.degrees(info["angle_error"]), abs=1e-2)
        assert fb.max_steps == 200 and fb.robot_time_s == pytest.approx(0.04)
    env.reset(seed=5)  # a new episode: the probe follows the new target
    _, _, _, _, info = env.step(np.zeros(6, np.float32))
    assert _measure(probe, env, info).distance_m == pytest.approx(info["distance"], abs=1e-5)


def test_clearance_warns_before_the_gripper_touches_a_wall(env):
    env.reset(seed=4)
    probe = FeedbackProbe(env)
    _, rotation = env.tcp_pose()
    high = _measure(probe, env)  # the start pose: 20-25 cm above the floor, clear
    assert high.clearance.distance_m is None and not high.clearance.warning
    # sweep the TCP toward the +x wall at mid height, 2 mm at a time, until it touches
    seen = []
    for x in np.arange(0.0, 0.4, 0.002):
        env.place_tcp(np.array([x, 0.0, 0.09]), rotation)
        gap = _measure(probe, env).clearance
        seen.append(gap)
        if gap.distance_m == 0.0:
            break
    measured = [g for g in seen if g.distance_m is not None]
    assert measured[-1].distance_m == 0.0 and measured[-1].nearest == "wall"
    assert all(g.nearest == "wall" for g in measured)
    gaps = [g.distance_m for g in measured]
    assert gaps == sorted(gaps, reverse=True)  # nearer each step
    assert CONTACT_WARNING_M < gaps[0] <= LOOKAHEAD_M
    assert [g.warning for g in measured] == [gap < CONTACT_WARNING_M for gap in gaps]
    assert sum(g.warning for g in measured) >= 3  # warned steps before the touch


def test_a_demonstrated_grasp_ends_in_success_with_the_fingers_clear_of_the_target(env):
    env.reset(seed=0)
    demo = ScriptedDemonstrator(env, seed=0)
    demo.reset()
    probe = FeedbackProbe(env)
    obs = None
    for step in range(1, 201):
        obs, _, terminated, truncated, info = env.step(demo.act(obs))
        fb = _measure(probe, env, info, step)
        if terminated or truncated:
            break
    assert info["is_success"]
    assert fb.in_tolerance and fb.distance_m <= fb.position_tolerance_m
    assert fb.clearance.nearest == "target" and not fb.clearance.warning  # straddled, not hit
    done = probe.measure(env, step=step, success=True, collision=None, done=True)
    assert done.outcome == "success"
    assert done.message.startswith(f"Success: grasp reached in {step} steps")


def test_outcomes_and_their_lines():
    assert outcome_of(False, None, False) is None
    assert outcome_of(True, None, True) == "success"
    assert outcome_of(False, "wall", True) == "collision"
    assert outcome_of(False, None, True) == "out_of_steps"
    assert terminal_message(None, None, 3, 200) == ""
    assert "Collision with the bin wall at step 7" in terminal_message("collision", "wall", 7, 200)
    assert "Collision with another part" in terminal_message("collision", "part", 7, 200)
    assert terminal_message("out_of_steps", None, 200, 200).startswith("Out of steps (200/200)")
    for outcome in ("success", "collision", "out_of_steps"):
        assert "New scene" in terminal_message(outcome, "floor", 1, 200)


@pytest.fixture
def short_studio(tmp_path):
    studio = make_studio(tmp_path / "data", env_options={"pool_size": 2, "max_steps": 3})
    yield studio
    studio.close()


def test_the_session_state_carries_the_feedback_to_the_end(short_studio):
    session = short_studio.create_session(mode="vr", operator="ana", seed=1)
    fb = session.state()["feedback"]
    assert fb["step"] == 0 and fb["max_steps"] == 3 and fb["outcome"] is None
    assert fb["message"] == "" and fb["distance_m"] > 0.05
    assert set(fb["clearance"]) == {"distance_m", "nearest", "warning"}
    for _ in range(3):
        state = session.submit_key("U").result(scaled(10))
    fb = state["feedback"]
    assert state["done"] and fb["outcome"] == "out_of_steps" and fb["robot_time_s"] == 0.12
    assert fb["message"].startswith("Out of steps (3/3)")
    after = session.submit_key("U").result(scaled(10))  # dropped: the episode is over
    assert after["step"] == 3
    assert session.reset()["feedback"]["outcome"] is None


def test_a_collision_is_the_outcome_and_the_warning_came_first(studio):
    session = studio.create_session(mode="vr", operator="ana", seed=2)
    warned_before = False
    for _ in range(60):
        state = session.submit_key("O").result(scaled(10))  # straight down
        if state["done"]:
            break
        warned_before = warned_before or state["feedback"]["clearance"]["warning"]
    fb = state["feedback"]
    assert state["collision"] and fb["outcome"] == "collision"
    assert fb["clearance"]["warning"] and fb["clearance"]["distance_m"] == 0.0
    assert warned_before, "no clearance warning before the collision"
    assert state["collision"] in fb["message"] or "part" in fb["message"]


CONTROLS = ("start", "stop", "accept", "discard", "new_scene")


@pytest.mark.parametrize(
    ("recording", "counting", "enabled"),
    [
        ("idle", False, {"start", "new_scene"}),
        ("idle", True, {"stop"}),  # Stop cancels the countdown
        ("recording", False, {"stop"}),
        ("review", False, {"accept", "discard"}),
    ],
)
def test_buttons_apply_only_in_their_states(recording, counting, enabled):
    controls = enabled_controls({"recording": recording}, counting).to_dict()
    assert controls == {name: name in enabled for name in CONTROLS}
    assert (why_not_start({"recording": recording}, counting) is None) == controls["start"]


def test_key_steps_scale_within_the_range():
    assert key_action("I", 0.25).tolist() == [0.25, 0, 0, 0, 0, 0]
    assert key_action("m").tolist() == [0, 0, 0, 0, 0, -1.0]
    lo, hi = KEY_SCALE_RANGE
    for bad in (lo / 2, hi * 2, float("nan"), "1"):
        with pytest.raises(TeleopError, match="key step scale"):
            key_action("I", bad)
