"""The viser tab's "Policy" folder: a "Policy drives" checkbox and a "Hand back" button.

What they drive is `server.core.takeover` (the autopilot and the takeover labels); this file is
only its GUI, kept in step with the session through its ``autopilot`` events.
"""

from __future__ import annotations

import contextlib

from server.core.errors import StudioError
from server.core.session_events import SessionEvent
from server.core.takeover import OFF, engage


class PolicyControls:
    """One tab's policy folder; `close()` unsubscribes it from the session."""

    def __init__(self, view) -> None:
        self.view = view
        self.session, self.studio = view.session, view.frontend.studio
        gui = view.client.gui
        with gui.add_folder("Policy"):
            self._checkbox = gui.add_checkbox(
                "Policy drives", initial_value=self.session.autopilot is not None
            )
            self._hand_back = gui.add_button("Hand back", disabled=True)
        self._checkbox.on_update(self._on_toggle)
        self._hand_back.on_click(lambda _: view.guard(self.session.hand_back))
        self._remove_listener = self.session.add_listener(self._on_event)

    def _on_toggle(self, _) -> None:
        try:
            if self._checkbox.value:
                engage(self.studio, self.session)
            else:
                self.session.disengage_autopilot()
        except (StudioError, ValueError) as exc:
            self.view.notify("Policy", str(exc), "yellow")
            with contextlib.suppress(Exception):
                self._checkbox.value = self.session.autopilot is not None

    def _on_event(self, event: SessionEvent) -> None:
        if event.kind != "autopilot":
            return
        state = event.autopilot or OFF
        with contextlib.suppress(Exception):
            if self._checkbox.value != state["on"]:
                self._checkbox.value = state["on"]
            self._hand_back.disabled = not (state["on"] and state["driver"] == "operator")
        if event.detail:
            self.view.notify("Policy", event.detail, "blue")

    def close(self) -> None:
        self._remove_listener()
