"""Issue 13 item 2: viser only behind the token, WebSocket Origins checked.

Against a real `avstudio serve`: viser listens on 127.0.0.1 (its internal port) and the API
port relays it at ``/viser`` behind the viser cookie. Every way in without the token is tried
and must be refused with nothing created, driven or recorded; a real headless Chromium tab
with the cookie, from the studio's own origin, is the positive control.

"On loopback" means: no other machine can reach the internal port, but every local process,
of any user, can. So the internal port must refuse clients itself; it does, by the relay's
secret header (server/viser/gate.py), which only the studio process knows.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx
import pytest
import viser
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from server.viser.protocol import ViserProtocolClient
from tests.e2e.studio import free_port, start_studio, stop_studio
from tests.polling import scaled, wait_for
from tests.security.conftest import assert_healthy

CHROMIUM = Path("/usr/bin/chromium")
EVIL = "http://evil.example"
SUBPROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture(scope="module")
def victim(studio) -> dict:
    """A token holder's session, as an attacker would find its id."""
    return studio.post("/api/sessions", {"mode": "vr", "operator": "victim"})


@contextlib.contextmanager
def nothing_happens(studio, victim: dict) -> Iterator[None]:
    """No session made, the victim's not moved, nothing recorded or stored."""
    sessions = [s["id"] for s in studio.get("/api/sessions")]
    with studio.store() as store:
        episodes = store.count()
    yield
    assert [s["id"] for s in studio.get("/api/sessions")] == sessions
    state = studio.session(victim["id"])["state"]
    assert state["step"] == 0 and state["recording"] == "idle", state
    with studio.store() as store:
        assert store.count() == episodes
    assert_healthy(studio)


def _refused(studio, headers: dict[str, str]) -> int:
    """The HTTP status of a refused upgrade on the relay (fails if it was accepted)."""
    with pytest.raises(InvalidStatus) as refused:
        ViserProtocolClient(
            studio.api_port, search="?session=x", path="/viser", headers=headers
        ).close()
    return refused.value.response.status_code


def test_a_bare_websocket_to_the_internal_port_is_closed_before_it_is_bound(studio, victim):
    with nothing_happens(studio, victim):
        bare = ViserProtocolClient(studio.viser_port, search=f"?session={victim['id']}")
        try:
            wait_for(lambda: bare._closed, 30, 0.05, "the internal port to close the client")
            assert bare.ws.close_code == 4401
            kinds = {m["type"] for m in bare.messages}
            assert "ThemeConfigurationMessage" in kinds, kinds  # it reached viser itself...
            assert not kinds & {"RegisterCommandMessage", "GuiButtonMessage", "MeshMessage"}
        finally:
            bare.close()


def test_the_relay_refuses_no_cookie_a_wrong_cookie_and_a_foreign_origin(studio, victim):
    good = studio.viser_headers()
    name, value = good["Cookie"].split("=", 1)
    with nothing_happens(studio, victim):
        assert _refused(studio, {"Origin": studio.base_url}) == 401
        assert (
            _refused(studio, {"Origin": studio.base_url, "Cookie": f"{name}=0{value[1:]}"}) == 401
        )
        assert (
            _refused(studio, {"Origin": studio.base_url, "Cookie": f"{name}={studio.token}"}) == 401
        )
        assert _refused(studio, {**good, "Origin": EVIL}) == 403
        assert _refused(studio, {**good, "Origin": "null"}) == 403
        other_port = f"http://127.0.0.1:{studio.api_port + 1}"  # same site, another origin
        assert _refused(studio, {**good, "Origin": other_port}) == 403


def test_viser_http_and_session_reads_need_the_token(studio, victim):
    bare = httpx.Client(base_url=studio.base_url, timeout=30)
    sid = victim["id"]
    with nothing_happens(studio, victim):
        page = bare.get(f"/viser/?session={sid}")
        assert page.status_code == 401 and "Viser</title>" not in page.text
        assert bare.get("/viser/", cookies={"x": "y"}).status_code == 401
        for path in (
            "/api/sessions",
            f"/api/sessions/{sid}",
            f"/api/sessions/{sid}/scene",
            f"/api/sessions/{sid}/cloud",
            f"/api/sessions/{sid}/autopilot",
        ):
            res = bare.get(path)
            assert res.status_code == 401, (path, res.status_code)
            assert "token" in res.json()["detail"]
            wrong = bare.get(path, headers={"Authorization": "Bearer nope"})
            assert wrong.status_code == 403, (path, wrong.status_code)
        assert sid not in bare.get("/api/health").text
        assert bare.post("/api/login").status_code == 401
        wrong = bare.post("/api/login", headers={"Authorization": "Bearer nope"})
        assert wrong.status_code == 403 and "set-cookie" not in wrong.headers
    bare.close()


def test_the_viser_cookie_is_httponly_strict_and_not_the_token(studio):
    res = studio.client.post("/api/login")
    assert res.status_code == 204
    cookie = res.headers["set-cookie"]
    lowered = cookie.lower()
    assert "httponly" in lowered and "samesite=strict" in lowered and "path=/viser" in lowered
    assert studio.token not in cookie
    # it opens viser, not the API
    (value,) = res.cookies.values()
    forged = httpx.post(
        f"{studio.base_url}/api/sessions",
        json={"mode": "vr", "operator": "x"},
        headers={"Authorization": f"Bearer {value}"},
    )
    assert forged.status_code == 403


def test_the_session_cap_cannot_be_filled_without_the_token(studio, victim):
    with nothing_happens(studio, victim):
        tabs = [ViserProtocolClient(studio.viser_port) for _ in range(40)]
        try:
            for tab in tabs:
                wait_for(lambda t=tab: t._closed, 60, 0.05, "each bare tab to be closed")
            assert all(t.ws.close_code == 4401 for t in tabs)
        finally:
            for tab in tabs:
                tab.close()
        for _ in range(40):
            assert _refused(studio, {"Origin": studio.base_url}) == 401
    made = studio.post("/api/sessions", {"mode": "vr", "operator": "owner"})  # room for owners
    studio.call("DELETE", f"/api/sessions/{made['id']}", expect=204)


def test_the_xr_socket_refuses_a_foreign_origin_even_with_the_token(studio, victim):
    host = studio.base_url.removeprefix("http://")
    url = f"ws://{host}/api/sessions/{victim['id']}/xr?token={studio.token}"
    with nothing_happens(studio, victim), connect(url, additional_headers={"Origin": EVIL}) as ws:
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=30)
        assert ws.close_code == 4403, (ws.close_code, ws.close_reason)
        assert "Origin" in ws.close_reason
    with connect(url, additional_headers={"Origin": studio.base_url}) as ws:
        ws.ping().wait(30)  # the studio's own page: let in
        assert ws.close_code is None


def _listening(port: int) -> set[str]:
    """The local addresses a TCP port listens on (from /proc/net/tcp and tcp6)."""
    found = set()
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        with contextlib.suppress(OSError), open(table) as rows:
            for row in list(rows)[1:]:
                local, state = row.split()[1], row.split()[3]
                addr, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:
                    raw = bytes.fromhex(addr)
                    if width == 8:
                        found.add(socket.inet_ntop(socket.AF_INET, raw[::-1]))
                    else:
                        words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
                        found.add(socket.inet_ntop(socket.AF_INET6, words))
    return found


def test_host_0000_exposes_the_api_port_and_keeps_viser_on_loopback(tmp_path):
    lan = start_studio(tmp_path, token="lan-token", host="0.0.0.0")
    try:
        assert _listening(lan.api_port) == {"0.0.0.0"}
        assert _listening(lan.viser_port) == {"127.0.0.1"}
        health = lan.get("/api/health")
        assert health["viser_url"].endswith(f":{lan.api_port}/viser/")
    finally:
        stop_studio(lan)


class _EvilPage(BaseHTTPRequestHandler):
    """A page of another origin that tries the studio's viser socket with the browser's cookie."""

    target = ""

    def do_GET(self) -> None:
        body = f"""<!doctype html><title>evil</title><script>
          const ws = new WebSocket("{self.target}", "{SUBPROTOCOL}");
          ws.onopen = () => {{ document.title = "opened"; }};
          ws.onclose = (e) => {{ if (document.title !== "opened") document.title = "refused"; }};
        </script>""".encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args) -> None:
        pass


@pytest.mark.e2e
@pytest.mark.skipif(not CHROMIUM.exists(), reason=f"{CHROMIUM} is missing")
def test_chromium_tab_with_the_cookie_binds_and_a_foreign_page_cannot(studio, victim):
    from playwright.sync_api import expect, sync_playwright

    from tests.e2e.conftest import CHROMIUM_ARGS

    own = studio.post("/api/sessions", {"mode": "vr", "operator": "owner"})
    _EvilPage.target = f"ws://127.0.0.1:{studio.api_port}/viser"
    evil = ThreadingHTTPServer(("127.0.0.1", free_port()), _EvilPage)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
            )
            context = browser.new_context()
            timeout_ms = int(scaled(60) * 1000)  # AVSTUDIO_TEST_TIMEOUT_SCALE
            context.set_default_timeout(timeout_ms)
            expect.set_options(timeout=timeout_ms)  # expect()'s own default is 5 s
            page = context.new_page()
            # the sign-in page trades #token= for the cookie, then viser loads and binds
            page.goto(f"{studio.base_url}/viser/?session={own['id']}#token={studio.token}")
            expect(page.get_by_role("button", name="Start recording")).to_be_visible()
            page.keyboard.press("U")  # one step up (docs/api.md keymap)
            studio.wait_for(
                "the tab to drive its session",
                lambda: studio.session(own["id"])["state"]["step"] == 1,
            )
            assert len(studio.get("/api/sessions")) == 2  # bound: the tab made no session
            # a page on another port of the same host: the browser sends the Strict cookie
            # (same site), the Origin check refuses it
            with nothing_happens(studio, victim):
                attacker = context.new_page()
                attacker.goto(f"http://127.0.0.1:{evil.server_port}/")
                expect(attacker).to_have_title("refused")
            browser.close()
    finally:
        evil.shutdown()
        studio.call("DELETE", f"/api/sessions/{own['id']}", expect=204)


@pytest.mark.parametrize(
    "path",
    ["/viser/a%20b", "/viser/%2e%2e/%2e%2e/etc/passwd", "/viser/..%5c..%5cetc", "/viser/%00"],
)
def test_odd_paths_under_viser_are_404_never_a_file_or_a_500(studio, path):
    cookies = studio.viser_cookie()
    res = httpx.get(f"{studio.base_url}{path}", cookies=cookies, timeout=30)
    assert res.status_code == 404, (path, res.status_code, res.text[:200])
    assert "root:" not in res.text
    assert_healthy(studio)
