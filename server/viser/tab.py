"""One browser tab of the viser page: its scene, GUI panel and hotkeys, following one session.

Per tab (``client.scene``/``client.gui``, so tabs never see each other's nodes): the bin and
parts as meshes (target in orange), the target's grasp area (green; it and the target light up
on success), the gripper (violet) at the TCP, a transform gizmo for the TCP target (servoed by
the session within the action limits), and in AV mode the snapshot's point cloud and pose
estimates, with their controls in the "AV view" folder (`server.viser.av_view`). The panel
(`server.viser.panel`) shows the binding, the episode's feedback and its outcome, with the
recording buttons enabled only when they apply; Start (button or R) counts 3-2-1 first
(`server.core.countdown`, on the frontend's ``scheduler`` when it has one: tests give a
manual clock). The "Camera" folder holds the presets (`server.viser.camera`); the keymap of
docs/api.md is registered as hotkeys, each press a step of the panel's "Key step" size; keys
after the episode's end say once that they are ignored. Keys, panel clicks and gizmo drags run
in the order the browser sent them (`server.viser.ordered_inputs`). Everything live sits under
``/scene``; a demo replay hides it and plays under ``/replay``. The drawing itself:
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
from server.core.countdown import Countdown, ThreadScheduler
from server.core.errors import StudioError
from server.core.operator_controls import why_not_start
from server.core.session import Session
from server.core.session_events import SessionEvent
from server.core.teleop import KEY_SCALE_RANGE, KEYMAP, RECORD_KEY, TeleopError, key_action
from server.viser.av_view import AvView
from server.viser.camera import CameraControls
from server.viser.edit_controls import EditControls
from server.viser.ordered_inputs import OrderedInputs
from server.viser.panel import Panel
from server.viser.scene import (
    GRIPPER_COLOUR,
    draw_bin,
    draw_estimates,
    draw_grasp_area,
    draw_gripper,
    draw_parts,
    draw_tcp,
    show_success,
)
from server.viser.takeover import PolicyControls
from server.viser.training import TrainingPanel

log = logging.getLogger("avstudio.viser")
REPLAY_COLOUR = (120, 160, 255)
PANEL_PERIOD_S = 0.05  # the panel redraws at most 20 times a second while steps stream in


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
        self._area: Any = None
        self._target: Any = None
        self._lit = False
        self._noted_episode = 0  # the episode whose "keys are ignored" note was shown
        self._last_panel = 0.0
        self._flush_pending = False
        self._session_closed = False
        self.av_view: AvView | None = None
        self.inputs = OrderedInputs(session.id[:8])  # keys, clicks and drags in arrival order
        scheduler = getattr(frontend, "scheduler", None) or ThreadScheduler()
        self.countdown = Countdown(scheduler, self._on_countdown, self._countdown_done)
        self._build_gui()
        self._build_scene()
        self._remove_listener = session.add_listener(self._on_event)
        self._catch_up()  # a key pressed while the tab was built stepped unseen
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
            estimates = draw_estimates(scene, geo["estimates"], "/scene")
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
        self._gizmo.on_update(self.inputs.callback(self._on_gizmo))
        if session.mode == "av":
            self.av_view = AvView(
                self.client, points, geo["parts"], estimates, lambda: list(self._parts)
            )

    def _add_parts(self, geo: dict[str, Any]) -> None:
        for handle in self._parts:
            with contextlib.suppress(Exception):
                handle.remove()
        scene = self.client.scene
        self._parts = draw_parts(scene, geo["parts"], "/scene")
        targets = [h for h, part in zip(self._parts, geo["parts"], strict=True) if part["target"]]
        self._target = targets[0] if targets else None
        self._area = draw_grasp_area(scene, geo["grasp_area"], "/scene/grasp_area")
        self._parts.append(self._area)
        self._lit = False
        if self.av_view is not None:
            self.av_view.apply_parts()

    def _on_gizmo(self, event) -> None:
        phase = getattr(event, "phase", "update")
        self._dragging = phase != "end"
        handle = event.target
        if self._episode_over():
            return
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
            self.panel = Panel(
                gui,
                session,
                {
                    key: self.inputs.callback(lambda _, act=act: act())
                    for key, act in {
                        "start": self._start,
                        "stop": self._stop,
                        "accept": lambda: self._recording("accept"),
                        "discard": lambda: self._recording("discard"),
                        "new_scene": self._reset,
                    }.items()
                },
            )
        self.camera = CameraControls(self.client, session.state()["tcp"]["position"])
        self.policy_controls = PolicyControls(self)  # "Policy drives" / "Hand back"
        self.edit_controls = EditControls(self)  # "Fix the take": undo, re-record, trim
        with gui.add_folder("Keyboard teleop", expand_by_default=False):
            gui.add_markdown(keymap_markdown())
        self._commands = []
        for key, (_, _, desc) in KEYMAP.items():
            command = gui.add_command(f"{key}: move {desc}", hotkey=key)
            command.on_trigger(self.inputs.callback(lambda _, k=key: self._key(k)))
            self._commands.append(command)
        record = gui.add_command("R: start / stop recording", hotkey=RECORD_KEY)
        record.on_trigger(self.inputs.callback(lambda _: self._toggle()))
        self._commands.append(record)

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

    def _episode_over(self) -> bool:
        """The episode is over: say once per episode that inputs are ignored until a reset."""
        state = self.session.state()
        if not state["done"]:
            return False
        if self._noted_episode != state["episode"]:
            self._noted_episode = state["episode"]
            self.notify(
                "Episode over: keys are ignored",
                f"{state['feedback']['message']} (or Start recording to do it again)",
                "yellow",
            )
        return True

    def _key(self, key: str) -> None:
        if self._episode_over():
            return
        lo, hi = KEY_SCALE_RANGE
        scale = min(hi, max(lo, float(self.panel.key_scale.value)))
        self.guard(lambda: self.session.submit_action(key_action(key, scale), "keyboard"))

    def _toggle(self) -> None:
        """R: stop a recording, cancel a countdown, or start one."""
        if self.countdown.remaining is not None:
            self.countdown.cancel()
        elif self.session.recording == "recording":
            self._recording("stop")
        else:
            self._start()

    def _start(self) -> None:
        why = why_not_start(self.session.state(), self.countdown.remaining is not None)
        if why is not None:
            self.notify("Not now", why, "yellow")
            return
        self.guard(self.countdown.start)

    def _stop(self) -> None:
        if not self.countdown.cancel():
            self._recording("stop")

    def _on_countdown(self, remaining: int) -> None:
        with contextlib.suppress(Exception):
            self.panel.update(self.session.state(), remaining or None)

    def _countdown_done(self) -> None:
        self._recording("start")
        with contextlib.suppress(Exception):  # a refused start: the panel shows the state again
            self.panel.update(self.session.state(), None)

    def _recording(self, action: str) -> None:
        self.guard(self.session.recording_command, action)

    def _reset(self) -> None:
        self.guard(self.session.reset, None)

    # -- session events ------------------------------------------------------------------
    def _on_event(self, event: SessionEvent) -> None:
        kind, state = event.kind, event.state
        if kind == "closed":
            self.notify("Session closed", f"session {self.session.id} was closed", "red")
            self._session_closed = True
            with contextlib.suppress(Exception):
                self.panel.closed(self.session.id)
            return
        tcp = state["tcp"]
        self._tcp.position, self._tcp.wxyz = tcp["position"], tcp["wxyz"]
        if event.restarted:
            self._add_parts(self.session.scene_geometry())
        if not self._dragging and (kind != "step" or event.source != "mouse"):
            self._gizmo.position, self._gizmo.wxyz = tcp["position"], tcp["wxyz"]
        if self._lit != bool(state["success"]) and self._area is not None:
            self._lit = bool(state["success"])
            show_success(self._area, self._target, self._lit)  # the band and the part light up
        now = time.monotonic()
        if kind != "step" or now - self._last_panel > PANEL_PERIOD_S or state["done"]:
            self._last_panel = now
            self.panel.update(state, self.countdown.remaining)
            self.camera.follow(tcp["position"])
        elif not self._flush_pending:  # throttled: the last step of a burst still shows
            self._flush_pending = True
            timer = threading.Timer(PANEL_PERIOD_S, self._catch_up)
            timer.daemon = True
            timer.start()
        # a start shows in the panel; a stored, accepted or refused demo is worth a toast
        if kind in ("recording", "stored") and event.detail and not event.restarted:
            self.notify("Recording", event.detail, "blue")

    def _catch_up(self) -> None:
        """Show the session as it is now (after a throttled step, or once the tab is built)."""
        self._flush_pending = False
        if self._session_closed:
            return
        with contextlib.suppress(Exception):  # the tab may have gone meanwhile
            state = self.session.state()
            self._last_panel = time.monotonic()
            self.panel.update(state, self.countdown.remaining)
            self.camera.follow(state["tcp"]["position"])
            self._tcp.position, self._tcp.wxyz = state["tcp"]["position"], state["tcp"]["wxyz"]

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
        self.inputs.close()
        self.countdown.cancel()
        self._remove_listener()
        self.policy_controls.close()
        self.training.close()
