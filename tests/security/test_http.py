"""HTTP and XR-socket attacks on a real `avstudio serve` (issue 13, items 5-8 and 10; 17 #4).

Each attack is refused with a 4xx (or an XR ``error`` message) and a one-line reason, the
studio stays healthy and nothing is stored. Bodies are refused before they are read when the
token is missing; the session cap holds under 100 parallel creates; no target makes a NaN;
the former 500s are 422s; a fresh data dir is the owner's alone; the token is printed once.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import stat
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
import websockets

from tests.e2e.studio import REPO, free_port, stop_studio
from tests.e2e.studio import Studio as RunningStudio
from tests.polling import wait_for
from tests.raw_http import read_response
from tests.security.conftest import assert_healthy

BODY_190_MB = 190 * 2**20


@pytest.fixture(scope="module")
def anonymous(studio):
    """A client of the same studio without the token."""
    with httpx.Client(base_url=studio.base_url, timeout=30.0) as client:
        yield client


def _stored(studio) -> tuple:
    """What an attack must not change: demos, open faults, scenes, sessions."""
    health = studio.get("/api/health")
    return (health["counts"], health["sessions"], len(studio.get("/api/scenes")))


@contextlib.contextmanager
def nothing_stored(studio):
    before = _stored(studio)
    yield
    assert_healthy(studio)
    assert _stored(studio) == before, "a refused attack changed the store or the sessions"


def _one_line(res: httpx.Response, studio) -> str:
    detail = res.json()["detail"]
    assert isinstance(detail, str) and detail and "\n" not in detail, detail
    assert "Traceback" not in detail
    assert str(studio.data_dir.resolve()) not in detail, f"a server path in {detail!r}"
    return detail


def _address(studio) -> tuple[str, int]:
    url = urlsplit(studio.base_url)
    return url.hostname, url.port


# -- item 5: authentication before the body -----------------------------------------------------
@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/api/sessions", b"{not json"),
        ("/api/sessions", b'{"mode": "vr", "operator": "x", "seed": -1}'),
        ("/api/faults", b"\xff\xfe garbage"),
        ("/api/train", b"[" * 10_000),
        ("/api/demos/x/accept", b"{"),
    ],
)
def test_malformed_json_without_the_token_is_401(studio, anonymous, path, body):
    with nothing_stored(studio):
        res = anonymous.post(path, content=body, headers={"Content-Type": "application/json"})
        assert res.status_code == 401, res.text
        assert "Bearer" in _one_line(res, studio)
        res = anonymous.post(
            path,
            content=body,
            headers={"Content-Type": "application/json", "Authorization": "Bearer wrong"},
        )
        assert res.status_code == 403, res.text


def test_an_unauthenticated_190_mb_upload_is_refused_before_its_body_is_sent(studio):
    """Headers that declare 190 MB, then 5 bytes: the 401 comes back without the rest."""
    with nothing_stored(studio):
        with socket.create_connection(_address(studio), timeout=30) as sock:
            sock.sendall(
                b"POST /api/scenes HTTP/1.1\r\nHost: studio\r\n"
                b"Content-Type: multipart/form-data; boundary=b\r\n"
                + f"Content-Length: {BODY_190_MB}\r\n\r\n".encode()
                + b"--b\r\n"
            )
            status, headers, body = read_response(sock)
        assert status == 401 and "Bearer" in json.loads(body)["detail"]
        assert headers.get("connection") == "close"  # the unread rest is never parsed


# -- item 6: the session cap --------------------------------------------------------------------
def test_100_parallel_session_creates_stay_within_the_cap(studio):
    cap = 32  # StudioConfig.max_sessions, avstudio serve's default
    before = studio.get("/api/health")["counts"]

    def create(i: int) -> int:
        with httpx.Client(base_url=studio.base_url, timeout=300.0) as client:
            res = client.post(
                "/api/sessions",
                json={"mode": "vr", "operator": f"parallel-{i}"},
                headers={"Authorization": f"Bearer {studio.token}"},
            )
        return res.status_code

    with ThreadPoolExecutor(max_workers=100) as pool:
        statuses = list(pool.map(create, range(100)))
    try:
        assert set(statuses) <= {201, 409}, statuses
        assert statuses.count(201) == cap, statuses
        listed = studio.get("/api/sessions")
        assert len(listed) == cap and studio.get("/api/health")["sessions"] == cap
        refused = studio.client.post("/api/sessions", json={"mode": "vr", "operator": "late"})
        assert refused.status_code == 409 and str(cap) in _one_line(refused, studio)
    finally:
        for session in studio.get("/api/sessions"):
            studio.call("DELETE", f"/api/sessions/{session['id']}", expect=204)
    assert_healthy(studio)
    assert studio.get("/api/health")["counts"] == before


# -- item 7: no target makes a NaN --------------------------------------------------------------
@pytest.fixture
def session_id(studio):
    sid = studio.post("/api/sessions", {"mode": "vr", "operator": "target-attack"})["id"]
    yield sid
    studio.call("DELETE", f"/api/sessions/{sid}", expect=204)


@pytest.mark.parametrize(
    "target",
    [
        {"position": [0.5e308, 0, 0.1], "wxyz": [1, 0, 0, 0]},
        {"position": [-1e308, 1e308, -1e308], "wxyz": [1, 0, 0, 0]},
        {"position": [1e6, 0, 0.1], "wxyz": [1, 0, 0, 0]},
        {"position": [0, 0, 0.1], "wxyz": [1e-320, 0, 0, 0]},
    ],
)
def test_a_huge_target_is_refused_at_once_and_the_session_keeps_stepping(
    studio, session_id, target
):
    log_before = studio.log_path.read_text(errors="replace").count("control tick failed")
    res = studio.client.post(
        f"/api/sessions/{session_id}/teleop", json={"target": target}, timeout=30
    )
    assert res.status_code == 422, res.text
    _one_line(res, studio)
    state = studio.post(f"/api/sessions/{session_id}/teleop", {"key": "I"})["state"]
    assert state["step"] == 1
    assert all(abs(v) < 1.0 for v in state["tcp"]["position"])
    assert studio.log_path.read_text(errors="replace").count("control tick failed") == log_before


# -- item 8: the former 500s (and 17 #4: a 500 keeps the connection) ----------------------------
@pytest.mark.parametrize(
    "path",
    [
        "/api/demos?offset=9223372036854775808",
        "/api/demos?limit=99999999999999999999",
        "/api/train/" + "j" * 300,
        "/api/train/.hidden",
        "/api/demos/" + "d" * 300,
        "/api/demos/" + "d" * 300 + "/download",
        "/api/faults/" + "f" * 300,
        "/api/scenes/" + "s" * 300,
        "/api/inference/" + "r" * 300,
    ],
)
def test_the_former_500s_are_422_on_a_kept_connection(studio, anonymous, path):
    with nothing_stored(studio):
        res = anonymous.get(path)
        assert res.status_code == 422, res.text
        _one_line(res, studio)
        assert res.headers.get("connection", "").lower() != "close"
        assert anonymous.get("/api/health").status_code == 200  # the same pooled connection


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("POST", "/api/train/" + "j" * 300 + "/cancel"),
        ("POST", "/api/policies/" + "v" * 300 + "/activate"),
        ("DELETE", "/api/sessions/" + "x" * 300),
    ],
)
def test_malformed_ids_in_mutations_are_422(studio, method, path):
    with nothing_stored(studio):
        res = studio.client.request(method, path)
        assert res.status_code == 422, res.text
        _one_line(res, studio)


def test_errors_name_no_server_path(studio):
    for path in ("/api/demos/nope", "/api/faults/nope", "/api/scenes/nope/thumbnail.png"):
        res = studio.client.get(path)
        assert res.status_code == 404, res.text
        assert "nope" in _one_line(res, studio)


# -- item 8: the XR socket ------------------------------------------------------------------------
def _xr_attacks() -> list[str | bytes]:
    deep = "[" * 30_000 + "]" * 30_000
    pose = '{"type": "pose", "position": %s, "xyzw": [0, 0, 0, 1], "squeeze": true}'
    return [
        b"\x00\xffbinary frame",
        pose % ("[" + "9" * 400 + ", 0, 0]"),
        deep,
        '{"type": "pose", "position": ' + deep + "}",
        "{not json",
        "x" * 200_000,
        pose % "[1e308, 0, 0]",
        pose % "[-1e308, -1e308, -1e308]",
        pose % "[NaN, 0, 0]",
        pose.replace("[0, 0, 0, 1]", "[1e308, 1e308, 1e308, 1e308]") % "[0, 1, 0]",
    ]


async def _xr_session(url: str) -> tuple[list[dict], dict]:
    errors = []
    async with websockets.connect(url, max_size=2**22) as ws:
        first = json.loads(await asyncio.wait_for(ws.recv(), 30))
        assert first["type"] == "state"
        anchor = '{"type": "pose", "position": [0, 1, 0], "xyzw": [0, 0, 0, 1], "squeeze": true}'
        await ws.send(anchor)
        for attack in _xr_attacks():
            await ws.send(attack)
            while True:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
                if msg["type"] == "error":
                    errors.append(msg)
                    break
        await ws.send(anchor.replace("[0, 1, 0]", "[0.01, 1, 0]"))  # still open: it moves
        while True:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
            if msg["type"] == "state" and msg["state"]["step"] >= 1:
                return errors, msg["state"]


def test_the_xr_socket_answers_every_hostile_frame_and_stays_open(studio, session_id):
    host, port = _address(studio)
    url = f"ws://{host}:{port}/api/sessions/{session_id}/xr?token={studio.token}"
    errors, state = asyncio.run(_xr_session(url))
    assert len(errors) == len(_xr_attacks())
    for msg in errors:
        assert isinstance(msg["detail"], str) and msg["detail"] and "\n" not in msg["detail"]
    assert all(abs(v) < 1.0 for v in state["tcp"]["position"])
    assert "control tick failed" not in studio.log_tail(400)
    assert_healthy(studio)


async def _close_code(url: str) -> int | None:
    try:
        async with websockets.connect(url) as ws:
            await asyncio.wait_for(ws.recv(), 30)
    except websockets.ConnectionClosed as closed:
        return closed.rcvd.code if closed.rcvd else None
    return None


@pytest.mark.parametrize("sid", ["nope", "x" * 300, "\u00e9" * 100])
def test_an_unknown_xr_session_is_a_4404_close_whatever_its_length(studio, sid):
    """The close reason names the id, cut to what a close frame holds (not a failed close)."""
    host, port = _address(studio)
    url = f"ws://{host}:{port}/api/sessions/{sid}/xr?token={studio.token}"
    assert asyncio.run(_close_code(url)) == 4404
    assert_healthy(studio)


# -- item 10: operator names, file modes, the banner ---------------------------------------------
@pytest.mark.parametrize(
    "name", ["ann\x00", "ann\nINFO forged log line", "evil\u202etxt.exe", "\u200b\u200b", "a" * 500]
)
def test_operator_names_must_be_printable_text(studio, name):
    with nothing_stored(studio):
        res = studio.client.post("/api/sessions", json={"mode": "vr", "operator": name})
        assert res.status_code == 422, res.text
        assert "operator" in _one_line(res, studio)


def test_a_fresh_data_dir_is_the_owners_alone(studio, session_id):
    """After a recording (blob, scene, store rows): every dir 0700, every file 0600."""
    sid = session_id
    studio.post(f"/api/sessions/{sid}/recording", {"action": "start"})
    studio.post(f"/api/sessions/{sid}/teleop", {"key": "U"})
    studio.post(f"/api/sessions/{sid}/recording", {"action": "stop"})
    studio.post(f"/api/sessions/{sid}/recording", {"action": "discard"})
    root = studio.data_dir
    assert stat.S_IMODE(root.stat().st_mode) == 0o700
    paths = [root, *root.rglob("*")]
    assert any(p.name == "store.sqlite" for p in paths) and any(
        "episodes" in p.parts for p in paths
    )
    loose = [
        f"{p.relative_to(root)} {stat.S_IMODE(p.lstat().st_mode):o}"
        for p in paths
        if not p.is_symlink() and p.lstat().st_mode & 0o077
    ]
    assert loose == [], f"readable by others: {loose}"


def _serve(data_dir: Path, log_path: Path) -> RunningStudio:
    """`avstudio serve` with no --token and no AVSTUDIO_TOKEN (the token is made or read)."""
    api_port = free_port()
    env = {k: v for k, v in os.environ.items() if k != "AVSTUDIO_TOKEN"}
    env.update(PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "serve",
        "--api-port",
        str(api_port),
        "--viser-port",
        str(free_port()),
        "--data-dir",
        str(data_dir),
        "--zenoh-listen",
        "off",
    ]
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
    running = RunningStudio(f"http://127.0.0.1:{api_port}", "unknown", data_dir, log_path, process)

    def up() -> bool:
        if process.poll() is not None:
            raise AssertionError(f"avstudio serve exited:\n{running.log_tail()}")
        with contextlib.suppress(httpx.TransportError):
            return running.client.get("/api/health", timeout=2.0).status_code == 200
        return False

    try:
        wait_for(up, 180.0, 0.25, "avstudio serve to answer /api/health")
        wait_for(lambda: "AV Studio is running" in log_path.read_text(), 30.0, 0.1, "the banner")
    except BaseException:
        stop_studio(running)
        raise
    return running


def test_the_token_is_printed_once_when_it_is_made_and_never_again(tmp_path):
    data_dir = tmp_path / "data"
    first = _serve(data_dir, tmp_path / "first.log")
    stop_studio(first)
    token = (data_dir / "token").read_text().strip()
    assert stat.S_IMODE((data_dir / "token").stat().st_mode) == 0o600
    assert first.log_path.read_text().count(token) == 1
    second = _serve(data_dir, tmp_path / "second.log")
    stop_studio(second)
    text = second.log_path.read_text()
    assert token not in text and "token" in text  # it says where the token is kept
