"""The viser operator page: binds each browser tab to a studio session.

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
What a tab shows: `server.viser.tab.ClientView`.
"""

from __future__ import annotations

import contextlib
import io
import logging
import threading
from collections.abc import Callable

import viser

from server.core import geometry
from server.core.errors import Conflict, StudioError
from server.core.preview import PolicyCache
from server.core.relay import RELAY_HEADER
from server.viser import gate as viser_gate
from server.viser.tab import ClientView

log = logging.getLogger("avstudio.viser")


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
        self._detach: dict[int, Callable[[], None]] = {}  # client id -> its studio.tabs detach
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
            # the signed-in operator (the login cookie, via the relay); else a name per tab
            operator = viser_gate.operator_named(self.server, client)
            try:
                session = self.studio.create_session(
                    mode="vr",
                    operator=operator or f"viser-{client.client_id}",
                    input_device="keyboard",
                )
            except StudioError as exc:
                client.add_notification("No session", str(exc), color="red")
                return
            with self._lock:
                self._owned[client.client_id] = session.id
        view = ClientView(self, client, session)
        with self._lock:
            self.views[client.client_id] = view
            self._detach[client.client_id] = self.studio.tabs.attach(session.id)
        if wanted and session.id != wanted:
            fell_back(client, wanted, session.id)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self.views.pop(client.client_id, None)
            owned = self._owned.pop(client.client_id, None)
            detach = self._detach.pop(client.client_id, None)
        if detach is not None:
            detach()  # a tab-owned session (close_with_tab) closes after the grace period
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
                target=view.guard, args=(view.replay, episode, geo, speed), daemon=True
            ).start()
        return f"{len(views)} viser tab(s)"

    def stop(self) -> None:
        for view in self.views_of(None):
            view.close()
        self.server.stop()
