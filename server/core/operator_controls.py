"""Which recording controls apply in a session state: one rule for every client's buttons.

Why here and not in a page: the viser panel disables its buttons by it and a REST or XR
client can ask the same question of the same state, so a button is never offered that the
session would refuse (or that would leave a pending demo nobody reviews).

- **Start**: not recording, not in review (accept or discard the last demo first), no countdown;
- **Stop**: recording, or a countdown to cancel;
- **Accept / Discard**: a demo in review;
- **New scene**: not recording, not in review, no countdown (a reset while recording is refused).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class EnabledControls:
    start: bool
    stop: bool
    accept: bool
    discard: bool
    new_scene: bool

    def to_dict(self) -> dict[str, bool]:
        return asdict(self)


def enabled_controls(state: dict[str, Any], counting_down: bool = False) -> EnabledControls:
    """What applies in ``state`` (`Session.state()`), with a start countdown running or not."""
    recording = state["recording"]
    idle = recording == "idle" and not counting_down
    return EnabledControls(
        start=idle,
        stop=recording == "recording" or counting_down,
        accept=recording == "review",
        discard=recording == "review",
        new_scene=idle,
    )


def why_not_start(state: dict[str, Any], counting_down: bool = False) -> str | None:
    """A line saying why Start does not apply now, or None when it does."""
    if counting_down:
        return "the recording is about to start"
    if state["recording"] == "recording":
        return "already recording: stop first"
    if state["recording"] == "review":
        return "accept or discard the last demo first"
    return None
