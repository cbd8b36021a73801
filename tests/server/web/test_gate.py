"""The token gate (server/web/gate.py) and the catch-all 500 (server/web/errors.py `CatchAll`).

The gate answers from the headers: a body is never read without the token. The catch-all
answers a JSON 500 and keeps the keep-alive connection (a real uvicorn on a real socket).
"""

from __future__ import annotations

import json
import socket
import threading

import pytest
import uvicorn

from server.web.app import create_app
from tests.e2e.studio import free_port
from tests.polling import scaled, wait_for
from tests.raw_http import read_response


@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/api/sessions", b"{nope"),
        ("/api/sessions", b'{"mode": "xr"}'),
        ("/api/faults", b"[]"),
        ("/api/scenes", b"--x\r\n"),
        ("/api/anything/that/does/not/exist", b"{}"),
    ],
)
def test_malformed_bodies_without_a_token_are_401_not_422(client, path, body):
    r = client.post(path, content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 401, r.text
    assert "Bearer" in r.json()["detail"] and r.headers["www-authenticate"] == "Bearer"
    wrong = client.post(
        path, content=body, headers={"Content-Type": "application/json", "Authorization": "x y"}
    )
    assert wrong.status_code == 401
    wrong = client.post(
        path,
        content=body,
        headers={"Content-Type": "application/json", "Authorization": "Bearer nope"},
    )
    assert wrong.status_code == 403


def test_reads_and_pages_are_not_gated(client):
    assert client.get("/api/health").status_code == 200
    assert client.get("/api/openapi.json").status_code == 200


@pytest.fixture
def served(studio):
    """The studio's app under a real uvicorn on a loopback port, plus a route that fails."""
    app = create_app(studio)

    def boom():
        raise RuntimeError("a bug in a route")

    app.add_api_route("/api/test-only/boom", boom)
    app.router.routes.insert(0, app.router.routes.pop())  # before the web pages' mount at /

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started, 30.0, 0.05, "uvicorn to start")
    yield port
    server.should_exit = True
    thread.join(timeout=scaled(10))


def test_a_500_keeps_the_keep_alive_connection(served, caplog):
    with socket.create_connection(("127.0.0.1", served), timeout=scaled(30)) as sock:
        sock.sendall(b"GET /api/test-only/boom HTTP/1.1\r\nHost: t\r\n\r\n")
        status, headers, body = read_response(sock)
        assert status == 500
        assert json.loads(body) == {
            "detail": "internal error (RuntimeError); the server log has details"
        }
        assert headers.get("connection", "").lower() != "close"
        sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: t\r\n\r\n")  # the same connection
        status, _, body = read_response(sock)
        assert status == 200 and json.loads(body)["status"] == "ok"
    assert "a bug in a route" in caplog.text  # the traceback is in the log, not the answer


def test_an_unauthenticated_huge_body_is_refused_before_it_is_sent(served):
    """Headers declaring 190 MB and a few bytes of body: the 401 comes back at once."""
    with socket.create_connection(("127.0.0.1", served), timeout=scaled(30)) as sock:
        sock.sendall(
            b"POST /api/scenes HTTP/1.1\r\nHost: t\r\n"
            b"Content-Type: multipart/form-data; boundary=x\r\n"
            + f"Content-Length: {190 * 2**20}\r\n\r\n".encode()
            + b"--x\r\n"
        )
        status, headers, body = read_response(sock)
    assert status == 401 and "Bearer" in json.loads(body)["detail"]
    assert headers.get("connection", "").lower() == "close"
