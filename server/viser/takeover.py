"""The viser tab's "Policy drives" checkbox and "Hand back" button (`server.core.takeover`)."""

from __future__ import annotations

import contextlib
from typing import Any

from server.core.errors import StudioError
from server.core.takeover import OFF, engage


def add_viser_controls(view) -> None:
    """The viser tab's "Policy drives" checkbox and "Hand back" button (server.viser.app)."""
    gui, session, studio = view.client.gui, view.session, view.frontend.studio
    with gui.add_folder("Policy"):
        checkbox = gui.add_checkbox("Policy drives", initial_value=session.autopilot is not None)
        hand_back = gui.add_button("Hand back", disabled=True)

    def on_toggle(_) -> None:
        try:
            if checkbox.value:
                engage(studio, session)
            else:
                session.disengage_autopilot()
        except (StudioError, ValueError) as exc:
            view.notify("Policy", str(exc), "yellow")
            with contextlib.suppress(Exception):
                checkbox.value = session.autopilot is not None

    def on_hand_back(_) -> None:
        view._guard(session.hand_back)

    checkbox.on_update(on_toggle)
    hand_back.on_click(on_hand_back)

    def on_event(event: dict[str, Any]) -> None:
        if event["kind"] != "autopilot":
            return
        state = event.get("autopilot") or OFF
        with contextlib.suppress(Exception):
            if checkbox.value != state["on"]:
                checkbox.value = state["on"]
            hand_back.disabled = not (state["on"] and state["driver"] == "operator")
        if event.get("detail"):
            view.notify("Policy", event["detail"], "blue")

    view._remove_autopilot_listener = session.add_listener(on_event)
