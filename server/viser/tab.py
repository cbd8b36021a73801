"""One browser tab of the viser page: its scene, GUI panel and hotkeys, following one session.

Per tab (``client.scene``/``client.gui``, so tabs never see each other's nodes): the bin and
parts as meshes (target in orange), the target's grasp area (green), the gripper at the TCP, a
transform gizmo for the TCP target (servoed by the session within the action limits), and in
AV mode the snapshot's point cloud (float32) and pose estimates as frames with confidence
labels. The GUI panel shows mode, recording state, step, reward, collision and success, with
the recording buttons, and registers the keymap of docs/api.md as hotkeys. Everything live
sits under ``/scene``; a demo replay hides it and plays under ``/replay``. The drawing itself:
`server.viser.scene`; the policy folder: `server.viser.takeover`; training: `.training`.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from typing import Any

import numpy as np
import viser

from server.core import geometry
from server.core.errors import StudioError
from server.core.session import Session
from server.core.session_events import SessionEvent
from server.core.teleop import KEYMAP, RECORD_KEY, TeleopError
from server.viser.scene import (
    GRIPPER_COLOUR,
    draw_bin,
    draw_cloud,
    draw_estimates,
    draw_grasp_area,
    draw_gripper,
    draw_parts,
    draw_tcp,
)
from server.viser.takeover import PolicyControls
from server.viser.training import TrainingPanel

log = logging.getLogger("avstudio.viser")
REPLAY_COLOUR = (120, 160, 255)


def keymap_markdown() -> str:
    rows = [f"| `{k}` | {desc} |" for k, (_, _, desc) in KEYMAP.items()]
    return "\n".join(
        ["| key | motion |", "|---|---|", *rows, f"| `{RECORD_KEY}` | start / stop recording |"]
    )


class ClientView:
    """One browser tab: its scene, GUI and hotkeys, following one session."""

    def __init__(self, frontend, client: viser.ClientHandle, session: Session) -> None:
        self.frontend, self.client, self.session = frontend, client, session
        self._lock = threading.Lock()
        self._dragging = False
        self._replaying = False
        self._parts: list[Any] = []
        self._last_panel = 0.0
        self._build_gui()
        self._build_scene()
        self._remove_listener = session.add_listener(self._on_event)
        self.training = TrainingPanel(self)  # training progress and the policy-preview ghost

    # -- scene ---------------------------------------------------------------------------
    def _build_scene(self) -> None:
        scene, session = self.client.scene, self.session
        geo = session.scene_geometry()
        points = geometry.cloud_points(session.scene_snapshot)
        gripper_mesh = geometry.gripper_mesh(session.gripper)
        with self.client.atomic():
            self._root = scene.add_frame("/scene", show_axes=False)
            draw_bin(scene, geo["bin"]["boxes"], "/scene/bin/slab{i}", wall_opacity=0.85)
            self._add_parts(geo)
            if points is not None:
                draw_cloud(scene, points, "/scene/cloud")
            draw_estimates(scene, geo["estimates"], "/scene")
            tcp = geo["tcp"]
            self._tcp = draw_tcp(
                scene, "/scene/tcp", position=tuple(tcp["position"]), wxyz=tuple(tcp["wxyz"])
            )
            draw_gripper(scene, gripper_mesh, "/scene/tcp/gripper", GRIPPER_COLOUR, opacity=0.9)
            self._gizmo = scene.add_transform_controls(
                "/scene/target",
                scale=0.12,
                position=tuple(tcp["position"]),
                wxyz=tuple(tcp["wxyz"]),
            )
        self._gizmo.on_update(self._on_gizmo)

    def _add_parts(self, geo: dict[str, Any]) -> None:
        for handle in self._parts:
            with contextlib.suppress(Exception):
                handle.remove()
        scene = self.client.scene
        self._parts = draw_parts(scene, geo["parts"], "/scene")
        self._parts.append(draw_grasp_area(scene, geo["grasp_area"], "/scene/grasp_area"))

    def _on_gizmo(self, event) -> None:
        phase = getattr(event, "phase", "update")
        self._dragging = phase != "end"
        handle = event.target
        rot = geometry.quat_matrix(handle.wxyz)
        try:
            self.session.set_target(np.asarray(handle.position), rot, "mouse")
        except (StudioError, TeleopError) as exc:  # e.g. dragged farther than MAX_COORDINATE_M
            self.notify("Target refused", str(exc), "red")

    # -- GUI -----------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui, session = self.client.gui, self.session
        gui.configure_theme(control_width="medium")
        with gui.add_folder("AV Studio"):
            self._panel = gui.add_markdown(self._panel_text(session.state()))
            # each handler right after its button: a click that arrives while the rest of the
            # panel is built is not lost
            self._start = gui.add_button("Start recording", color="red")
            self._start.on_click(lambda _: self._recording("start"))
            self._stop = gui.add_button("Stop recording")
            self._stop.on_click(lambda _: self._recording("stop"))
            self._accept = gui.add_button("Accept", color="green")
            self._accept.on_click(lambda _: self._recording("accept"))
            self._discard = gui.add_button("Discard")
            self._discard.on_click(lambda _: self._recording("discard"))
            self._new = gui.add_button("New scene")
            self._new.on_click(lambda _: self._reset())
        self.policy_controls = PolicyControls(self)  # "Policy drives" / "Hand back"
        with gui.add_folder("Keyboard teleop", expand_by_default=False):
            gui.add_markdown(keymap_markdown())
        self._commands = []
        for key, (_, _, desc) in KEYMAP.items():
            command = gui.add_command(f"{key}: move {desc}", hotkey=key)
            command.on_trigger(lambda _, k=key: self._key(k))
            self._commands.append(command)
        record = gui.add_command("R: start / stop recording", hotkey=RECORD_KEY)
        record.on_trigger(lambda _: self._toggle())
        self._commands.append(record)

    def _panel_text(self, state: dict[str, Any]) -> str:
        s = self.session
        where = f"fault `{s.fault_id[:8]}`" if s.fault_id else f"scene `{s.scene_id or 'random'}`"
        return (
            f"**{s.mode.upper()}** session `{s.id}` · {where}  \n"
            f"recording: **{state['recording']}** ({state['recorded_steps']} steps)  \n"
            f"episode {state['episode']} · step **{state['step']}** · "
            f"reward {state['reward']:+.3f} · return {state['return']:+.3f}  \n"
            f"collision: **{state['collision'] or '-'}** · "
            f"success: **{'yes' if state['success'] else 'no'}**"
        )

    def notify(self, title: str, body: str, color: str | None = None) -> None:
        with contextlib.suppress(Exception):
            self.client.add_notification(title, body, auto_close_seconds=4.0, color=color)

    def guard(self, fn, *args) -> None:
        """Run a GUI action; a refusal or a failure becomes a notification, never a crash."""
        try:
            fn(*args)
        except StudioError as exc:
            self.notify("Not now", str(exc), "yellow")
        except Exception as exc:  # a GUI callback must never take the tab down
            log.exception("viser action failed")
            self.notify("Error", str(exc), "red")

    def _key(self, key: str) -> None:
        self.guard(self.session.submit_key, key, "keyboard")

    def _toggle(self) -> None:
        self.guard(self.session.toggle_recording, None)

    def _recording(self, action: str) -> None:
        self.guard(self.session.recording_command, action)

    def _reset(self) -> None:
        self.guard(self.session.reset, None)

    # -- session events ------------------------------------------------------------------
    def _on_event(self, event: SessionEvent) -> None:
        kind, state = event.kind, event.state
        if kind == "closed":
            self.notify("Session closed", f"session {self.session.id} was closed", "red")
            return
        tcp = state["tcp"]
        self._tcp.position, self._tcp.wxyz = tcp["position"], tcp["wxyz"]
        if event.restarted:
            self._add_parts(self.session.scene_geometry())
        if not self._dragging and (kind != "step" or event.source != "mouse"):
            self._gizmo.position, self._gizmo.wxyz = tcp["position"], tcp["wxyz"]
        now = time.monotonic()
        if kind != "step" or now - self._last_panel > 0.05 or state["done"]:
            self._last_panel = now
            self._panel.content = self._panel_text(state)
        if kind == "step" and state["done"]:
            if state["success"]:
                self.notify("Grasp reached", f"success after {state['step']} steps", "green")
            elif state["collision"]:
                self.notify("Collision", f"the gripper hit the {state['collision']}", "red")
            else:
                self.notify("Episode over", "step limit reached", "yellow")
        if kind in ("recording", "stored") and event.detail:
            self.notify("Recording", event.detail, "blue")

    # -- replay --------------------------------------------------------------------------
    def replay(self, episode, geo: dict[str, Any] | None, speed: float) -> None:
        """Play a demo's TCP poses in this tab; the live scene is hidden meanwhile."""
        with self._lock:
            if self._replaying:
                raise StudioError("a replay is already running in this tab")
            self._replaying = True
        scene = self.client.scene
        handles: list[Any] = []
        self._root.visible = False
        try:
            if geo is not None:
                handles += draw_parts(scene, geo["parts"], "/replay")
                handles += draw_bin(scene, geo["bin"]["boxes"], "/replay/bin/{i}")
            grip = geometry.gripper_mesh(self.session.gripper)
            frame = draw_tcp(scene, "/replay/tcp")
            handles.append(frame)
            handles.append(draw_gripper(scene, grip, "/replay/tcp/gripper", REPLAY_COLOUR))
            self.notify("Replay", f"demo {episode.id[:8]}: {len(episode.actions)} steps", "blue")
            dt = float(episode.extra.get("control_dt", 0.04)) / speed
            for state in episode.mj_state:
                frame.position, frame.wxyz = state[:3], state[3:7]
                time.sleep(dt)  # playback pacing: robot time / speed
        finally:
            for handle in reversed(handles):
                with contextlib.suppress(Exception):
                    handle.remove()
            self._root.visible = True
            with self._lock:
                self._replaying = False

    def close(self) -> None:
        self._remove_listener()
        self.policy_controls.close()
        self.training.close()
