"""Camera presets of a viser tab: top, front, side, and following the TCP.

Why: viser's mouse camera is free, and an operator who lost the bin (or wants to judge a gap
from the side before the last step down) needs one click back to a known view. The presets
are in the world frame (= the bin frame: origin at the centre of the inner floor, z up,
metres); follow-TCP keeps the camera at a fixed offset behind and above the TCP and is moved
by the tab on step events (`CameraControls.follow`).
"""

from __future__ import annotations

import contextlib

import numpy as np
import viser

Vec3 = tuple[float, float, float]
BIN_CENTRE: Vec3 = (0.0, 0.0, 0.03)
PRESETS: dict[str, tuple[Vec3, Vec3]] = {  # name: (camera position, look-at)
    "Top": ((0.0, -0.02, 0.8), (0.0, 0.0, 0.0)),  # a hair off vertical: up stays +z
    "Front": ((0.0, -0.7, 0.28), BIN_CENTRE),
    "Side": ((0.75, 0.0, 0.28), BIN_CENTRE),
}
FOLLOW_OFFSET = np.array([0.0, -0.32, 0.22])  # m from the TCP: behind (-y) and above


def place_camera(client: viser.ClientHandle, position, look_at) -> None:
    """Point the tab's camera: from ``position`` at ``look_at`` (no-op before the page's
    first camera message: viser knows no camera to move yet)."""
    with contextlib.suppress(AssertionError):
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = tuple(float(v) for v in position)
        client.camera.look_at = tuple(float(v) for v in look_at)


class CameraControls:
    """The "Camera" folder: one button a preset and a "Follow TCP" checkbox."""

    def __init__(self, client: viser.ClientHandle, tcp_position) -> None:
        self._client = client
        self._tcp = np.asarray(tcp_position, dtype=float)
        gui = client.gui
        with gui.add_folder("Camera"):
            row = gui.add_button_group("View", tuple(PRESETS))
            row.on_click(lambda event: self.preset(event.target.value))
            self.following = gui.add_checkbox("Follow TCP", initial_value=False)
            self.following.on_update(lambda _: self._follow_now())

    def preset(self, name: str) -> None:
        self.following.value = False  # a fixed view: stop following
        position, look_at = PRESETS[name]
        place_camera(self._client, position, look_at)

    def follow(self, tcp_position) -> None:
        """A step moved the TCP: keep the camera on it when following."""
        self._tcp = np.asarray(tcp_position, dtype=float)
        if self.following.value:
            self._follow_now()

    def _follow_now(self) -> None:
        if self.following.value:
            place_camera(self._client, self._tcp + FOLLOW_OFFSET, self._tcp)
