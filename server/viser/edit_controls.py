"""The viser tab's "Fix the take" folder: undo the last N steps, re-record, trim to [a, b).

What they do is `server.core.recording_edit`; this file is only its GUI: a number and a button
each, enabled only when they apply (undo while recording with steps, re-record while recording
or in review, trim once there is a take), kept in step with the session through its events.
Gamepads and 3D mice cannot reach this page (viser runs no custom JS): they drive the desktop
3D client, ``/xr.html?session=ID`` (webui/README.md), which has the same three edits.
"""

from __future__ import annotations

import contextlib
from typing import Any
from urllib.parse import quote

from server.core.session_events import SessionEvent

UNDO_DEFAULT = 5  # steps: about 0.2 s of robot time, a typical overshoot


def desktop_client_note(session_id: str) -> str:
    """Where a gamepad or 3D mouse can drive this session: viser cannot read them."""
    return (
        "Gamepad, 3D mouse or hold-to-move keys: this page cannot read them (viser runs no "
        f"custom JS); drive from the [desktop client](/xr.html?session={quote(session_id)})."
    )


class EditControls:
    """One tab's edit folder; `close()` unsubscribes it from the session."""

    def __init__(self, view) -> None:
        self.view, self.session = view, view.session
        gui = view.client.gui
        with gui.add_folder("Fix the take"):
            self._undo_steps = gui.add_number(
                "Steps to undo", UNDO_DEFAULT, min=1, max=10_000, step=1,
                hint="how many of the last recorded steps the twin goes back",
            )  # fmt: skip
            self._undo = gui.add_button("Undo steps", disabled=True)
            self._undo.on_click(lambda _: view.guard(self._do_undo))
            self._rerecord = gui.add_button("Re-record", disabled=True)
            self._rerecord.on_click(lambda _: view.guard(self.session.rerecord))
            self._trim_start = gui.add_number("Keep from step", 0, min=0, max=10_000, step=1)
            self._trim_end = gui.add_number(
                "Keep up to step", 1, min=1, max=10_000, step=1,
                hint="exclusive: [from, up to) is kept; the take's length keeps its end",
            )  # fmt: skip
            self._trim = gui.add_button("Trim take", disabled=True)
            self._trim.on_click(lambda _: view.guard(self._do_trim))
            gui.add_markdown(desktop_client_note(self.session.id))
        self._shown: tuple[Any, ...] | None = None
        self._registered = False  # the frontend has listed this tab (it does after building)
        self._refresh(self.session.state())
        self._remove_listener = self.session.add_listener(self._on_event)

    def _do_undo(self) -> None:
        self.session.undo(int(self._undo_steps.value))

    def _do_trim(self) -> None:
        self.session.trim(int(self._trim_start.value), int(self._trim_end.value))

    @staticmethod
    def applicable(state: dict[str, Any]) -> dict[str, bool]:
        """Which edits apply in a session state (what the buttons' enabled flags show)."""
        recording, steps = state["recording"], state["recorded_steps"]
        return {
            "undo": recording == "recording" and steps > 0,
            "rerecord": recording in ("recording", "review"),
            "trim": recording in ("recording", "review") and steps > 0,
        }

    def _refresh(self, state: dict[str, Any]) -> None:
        can = self.applicable(state)
        shown = (can["undo"], can["rerecord"], can["trim"], state["recording"])
        if shown == self._shown:  # most steps change nothing here: send nothing
            return
        entering_review = state["recording"] == "review" and (
            self._shown is None or self._shown[3] != "review"
        )
        self._shown = shown
        with contextlib.suppress(Exception):  # a tab that went away
            self._undo.disabled = not can["undo"]
            self._rerecord.disabled = not can["rerecord"]
            self._trim.disabled = not can["trim"]
            if entering_review:  # the whole take is the default range
                self._trim_start.value = 0
                self._trim_end.value = max(1, state["recorded_steps"])

    def _on_event(self, event: SessionEvent) -> None:
        if self._tab_gone():
            self.close()
            return
        if event.kind != "closed":
            self._refresh(event.state)

    def _tab_gone(self) -> bool:
        """The frontend dropped this tab (it does on disconnect, before the tab's close)."""
        views = getattr(self.view.frontend, "views", None)
        if views is None:
            return False
        listed = views.get(self.view.client.client_id) is self.view
        self._registered = self._registered or listed
        return self._registered and not listed

    def close(self) -> None:
        self._remove_listener()
