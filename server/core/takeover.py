"""Human takeover: the active policy drives a session, any operator input takes over.

``Autopilot`` is what a `server.core.session.Session` holds while a policy drives it (``POST
/api/sessions/{id}/autopilot {"on": true}`` or the viser checkbox "Policy drives"):

- with ``driver == "policy"`` the session's control loop asks the policy for an action on the
  current observation every tick (the control rate, 25 Hz) and steps it with source
  ``policy`` and label robot (0);
- any teleop input of the operator (key, gizmo, XR squeeze, REST teleop) **takes over** at
  once: ``driver`` becomes ``"operator"``, the policy stops, the operator's steps are labelled
  intervention (1), and the policy steps of the last ``PRE_WINDOW`` steps before the takeover
  (15 steps = 0.6 s at 25 Hz; robot steps only, back to the previous takeover at most) are
  relabelled pre-intervention (−10), as in Sirius (Liu et al., 2022);
- **hand back** (``{"on": true}`` again, the viser button "Hand back") returns the wheel to
  the policy: its steps are robot (0) again. ``{"on": false}`` switches the autopilot off;
  the operator's later steps are plain demo steps (−1).

A new episode (reset, start of a recording) gives the wheel back to the policy.
"""

from __future__ import annotations

import logging
from typing import Any

from demos_store import LABELS
from server.core.errors import Conflict
from server.core.inference import NO_POLICY

log = logging.getLogger("avstudio.takeover")
ROBOT, INTERVENTION = LABELS["robot"], LABELS["intervention"]
PRE_INTERVENTION = LABELS["pre_intervention"]
PRE_WINDOW = 15  # steps before a takeover labelled pre-intervention (0.6 s at 25 Hz)
POLICY_SOURCE = "policy"


class Autopilot:
    """The policy driving one session and who holds the wheel now."""

    def __init__(self, policy: Any, window: int = PRE_WINDOW) -> None:
        self.policy = policy
        self.version: str = getattr(policy, "version", "unknown")
        self.window = int(window)
        self.driver = "policy"
        self.takeovers: list[dict[str, int]] = []  # per takeover: episode step, relabelled
        self.handbacks = 0

    def act(self, obs):
        return self.policy.act(obs)

    def view(self) -> dict[str, Any]:
        return {
            "on": True,
            "driver": self.driver,
            "policy_version": self.version,
            "pre_window": self.window,
            "takeovers": len(self.takeovers),
            "handbacks": self.handbacks,
        }


OFF = {
    "on": False,
    "driver": "operator",
    "policy_version": None,
    "pre_window": PRE_WINDOW,
    "takeovers": 0,
    "handbacks": 0,
}


def engage(studio, session) -> dict[str, Any]:
    """Load the studio's active policy and let it drive `session` (or hand back to it)."""
    if session.autopilot is not None:
        return session.hand_back()
    registry = studio.policies
    if registry is None or registry.active() is None:
        raise Conflict(NO_POLICY)
    return session.engage_autopilot(registry.load())
