"""The viser operator page: one scene and GUI per browser tab, bound to a studio session.

viser listens on 127.0.0.1 only; browsers reach it through the API port at ``/viser/`` behind
the token cookie (`server.web.viser_proxy`), and a client that did not come through that relay is
closed at connect (`server.viser.gate`). A tab opened at ``/viser/?session=ID`` is bound to
that session; a tab without one gets a new VR session of its own (closed when the tab goes).
viser's WebSocket URL drops the query string, so the relay redirects ``?session=ID`` to the
path ``/viser/s/ID/``, which the page's WebSocket URL keeps, and names the session to viser in
a header (`server.viser.gate.session_asked`): binding asks nothing of the page and has no
timeout, so a busy machine cannot put a tab in the wrong session. A tab whose session is gone
gets a new VR session of its own and says so in a red banner on top of its panel and a
notification that stays until closed, both naming the session it asked for and the one it got.

Per tab (``client.scene``/``client.gui``, so tabs never see each other's nodes): the bin and
parts as meshes (target in orange), the target's grasp area (green), the gripper at the TCP, a
transform gizmo for the TCP target (servoed by the session within the action limits), and in
AV mode the snapshot's point cloud (float32) and pose estimates as frames with confidence
labels. The GUI panel shows mode, recording state, step, reward, collision and success, with
the recording buttons, and registers the keymap of docs/api.md as hotkeys. Everything live
sits under ``/scene``; a demo replay hides it and plays under ``/replay``.
"""

from __future__ import annotations

import contextlib
import io
import logging
import threading
import time
from typing import Any

import numpy as np
import viser

from server.core import geometry
from server.core.errors import Conflict, StudioError
from server.core.preview import PolicyCache
from server.core.relay import RELAY_HEADER
from server.core.teleop import KEYMAP, RECORD_KEY, TeleopError
from server.viser import gate as viser_gate
from server.viser.takeover import add_viser_controls
from server.viser.training import TrainingPanel

log = logging.getLogger("avstudio.viser")
TARGET_COLOUR, PART_COLOUR, BIN_COLOUR = (240, 140, 40), (185, 188, 196), (41, 82, 158)
GRIPPER_COLOUR, AREA_COLOUR, CLOUD_COLOUR = (220, 110, 30), (60, 210, 90), (90, 200, 140)


def keymap_markdown() -> str:
    rows = [f"| `{k}` | {desc} |" for k, (_, _, desc) in KEYMAP.items()]
    return "\n".join(
        ["| key | motion |", "|---|---|", *rows, f"| `{RECORD_KEY}` | start / stop recording |"]
    )


class ClientView:
    """One browser tab: its scene, GUI and hotkeys, following one session."""

    def __init__(self, frontend: ViserFrontend, client: viser.ClientHandle, session) -> None:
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
        with session._lock:
            geo = geometry.scene_geometry(session.env, session.scene_snapshot)
            points = geometry.cloud_points(session.scene_snapshot)
            gripper_mesh = geometry.gripper_mesh(session.env.config.scene.gripper)
        with self.client.atomic():
            self._root = scene.add_frame("/scene", show_axes=False)
            for i, box in enumerate(geo["bin"]["boxes"]):
                scene.add_box(
                    f"/scene/bin/slab{i}",
                    color=BIN_COLOUR,
                    dimensions=tuple(box["size"]),
                    position=tuple(box["position"]),
                    opacity=0.85 if i else None,
                )
            self._add_parts(geo)
            if points is not None:
                scene.add_point_cloud(
                    "/scene/cloud",
                    points,
                    colors=CLOUD_COLOUR,
                    point_size=0.002,
                    precision="float32",
                )
            for i, est in enumerate(geo["estimates"]):
                scene.add_frame(
                    f"/scene/estimates/{i}",
                    axes_length=0.04,
                    axes_radius=0.002,
                    position=tuple(est["position"]),
                    wxyz=tuple(est["wxyz"]),
                )
                scene.add_label(
                    f"/scene/estimates/{i}/label",
                    f"{est['class']} {est['confidence']:.2f}",
                    position=(0.0, 0.0, 0.03),
                )
            tcp = geo["tcp"]
            self._tcp = scene.add_frame(
                "/scene/tcp",
                axes_length=0.03,
                axes_radius=0.0015,
                position=tuple(tcp["position"]),
                wxyz=tuple(tcp["wxyz"]),
            )
            scene.add_mesh_simple(
                "/scene/tcp/gripper",
                np.asarray(gripper_mesh.vertices, dtype=np.float32),
                np.asarray(gripper_mesh.faces, dtype=np.uint32),
                color=GRIPPER_COLOUR,
                opacity=0.9,
            )
            self._gizmo = scene.add_transform_controls(
                "/scene/target",
                scale=0.12,
                position=tuple(tcp["position"]),
                wxyz=tuple(tcp["wxyz"]),
            )
        self._gizmo.on_update(self._on_gizmo)

    def _add_parts(self, geo: dict[str, Any]) -> None:
        scene = self.client.scene
        for handle in self._parts:
            with contextlib.suppress(Exception):
                handle.remove()
        self._parts = []
        for part in geo["parts"]:
            mesh = part["mesh"]
            self._parts.append(
                scene.add_mesh_simple(
                    f"/scene/parts/{part['slot']}",
                    np.asarray(mesh["vertices"], dtype=np.float32).reshape(-1, 3),
                    np.asarray(mesh["faces"], dtype=np.uint32).reshape(-1, 3),
                    color=TARGET_COLOUR if part["target"] else PART_COLOUR,
                    position=tuple(part["position"]),
                    wxyz=tuple(part["wxyz"]),
                )
            )
        area = geo["grasp_area"]
        self._parts.append(
            scene.add_box(
                "/scene/grasp_area",
                color=AREA_COLOUR,
                dimensions=(0.012, 2 * area["half_length"] + 0.012, 0.012),
                position=tuple(area["position"]),
                wxyz=tuple(area["wxyz"]),
                opacity=0.45,
            )
        )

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
            self._start = gui.add_button("Start recording", color="red")
            self._stop = gui.add_button("Stop recording")
            self._accept = gui.add_button("Accept", color="green")
            self._discard = gui.add_button("Discard")
            self._new = gui.add_button("New scene")
        add_viser_controls(self)  # "Policy drives" / "Hand back" (server.core.takeover)
        with gui.add_folder("Keyboard teleop", expand_by_default=False):
            gui.add_markdown(keymap_markdown())
        self._start.on_click(lambda _: self._recording("start"))
        self._stop.on_click(lambda _: self._recording("stop"))
        self._accept.on_click(lambda _: self._recording("accept"))
        self._discard.on_click(lambda _: self._recording("discard"))
        self._new.on_click(lambda _: self._reset())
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

    def _guard(self, fn, *args) -> None:
        try:
            fn(*args)
        except StudioError as exc:
            self.notify("Not now", str(exc), "yellow")
        except Exception as exc:  # a GUI callback must never take the tab down
            log.exception("viser action failed")
            self.notify("Error", str(exc), "red")

    def _key(self, key: str) -> None:
        self._guard(self.session.submit_key, key, "keyboard")

    def _toggle(self) -> None:
        self._guard(self.session.toggle_recording, None)

    def _recording(self, action: str) -> None:
        self._guard(self.session.recording_command, action)

    def _reset(self) -> None:
        self._guard(self.session.reset, None)

    # -- session events ------------------------------------------------------------------
    def _on_event(self, event: dict[str, Any]) -> None:
        kind, state = event["kind"], event["state"]
        if kind == "closed":
            self.notify("Session closed", f"session {self.session.id} was closed", "red")
            return
        tcp = state["tcp"]
        self._tcp.position, self._tcp.wxyz = tcp["position"], tcp["wxyz"]
        if kind == "reset" or (kind == "recording" and event.get("detail") == "recording started"):
            with self.session._lock:
                geo = geometry.scene_geometry(self.session.env, self.session.scene_snapshot)
            self._add_parts(geo)
        if not self._dragging and (kind != "step" or event.get("source") != "mouse"):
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
        if kind in ("recording", "stored") and event.get("detail"):
            self.notify("Recording", event["detail"], "blue")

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
                for part in geo["parts"]:
                    mesh = part["mesh"]
                    handles.append(
                        scene.add_mesh_simple(
                            f"/replay/parts/{part['slot']}",
                            np.asarray(mesh["vertices"], dtype=np.float32).reshape(-1, 3),
                            np.asarray(mesh["faces"], dtype=np.uint32).reshape(-1, 3),
                            color=TARGET_COLOUR if part["target"] else PART_COLOUR,
                            position=tuple(part["position"]),
                            wxyz=tuple(part["wxyz"]),
                        )
                    )
                for i, box in enumerate(geo["bin"]["boxes"]):
                    handles.append(
                        scene.add_box(
                            f"/replay/bin/{i}",
                            color=BIN_COLOUR,
                            dimensions=tuple(box["size"]),
                            position=tuple(box["position"]),
                        )
                    )
            grip = geometry.gripper_mesh(self.session.env.config.scene.gripper)
            frame = scene.add_frame("/replay/tcp", axes_length=0.03, axes_radius=0.0015)
            handles.append(frame)
            handles.append(
                scene.add_mesh_simple(
                    "/replay/tcp/gripper",
                    np.asarray(grip.vertices, dtype=np.float32),
                    np.asarray(grip.faces, dtype=np.uint32),
                    color=(120, 160, 255),
                )
            )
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
        getattr(self, "_remove_autopilot_listener", lambda: None)()
        self.training.close()


def fell_back(client: viser.ClientHandle, wanted: str, got: str) -> None:
    """The loud part of a fallback: a red banner above the panel and a notification that stays,
    both naming the session asked for, why it was not given, and the session the tab is on."""
    why = f"session `{wanted}` is not open in this studio (closed, or never made)"
    client.gui.add_markdown(
        f"### ⚠ NOT THE SESSION YOU OPENED\n{why}. This tab is on a **new VR session "
        f"`{got}`** with a random scene: what you record here goes there. Open the session "
        "again from the studio page.",
        order=-1.0,  # above the AV Studio folder
    )
    with contextlib.suppress(Exception):
        client.add_notification(
            f"Not session {wanted}", f"{why}; this tab is on new VR session {got}", color="red"
        )
    log.warning(
        "viser tab %s asked for %s (not open): on new session %s", client.client_id, wanted, got
    )


INITIAL_CAMERA_POSITION = (0.32, -0.5, 0.5)  # m, in front of and above the bin
INITIAL_CAMERA_LOOK_AT = (0.0, 0.0, 0.03)  # the bin's centre, just above its floor


class ViserFrontend:
    """The viser server of a studio; binds tabs to sessions (see the module docstring)."""

    def __init__(self, studio, host: str = "127.0.0.1", port: int = 8080) -> None:
        self.studio = studio
        with contextlib.redirect_stdout(io.StringIO()):  # its banner names the internal port
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.relay_secret = viser_gate.new_relay_secret()
        viser_gate.disable_share_tunnel(self.server)
        self.server.gui.configure_theme(titlebar_content=None)
        # viser's default camera stands 5 m off: frame the bin (world = bin frame, z up, metres)
        self.server.initial_camera.position = INITIAL_CAMERA_POSITION
        self.server.initial_camera.look_at = INITIAL_CAMERA_LOOK_AT
        self.port = self.server.get_port()
        self.views: dict[int, ClientView] = {}
        self.policy_cache = PolicyCache(studio.policies)  # shared by the tabs' previews
        self._owned: dict[int, str] = {}  # client id -> session made for that tab
        self._lock = threading.Lock()
        studio.viser, studio.viser_port = self, self.port
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    @property
    def relay_headers(self) -> dict[str, str]:
        """What a client sends to be let in (the relay does; tests speaking to viser too)."""
        return {RELAY_HEADER: self.relay_secret}

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if not viser_gate.from_relay(self.server, client, self.relay_secret):
            viser_gate.refuse(self.server, client)
            return
        wanted = viser_gate.session_asked(self.server, client)
        session = self.studio.sessions.get(wanted) if wanted else None
        if session is None:
            try:
                session = self.studio.create_session(
                    mode="vr", operator=f"viser-{client.client_id}", input_device="keyboard"
                )
            except StudioError as exc:
                client.add_notification("No session", str(exc), color="red")
                return
            with self._lock:
                self._owned[client.client_id] = session.id
        view = ClientView(self, client, session)
        with self._lock:
            self.views[client.client_id] = view
        if wanted and session.id != wanted:
            fell_back(client, wanted, session.id)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self.views.pop(client.client_id, None)
            owned = self._owned.pop(client.client_id, None)
        if view is not None:
            view.close()
        if owned is not None and owned in self.studio.sessions:
            with contextlib.suppress(StudioError):
                self.studio.close_session(owned)

    def views_of(self, session_id: str | None) -> list[ClientView]:
        with self._lock:
            views = list(self.views.values())
        return [v for v in views if session_id is None or v.session.id == session_id]

    def session_closed(self, session) -> None:
        """A session ends: its tabs keep their last picture and say so (via its listener)."""

    def replay(self, episode, snapshot, session_id: str | None, speed: float = 1.0) -> str:
        views = self.views_of(session_id)
        if not views:
            where = f"session {session_id}" if session_id else "the studio"
            raise Conflict(f"no viser tab is open on {where}: open the viser page first")
        geo = None
        if snapshot is not None:
            env = self.studio.make_env(snapshot)
            try:
                env.reset(options={"snapshot": snapshot})
                geo = geometry.scene_geometry(env, snapshot)
            finally:
                env.close()
        for view in views:
            threading.Thread(
                target=view._guard, args=(view.replay, episode, geo, speed), daemon=True
            ).start()
        return f"{len(views)} viser tab(s)"

    def stop(self) -> None:
        for view in self.views_of(None):
            view.close()
        self.server.stop()
