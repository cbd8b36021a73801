"""The operator panel of a viser tab: who and what it is bound to, the episode, the buttons.

What it shows, top to bottom, in the "AV Studio" folder:

- **binding**: mode, session id, the *full* scene or fault id (and the fault's scene), operator;
- **episode**: recording state, episode, step, reward; a step-budget bar (step / max steps,
  yellow from 75 %, red from 90 %) and the robot time; the distance and angle to the target's
  grasp area against the success tolerances; the gripper's nearest clearance, with a warning
  line before a collision (`server.core.episode_feedback`);
- **state line**: the countdown ("Recording starts in 3"), or once the episode is over its
  outcome ("Success … / Collision with … / Out of steps … — press New scene"); terminal states
  live here, not in toasts, so nothing hides them;
- **buttons** Start / Stop / Accept / Discard / New scene, each enabled only when it applies
  (`server.core.operator_controls`), and the key step slider.

The texts are plain functions of the session state, tested without a browser.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from server.core.operator_controls import EnabledControls, enabled_controls
from server.core.teleop import KEY_SCALE_RANGE

OUTCOME_ICON = {"success": "✅", "collision": "⛔", "out_of_steps": "⏱"}
CLEARANCE_NAMES = {
    "target": "the target",
    "part": "another part",
    "wall": "the bin wall",
    "floor": "the bin floor",
}


def binding_markdown(session) -> str:
    """Mode, session, the full scene or fault id, operator: what this tab records into."""
    if session.fault_id:
        where = f"fault `{session.fault_id}`"
        if session.scene_id:
            where += f" (scene `{session.scene_id}`)"
    else:
        where = f"scene `{session.scene_id or 'random'}`"
    return (
        f"**{session.mode.upper()}** session `{session.id}`  \n"
        f"{where}  \noperator **{session.operator}**"
    )


def status_markdown(state: dict[str, Any]) -> str:
    return (
        f"recording: **{state['recording']}** ({state['recorded_steps']} steps)  \n"
        f"episode {state['episode']} · step **{state['step']}** · "
        f"reward {state['reward']:+.3f} · return {state['return']:+.3f}"
    )


def budget_percent(feedback: dict[str, Any]) -> float:
    return 100.0 * min(1.0, feedback["step"] / max(1, feedback["max_steps"]))


def budget_colour(feedback: dict[str, Any]) -> str:
    share = budget_percent(feedback)
    return "red" if share >= 90 else ("yellow" if share >= 75 else "green")


def feedback_markdown(feedback: dict[str, Any]) -> str:
    """Budget, error to the grasp and clearance, as lines for the panel."""
    lines = [
        f"steps **{feedback['step']} / {feedback['max_steps']}** · "
        f"robot time {feedback['robot_time_s']:.2f} s",
        f"to grasp: **{1000 * feedback['distance_m']:.1f} mm** · "
        f"**{feedback['angle_deg']:.1f}°** (success within "
        f"{1000 * feedback['position_tolerance_m']:.0f} mm, "
        f"{feedback['angle_tolerance_deg']:.0f}°)" + (" ✓" if feedback["in_tolerance"] else ""),
    ]
    gap = feedback["clearance"]
    if gap["distance_m"] is None:
        lines.append("clearance: free")
    else:
        what = CLEARANCE_NAMES.get(gap["nearest"], gap["nearest"])
        line = f"clearance: {1000 * gap['distance_m']:.1f} mm to {what}"
        lines.append(f"⚠ **{line}: contact ahead**" if gap["warning"] else line)
    return "  \n".join(lines)


def state_line(state: dict[str, Any], countdown: int | None) -> str:
    """The big line: the countdown, or the episode's outcome; "" while an episode runs."""
    if countdown:
        return f"### ⏺ Recording starts in {countdown}…"
    feedback = state["feedback"]
    if feedback["outcome"]:
        return f"### {OUTCOME_ICON[feedback['outcome']]} {feedback['message']}"
    return ""


class Panel:
    """The "AV Studio" folder's widgets; `update` redraws them from a session state."""

    def __init__(
        self, gui: viser.GuiApi, session, actions: dict[str, Callable[[Any], Any]]
    ) -> None:
        """``actions``: each button's viser click callback, by key (start, stop, accept, ...)."""
        state = session.state()
        self._binding = gui.add_markdown(binding_markdown(session))
        self._status = gui.add_markdown(status_markdown(state))
        self._budget = gui.add_progress_bar(0.0, color="green")
        self._feedback = gui.add_markdown(feedback_markdown(state["feedback"]))
        self._line = gui.add_markdown("")
        # each handler right after its button: a click that arrives while the rest of the
        # panel is built is not lost
        self.buttons: dict[str, viser.GuiButtonHandle] = {}
        for key, label, colour in (
            ("start", "Start recording", "red"),
            ("stop", "Stop recording", None),
            ("accept", "Accept", "green"),
            ("discard", "Discard", None),
            ("new_scene", "New scene", None),
        ):
            button = gui.add_button(label, color=colour)
            button.on_click(actions[key])
            self.buttons[key] = button
        lo, hi = KEY_SCALE_RANGE
        self.key_scale = gui.add_slider(
            "Key step", min=lo, max=hi, step=0.05, initial_value=hi, hint="share of a full step"
        )
        self._enabled: EnabledControls | None = None
        self.update(state, None)

    def update(self, state: dict[str, Any], countdown: int | None) -> None:
        feedback = state["feedback"]
        self._status.content = status_markdown(state)
        self._budget.value = budget_percent(feedback)
        self._budget.color = budget_colour(feedback)
        self._feedback.content = feedback_markdown(feedback)
        self._line.content = state_line(state, countdown)
        self.enable(enabled_controls(state, countdown is not None))

    def enable(self, enabled: EnabledControls) -> None:
        if enabled == self._enabled:
            return
        self._enabled = enabled
        for key, on in enabled.to_dict().items():
            self.buttons[key].disabled = not on

    def closed(self, session_id: str) -> None:
        """The session is gone: say so where the outcome goes, and offer nothing."""
        self._line.content = (
            f"### ⛔ Session `{session_id}` was closed: nothing more is recorded here. "
            "Open a session from the studio page."
        )
        self.enable(EnabledControls(False, False, False, False, False))

    @property
    def enabled(self) -> EnabledControls | None:
        return self._enabled
