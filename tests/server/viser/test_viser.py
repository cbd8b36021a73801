"""viser operator tabs through a protocol-level client: binding, scene, hotkeys, buttons.

The tabs speak to viser as a browser does: through the studio's relay on the API port
(``/viser``, a real uvicorn here) with the viser cookie and the studio's own Origin; the relay's
refusals and the loopback port's own check are tested at the end.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import httpx
import pytest
import uvicorn
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from server.viser.app import ViserFrontend
from server.viser.protocol import ViserProtocolClient
from server.web.app import create_app
from server.web.auth import viser_cookie_name, viser_cookie_value
from tests.e2e.studio import free_port
from tests.load import cpu_hogs
from tests.polling import scaled, wait_for


@dataclass
class Served:
    """A studio's app under a real uvicorn with its viser frontend on loopback."""

    port: int
    front: ViserFrontend
    cookie: str  # the Cookie header a signed-in browser sends

    @property
    def origin(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def tab(self, search: str = "", **headers: str) -> ViserProtocolClient:
        """A tab through the relay, signed in, from the studio's own page (or ``headers``)."""
        sent = {"Cookie": self.cookie, "Origin": self.origin, **headers}
        return ViserProtocolClient(
            self.port, search=search, path="/viser", headers=sent, timeout=scaled(30)
        )


@pytest.fixture
def frontend(studio) -> Iterator[Served]:
    port = free_port()
    studio.config.api_port = port
    front = ViserFrontend(studio, host="127.0.0.1", port=0)
    server = uvicorn.Server(
        uvicorn.Config(create_app(studio), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, 30.0, 0.05, "uvicorn to start")
    cookie = f"{viser_cookie_name(port)}={viser_cookie_value(studio.token)}"
    yield Served(port, front, cookie)
    server.should_exit = True
    thread.join(timeout=scaled(10))
    studio.viser = None
    front.stop()


def _wait(predicate, timeout=30.0):
    wait_for(predicate, timeout, 0.02)


def test_tab_binds_to_its_session_and_hotkeys_step_the_env(studio, frontend):
    session = studio.create_session(mode="vr", operator="ann", input_device="keyboard")
    client = frontend.tab(search=f"?session={session.id}")
    try:
        part = client.wait_for(
            lambda x: x["type"] == "MeshMessage" and x["name"].startswith("/scene/parts/")
        )
        assert part["props"]["vertices"].size > 0
        client.wait_for(lambda x: x["type"] == "TransformControlsMessage")
        client.wait_for(lambda x: x["name"] == "/scene/grasp_area" if "name" in x else False)
        z0 = session.state()["tcp"]["position"][2]
        mark = client.mark()
        client.press("O")  # down
        _wait(lambda: session.state()["step"] == 1)
        assert session.state()["tcp"]["position"][2] == pytest.approx(z0 - 0.01, abs=1e-6)
        # the TCP frame moved in this tab's scene
        moved = client.wait_for(
            lambda x: x["type"] == "SetPositionMessage" and x["name"] == "/scene/tcp", start=mark
        )
        assert moved["position"][2] == pytest.approx(z0 - 0.01, abs=1e-5)
        assert len(studio.sessions) == 1  # the tab did not make a session of its own
    finally:
        client.close()


def test_buttons_record_a_keyboard_demo_into_the_store(studio, frontend):
    session = studio.create_session(mode="vr", operator="ann")
    client = frontend.tab(search=f"?session={session.id}")
    try:
        client.click("Start recording")
        _wait(lambda: session.recording == "recording")
        for key in ("I", "I", "N"):
            client.press(key)
        _wait(lambda: session.state()["recorded_steps"] == 3)
        client.press("R")  # stop
        _wait(lambda: session.recording == "review")
        episode_id = session.state()["last_episode_id"]
        client.click("Accept")
        _wait(lambda: studio.store.info(episode_id).status == "accepted")
        record = studio.store.info(episode_id)
        assert record.n_steps == 3 and record.input_device == "keyboard"
        client.wait_for(lambda x: x["type"] == "NotificationShowMessage")
    finally:
        client.close()


def test_tab_without_a_session_gets_its_own_vr_session(studio, frontend):
    client = frontend.tab(search="")
    try:
        _wait(lambda: len(studio.sessions) == 1)
        (session,) = studio.sessions.values()
        assert session.mode == "vr" and session.operator.startswith("viser-")
        client.wait_for(lambda x: x["type"] == "RegisterCommandMessage")
        # the tab opens framed on the bin (about half a metre away), not viser's 5 m default
        eye = client.wait_for(lambda x: x["type"] == "SetCameraPositionMessage")["position"]
        target = client.wait_for(lambda x: x["type"] == "SetCameraLookAtMessage")["look_at"]
        assert 0.3 < math.dist(eye, target) < 1.0
        assert max(abs(v) for v in target) < 0.1
    finally:
        client.close()
    _wait(lambda: len(studio.sessions) == 0)  # closed with its tab


def _banner(client: ViserProtocolClient) -> str:
    """The text of the markdown placed above the panel (negative order), if any."""
    top = client.wait_for(lambda x: x["type"] == "GuiMarkdownMessage" and x["props"]["order"] < 0)
    update = client.wait_for(lambda x: x["type"] == "GuiUpdateMessage" and x["uuid"] == top["uuid"])
    return update["updates"]["_markdown"]


def test_tab_for_a_session_that_is_gone_says_so_loudly(studio, frontend):
    closed = studio.create_session(mode="vr", operator="ann")
    studio.close_session(closed.id)
    client = frontend.tab(search=f"?session={closed.id}")
    try:
        _wait(lambda: len(studio.sessions) == 1)
        (got,) = studio.sessions.values()
        assert got.id != closed.id
        banner = _banner(client)
        assert "NOT THE SESSION YOU OPENED" in banner
        assert closed.id in banner and got.id in banner and "not open" in banner
        note = client.wait_for(lambda x: x["type"] == "NotificationShowMessage")["props"]
        assert note["color"] == "red" and note["auto_close_seconds"] is None  # stays
        assert closed.id in note["title"] and got.id in note["body"]
    finally:
        client.close()
    _wait(lambda: len(studio.sessions) == 0)  # the fallback session goes with its tab


def test_tabs_bind_to_their_sessions_on_a_busy_machine(studio, frontend):
    """Two CPU-bound neighbours on the 2 cores: every tab still gets the session it names."""
    sessions = [studio.create_session(mode="vr", operator=f"op{i}") for i in range(4)]
    with cpu_hogs():
        tabs = [frontend.tab(search=f"?session={s.id}") for s in sessions]
        try:
            for tab in tabs:
                tab.wait_for(lambda x: x["type"] == "RegisterCommandMessage")
            _wait(lambda: len(frontend.front.views) == len(tabs))
            bound = sorted(v.session.id for v in frontend.front.views.values())
            assert bound == sorted(s.id for s in sessions)
            assert len(studio.sessions) == len(sessions)  # no tab made a session of its own
            for tab in tabs:
                kinds = {m["type"] for m in tab.messages}
                assert "NotificationShowMessage" not in kinds  # no fallback, no warning
        finally:
            for tab in tabs:
                tab.close()


def test_the_page_puts_the_session_in_its_path(studio, frontend):
    """``/viser/?session=ID`` redirects to ``/viser/s/ID/``, whose WebSocket URL keeps it."""
    session = studio.create_session(mode="vr", operator="ann")
    base = f"http://127.0.0.1:{frontend.port}"
    cookies = {frontend.cookie.split("=", 1)[0]: frontend.cookie.split("=", 1)[1]}
    with httpx.Client(base_url=base, cookies=cookies) as http:
        stale = http.get(f"/viser/?session={session.id}&websocket=ws://old/viser&darkMode")
        assert stale.status_code == 307
        assert stale.headers["location"] == f"/viser/s/{session.id}/?session={session.id}&darkMode="
        page = http.get(f"/viser/s/{session.id}/?session={session.id}")
        assert page.status_code == 200 and "<title>Viser</title>" in page.text
        own = f"ws://127.0.0.1:{frontend.port}/viser/s/{session.id}"
        assert http.get(f"/viser/s/{session.id}/?websocket={own}").status_code == 200
        other = http.get(f"/viser/s/{session.id}/?session=other")  # the query wins
        assert other.headers["location"] == "/viser/s/other/?session=other"
        bad = http.get("/viser/?session=../../etc")
        assert bad.status_code == 400 and "not a session id" in bad.json()["detail"]
    assert _refused_status(frontend, {"Cookie": frontend.cookie, "Origin": frontend.origin},
                           path="/viser/s/a%20b") == 400  # fmt: skip


def test_av_tab_shows_the_cloud_and_estimates(studio, frontend):
    import numpy as np

    env = studio.make_env()
    env.reset(seed=2)
    snap = env.snapshot()
    snap.arrays["points"] = np.random.default_rng(0).uniform(-0.1, 0.1, (500, 3)).astype("f4")
    snap.meta["estimates"] = [
        {
            "class": "shifting_rod",
            "confidence": 0.87,
            "position": [0, 0, 0.02],
            "wxyz": [1, 0, 0, 0],
        }
    ]
    scene_id = studio.store.put_scene(snap.to_bytes(), {"source": "test"})
    session = studio.create_session(mode="av", operator="bo", scene_id=scene_id)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        cloud = client.wait_for(lambda x: x["type"] == "PointCloudMessage")
        points = cloud["props"]["points"]
        assert points.dtype == np.float32 and points.size == 1500
        label = client.wait_for(lambda x: x["type"] == "LabelMessage")
        assert "0.87" in label["props"]["text"]
    finally:
        client.close()


def test_gizmo_drag_servos_the_tcp(studio, frontend):
    from viser import _messages as m

    session = studio.create_session(mode="vr", operator="ann")
    client = frontend.tab(search=f"?session={session.id}")
    try:
        gizmo = client.wait_for(lambda x: x["type"] == "TransformControlsMessage")
        tcp = session.state()["tcp"]
        goal = (tcp["position"][0], tcp["position"][1] + 0.025, tcp["position"][2])
        client.send(
            m.TransformControlsUpdateMessage(
                name="/scene/target",
                wxyz=tuple(tcp["wxyz"]),
                position=goal,
                owner=gizmo.get("owner", ""),
            )
        )
        _wait(lambda: session.state()["step"] == 3)  # 25 mm at 10 mm a step
        assert session.state()["tcp"]["position"][1] == pytest.approx(goal[1], abs=1e-4)
        _wait(lambda: not session.has_target)  # reached: the loop drops the target...
        assert session.state()["step"] == 3  # ...without another step
    finally:
        client.close()


# -- the relay and the loopback port: who is let in ---------------------------------------------
def _refused_status(frontend: Served, headers: dict[str, str], path: str = "/viser") -> int:
    with pytest.raises(InvalidStatus) as refused:
        ViserProtocolClient(frontend.port, path=path, headers=headers)
    return refused.value.response.status_code


def test_relay_refuses_a_tab_without_the_cookie_or_from_another_origin(studio, frontend):
    victim = studio.create_session(mode="vr", operator="ann")
    origin = {"Origin": frontend.origin}
    assert _refused_status(frontend, origin) == 401
    assert _refused_status(frontend, {**origin, "Cookie": f"{frontend.cookie[:-4]}beef"}) == 401
    evil = {"Cookie": frontend.cookie, "Origin": "http://evil.example"}
    assert _refused_status(frontend, evil) == 403
    other_port = {"Cookie": frontend.cookie, "Origin": f"http://127.0.0.1:{frontend.port + 1}"}
    assert _refused_status(frontend, other_port) == 403  # same site, other origin: refused too
    assert list(studio.sessions) == [victim.id]  # no tab was made, none bound
    assert victim.state()["step"] == 0
    assert frontend.front.views == {}


def test_relay_passes_the_subprotocol_and_the_close_code(frontend):
    # no viser-v{version} subprotocol: viser closes with 1002, and the page must see that code
    ws = connect(
        f"ws://127.0.0.1:{frontend.port}/viser",
        additional_headers={"Cookie": frontend.cookie, "Origin": frontend.origin},
    )
    assert ws.subprotocol is None
    with pytest.raises(ConnectionClosed):
        ws.recv(timeout=scaled(10))
    assert ws.close_code == 1002
    assert "Version mismatch" in (ws.close_reason or "")
    tab = frontend.tab()
    try:
        assert tab.ws.subprotocol.startswith("viser-v")
        assert tab.wait_for(lambda x: x["type"] == "RegisterCommandMessage")
    finally:
        tab.close()


def test_the_loopback_port_closes_clients_that_bypass_the_relay(studio, frontend):
    victim = studio.create_session(mode="vr", operator="ann")
    bare = ViserProtocolClient(frontend.front.port, search=f"?session={victim.id}")
    try:
        _wait(lambda: bare._closed, timeout=20)
        assert bare.ws.close_code == 4401
        kinds = {m["type"] for m in bare.messages}
        assert "ThemeConfigurationMessage" in kinds  # it did reach viser...
        assert not kinds & {"RegisterCommandMessage", "GuiButtonMessage", "MeshMessage"}
    finally:
        bare.close()
    assert list(studio.sessions) == [victim.id]  # ...and got no session, no GUI, no binding
    assert frontend.front.views == {}


def test_viser_page_needs_the_cookie(studio, frontend):
    base = f"http://127.0.0.1:{frontend.port}"
    bare = httpx.get(f"{base}/viser/?session=abc")
    assert bare.status_code == 401
    assert "viser needs the studio token" in bare.text  # webui/viser-signin.html
    assert httpx.get(f"{base}/viser", follow_redirects=False).headers["location"] == "/viser/"
    login = httpx.post(f"{base}/api/login", headers={"Authorization": f"Bearer {studio.token}"})
    assert login.status_code == 204
    set_cookie = login.headers["set-cookie"].lower()
    for part in ("httponly", "samesite=strict", "path=/viser"):
        assert part in set_cookie
    assert studio.token not in login.headers["set-cookie"]  # the cookie is not the API token
    page = httpx.get(f"{base}/viser/", cookies=login.cookies)
    assert page.status_code == 200
    assert "<title>Viser</title>" in page.text
    assert page.headers["cross-origin-opener-policy"] == "same-origin"  # its own tab group
    assert httpx.post(f"{base}/api/login").status_code == 401
    wrong = httpx.post(f"{base}/api/login", headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 403 and "set-cookie" not in wrong.headers
