"""viser behind the studio's token: its page and WebSocket under ``/viser/`` on the API port.

viser 1.1.1 runs its own HTTP + WebSocket server with no authentication hook and no Origin
check, so `avstudio serve` binds it to 127.0.0.1 (an internal port) whatever ``--host`` says,
and this router relays to it on the API port (with TLS when the API has it):

- ``POST /api/login`` (bearer token) sets the viser cookie: HttpOnly, SameSite=Strict,
  ``Path=/viser``, Secure under TLS; its value is an HMAC of the token (`server.web.auth`), so it
  opens viser and nothing else. ``POST /api/logout`` clears it.
- ``GET /viser/...``: with the cookie, viser's own answer (its single-file client page);
  without it, 401 and the sign-in page (``webui/viser-signin.html``), which logs in with the
  token from ``#token=``, this origin's saved token or a form, then reloads.
- A tab for a session lives at ``/viser/s/ID/``: ``/viser/?session=ID`` redirects there (307,
  after the cookie check), and viser's page derives its WebSocket from its own path
  (``ws[s]://host:port/viser/s/ID``), so the relay sees the session in the upgrade and passes
  it to viser as ``X-AVStudio-Session`` (`server.viser.gate`). Binding needs no script in the
  page and no wait, however busy the machine. A malformed id is a 400.
- WebSocket ``/viser`` (a tab of its own) or ``/viser/s/ID`` (the page derives it from its URL).
  No cookie → HTTP 401 on the upgrade, a foreign ``Origin`` → 403; then a connection to viser
  on loopback with the page's subprotocol (``viser-v{version}``) and the relay secret
  (`server.viser.gate`: the loopback port refuses anyone else), binary and text frames
  relayed both ways and the close code passed on.
"""

from __future__ import annotations

import asyncio
import contextlib
import http.client
import logging
import re
import urllib.parse

import websockets
from fastapi import APIRouter, Depends, Request, Response, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from starlette.websockets import WebSocketDisconnect
from websockets.asyncio.client import connect

from server.core.relay import OPERATOR_HEADER, SESSION_HEADER
from server.web.auth import (
    require_token,
    viser_cookie_name,
    viser_cookie_ok,
    viser_cookie_value,
    websocket_origin_ok,
)
from server.web.models import ID_PATTERN, LoginRequest
from server.web.openapi_docs import GATED, WRITE, errors

log = logging.getLogger("avstudio.viser_proxy")
PREFIX = "/viser"
UPSTREAM_HOST = "127.0.0.1"
UPSTREAM_TIMEOUT_S = 10.0
MAX_FRAME = 64 * 2**20  # viser's own limit is 50 MB (get_render answers)
RESERVED_CLOSE = {1005: 1000, 1006: 1011, 1015: 1011}  # codes a peer may not send on the wire
SIGNIN_PAGE = "viser-signin.html"
NO_COOKIE = (
    "viser needs the studio token: open the studio page with the link avstudio serve printed "
    "(#token=...), or POST /api/login with 'Authorization: Bearer <token>'"
)
BAD_SESSION = "not a session id (letters, digits, _ and -; 1-128): open the tab from the studio"
SESSION_PATH = re.compile(r"^s/([^/]*)(?:/(.*))?$")  # s/<id>[/<rest>]: a tab bound to <id>
BAD_ORIGIN = "this page is not the studio's own (Origin refused): open viser from the studio"

router = APIRouter()


def _cookie_name(studio) -> str:
    return viser_cookie_name(studio.config.api_port)


def _operator_cookie(studio) -> str:
    return f"avstudio_operator_{studio.config.api_port}"


def signed_in_operator(studio, cookies: dict[str, str]) -> str | None:
    """Who signed this browser in (``POST /api/login`` with ``operator``), or None."""
    value = cookies.get(_operator_cookie(studio))
    if not value:
        return None
    try:
        return LoginRequest(operator=urllib.parse.unquote(value)).operator
    except ValueError:  # a cookie edited by hand: nobody
        return None


def has_viser_cookie(studio, cookies: dict[str, str]) -> bool:
    return viser_cookie_ok(cookies.get(_cookie_name(studio)), studio.token)


@router.post(
    "/api/login",
    status_code=204,
    dependencies=[Depends(require_token)],
    tags=["auth"],
    responses=errors(*WRITE),  # its optional body: unparseable 400, a bad operator 422
)
def login(request: Request, body: LoginRequest | None = None) -> Response:
    """Give this browser the viser cookie (HttpOnly, SameSite=Strict, ``Path=/viser``); with
    ``operator``, a tab opened straight at ``/viser/`` records under that name."""
    studio = request.app.state.studio
    response = Response(status_code=204)
    cookie = {"path": PREFIX, "httponly": True, "samesite": "strict"}
    secure = bool(studio.config.tls)
    response.set_cookie(
        _cookie_name(studio), viser_cookie_value(studio.token), secure=secure, **cookie
    )
    if body is not None and body.operator:
        value = urllib.parse.quote(body.operator, safe="")
        response.set_cookie(_operator_cookie(studio), value, secure=secure, **cookie)
    return response


@router.post(
    "/api/logout",
    status_code=204,
    dependencies=[Depends(require_token)],
    tags=["auth"],
    responses=errors(*GATED),
)
def logout(request: Request) -> Response:
    """Drop this browser's viser cookie."""
    response = Response(status_code=204)
    response.delete_cookie(_cookie_name(request.app.state.studio), path=PREFIX)
    response.delete_cookie(_operator_cookie(request.app.state.studio), path=PREFIX)
    return response


def _signin_page(studio) -> Response:
    page = studio.config.webui_dir / SIGNIN_PAGE
    headers = {"Cache-Control": "no-store", "WWW-Authenticate": 'Cookie realm="viser"'}
    if page.is_file():
        return HTMLResponse(page.read_text(), status_code=401, headers=headers)
    return JSONResponse({"detail": NO_COOKIE}, status_code=401, headers=headers)


def _fetch(port: int, path: str, accept_encoding: str | None) -> tuple[int, bytes, dict]:
    conn = http.client.HTTPConnection(UPSTREAM_HOST, port, timeout=UPSTREAM_TIMEOUT_S)
    try:
        headers = {"Accept-Encoding": accept_encoding} if accept_encoding else {}
        conn.request("GET", path, headers=headers)
        res = conn.getresponse()
        body = res.read()
        keep = ("content-type", "content-encoding")
        return res.status, body, {k: v for k, v in res.getheaders() if k.lower() in keep}
    finally:
        conn.close()


def _bound(path: str) -> tuple[str | None, str]:
    """(the session a ``s/<id>/...`` path names, the path viser serves); (None, path) if none."""
    match = SESSION_PATH.match(path)
    return (match.group(1), match.group(2) or "") if match else (None, path)


def _valid_id(session_id: str) -> bool:
    return re.fullmatch(ID_PATTERN, session_id) is not None


def tab_path(session_id: str, query: list[tuple[str, str]]) -> str:
    """A session's tab: ``/viser/s/ID/`` with the query, less viser's own ``websocket`` (a
    stale one from an old URL would send the page to another socket path)."""
    kept = [(k, v) for k, v in query if k != "websocket"]
    return f"{PREFIX}/s/{session_id}/" + (f"?{urllib.parse.urlencode(kept)}" if kept else "")


def _redirect_to_tab(request: Request, bound: str | None, rest: str) -> Response | None:
    """The 307 that puts ``?session=ID`` into the path, where the WebSocket will carry it."""
    wanted = request.query_params.get("session")
    if rest or (wanted is None and bound is None):
        return None  # an asset, or a tab of its own at /viser/
    session_id = wanted if wanted is not None else bound
    if not _valid_id(session_id):
        return JSONResponse({"detail": f"session {session_id[:64]!r}: {BAD_SESSION}"}, 400)
    websocket = request.query_params.get("websocket")
    own = websocket is None or websocket.endswith(f"{PREFIX}/s/{session_id}")
    if session_id == bound and own:
        return None
    return RedirectResponse(tab_path(session_id, request.query_params.multi_items()), 307)


@router.get(PREFIX, include_in_schema=False)
def viser_root(request: Request) -> Response:
    """``/viser`` → ``/viser/`` (the page derives its WebSocket URL from its own path)."""
    query = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse(f"{PREFIX}/{query}", status_code=307)


@router.get(PREFIX + "/{path:path}", include_in_schema=False)
async def viser_page(request: Request, path: str) -> Response:
    studio = request.app.state.studio
    if not has_viser_cookie(studio, request.cookies):
        return _signin_page(studio)
    if studio.viser is None:
        return JSONResponse({"detail": "viser is not running in this studio"}, status_code=404)
    bound, path = _bound(path)
    redirect = _redirect_to_tab(request, bound, path)
    if redirect is not None:
        return redirect
    try:
        status, body, headers = await run_in_threadpool(
            _fetch,
            studio.viser.port,
            urllib.parse.quote("/" + path),
            request.headers.get("accept-encoding"),
        )
    except OSError as exc:
        log.warning("viser did not answer on 127.0.0.1:%s: %s", studio.viser.port, exc)
        return JSONResponse({"detail": "viser did not answer; try again"}, status_code=502)
    headers.update(
        {
            "Cache-Control": "no-store",
            "X-Frame-Options": "SAMEORIGIN",
            # its own browsing context group: no opener can script it, and the browser gives
            # the (heavy, WebGL) tab its own process instead of the studio page's
            "Cross-Origin-Opener-Policy": "same-origin",
        }
    )
    return Response(body, status_code=status, headers=headers)


async def _deny(websocket: WebSocket, status: int, detail: str) -> None:
    """Refuse the upgrade with an HTTP answer (or, without that extension, close: 403)."""
    try:
        await websocket.send_denial_response(JSONResponse({"detail": detail}, status_code=status))
    except RuntimeError:
        await websocket.close(code=4401 if status == 401 else 4403, reason=detail[:120])


def _wire_code(code: int | None) -> int:
    if code is None:
        return 1000
    return RESERVED_CLOSE.get(code, code)


@router.websocket(PREFIX)
@router.websocket(PREFIX + "/{path:path}")
async def viser_socket(websocket: WebSocket, path: str = "") -> None:
    studio = websocket.app.state.studio
    if not websocket_origin_ok(websocket):
        await _deny(websocket, 403, BAD_ORIGIN)
        return
    if not has_viser_cookie(studio, websocket.cookies):
        await _deny(websocket, 401, NO_COOKIE)
        return
    if studio.viser is None:
        await _deny(websocket, 404, "viser is not running in this studio")
        return
    headers = dict(studio.viser.relay_headers)  # server.viser.gate lets it in
    bound, _ = _bound(path)
    if bound is not None:
        if not _valid_id(bound):
            await _deny(websocket, 400, BAD_SESSION)
            return
        headers[SESSION_HEADER] = bound  # the tab's session, for server.viser.app to bind
    operator = signed_in_operator(studio, websocket.cookies)
    if operator is not None:  # header values are latin-1: the name travels URL-quoted
        headers[OPERATOR_HEADER] = urllib.parse.quote(operator, safe="")
    try:
        upstream = await connect(
            f"ws://{UPSTREAM_HOST}:{studio.viser.port}/",
            subprotocols=websocket.scope.get("subprotocols") or None,
            additional_headers=headers,
            max_size=MAX_FRAME,
            compression=None,
            open_timeout=UPSTREAM_TIMEOUT_S,
            ping_interval=None,
        )
    except (OSError, websockets.InvalidHandshake, TimeoutError) as exc:
        log.warning("viser refused the relay: %s", exc)
        await _deny(websocket, 502, "viser did not answer; the page retries by itself")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    await _relay(websocket, upstream)


async def _relay(websocket: WebSocket, upstream) -> None:
    """Frames both ways until one side closes; the other side gets its close code."""

    async def page_to_viser() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                await upstream.close(_wire_code(message.get("code")), message.get("reason") or "")
                return
            data = message.get("bytes")
            await upstream.send(data if data is not None else message.get("text", ""))

    async def viser_to_page() -> None:
        with contextlib.suppress(websockets.ConnectionClosed):
            async for data in upstream:
                if isinstance(data, bytes):
                    await websocket.send_bytes(data)
                else:
                    await websocket.send_text(data)
        code, reason = upstream.close_code, upstream.close_reason or ""
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close(_wire_code(code), reason)

    tasks = [asyncio.create_task(page_to_viser()), asyncio.create_task(viser_to_page())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            try:
                await task
            except asyncio.CancelledError:
                pass
            except Exception as exc:  # a peer gone mid-send: the relay just ends
                log.debug("viser relay ended: %r", exc)
        await upstream.close()
        with contextlib.suppress(Exception):  # already closed by the relay, or gone
            await websocket.close(1011)
