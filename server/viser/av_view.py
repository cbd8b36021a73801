"""The "AV view" folder of an AV session's tab: what of the fused view is drawn, and how.

Why: an AV scene shows three layers over each other — the camera's point cloud, the pose
estimates, the twin's parts rebuilt from them — and an operator checking a fault must see one
through the other. The folder has, for the **cloud**, a toggle, point size, opacity and a
colouring (flat, by height, by instance: `server.viser.scene.cloud_colours`); for the
**estimates**, toggles for the frames and the labels and a confidence threshold below which
an estimate is hidden; and a toggle for the **twin's parts** (their handles come from the tab,
which redraws them on every restart). Opacity below 1 draws the cloud as translucent
octahedra (`server.viser.scene.draw_cloud_splats`): viser 1.1.1 point clouds are opaque.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from server.viser.scene import (
    cloud_colours,
    draw_cloud,
    draw_cloud_splats,
)

CLOUD_NAME = "/scene/cloud"
COLOURINGS = ("height", "instance", "flat")


class AvView:
    """One AV tab's view controls (see the module docstring)."""

    def __init__(
        self,
        client: viser.ClientHandle,
        points: np.ndarray | None,
        parts: list[dict[str, Any]],
        estimates: list[tuple[Any, Any, float]],
        part_handles: Callable[[], list[Any]],
    ) -> None:
        self._scene = client.scene
        self._points, self._parts = points, parts
        self._estimates, self._part_handles = estimates, part_handles
        self._cloud: Any = None
        self._lock = threading.Lock()
        gui = client.gui
        with gui.add_folder("AV view"):
            has_cloud = points is not None
            self.cloud = gui.add_checkbox(
                "Point cloud", initial_value=has_cloud, disabled=not has_cloud
            )
            self.point_size = gui.add_slider(
                "Point size (mm)", min=0.5, max=10.0, step=0.5, initial_value=2.0
            )
            self.opacity = gui.add_slider(
                "Cloud opacity", min=0.1, max=1.0, step=0.05, initial_value=1.0
            )
            self.colouring = gui.add_dropdown("Colour by", COLOURINGS, initial_value="height")
            self.frames = gui.add_checkbox("Estimate frames", initial_value=True)
            self.labels = gui.add_checkbox("Estimate labels", initial_value=True)
            self.min_confidence = gui.add_slider(
                "Min confidence", min=0.0, max=1.0, step=0.05, initial_value=0.0
            )
            self.twin_parts = gui.add_checkbox("Twin parts", initial_value=True)
        for widget in (self.cloud, self.point_size, self.opacity, self.colouring):
            widget.on_update(lambda _: self.draw_cloud())
        for widget in (self.frames, self.labels, self.min_confidence):
            widget.on_update(lambda _: self.apply_estimates())
        self.twin_parts.on_update(lambda _: self.apply_parts())
        self.draw_cloud()
        self.apply_estimates()

    def draw_cloud(self) -> None:
        """(Re)draw the cloud as the controls say: a point cloud at full opacity, else splats."""
        with self._lock:
            if self._cloud is not None:
                with contextlib.suppress(Exception):
                    self._cloud.remove()
                self._cloud = None
            if self._points is None or not self.cloud.value:
                return
            colours = cloud_colours(self._points, self.colouring.value, self._parts)
            size = float(self.point_size.value) / 1000.0
            opacity = float(self.opacity.value)
            if opacity >= 1.0:
                self._cloud = draw_cloud(self._scene, self._points, CLOUD_NAME, colours, size)
            else:
                self._cloud = draw_cloud_splats(
                    self._scene, self._points, CLOUD_NAME, colours, size, opacity
                )

    def apply_estimates(self) -> None:
        """Frames and labels shown as toggled, and only at or over the confidence threshold."""
        threshold = float(self.min_confidence.value)
        for frame, label, confidence in self._estimates:
            keep = confidence >= threshold - 1e-9
            frame.show_axes = bool(self.frames.value)
            frame.visible = keep
            label.visible = keep and bool(self.labels.value)

    def apply_parts(self) -> None:
        """The twin's parts (and the grasp band) shown or hidden; the tab calls it after a
        redraw too."""
        for handle in self._part_handles():
            with contextlib.suppress(Exception):
                handle.visible = bool(self.twin_parts.value)
