"""Bearer-token auth: every mutating call needs ``Authorization: Bearer <token>``.

Missing token → 401 (with ``WWW-Authenticate: Bearer``), wrong token → 403. The WebSocket
takes the token as ``?token=`` (browsers cannot set headers on a WebSocket).

The viser page (``server.web.viser_proxy``) is opened by a browser, which cannot send the header:
``POST /api/login`` (with the bearer token) gives it an HttpOnly cookie derived from the token
(`viser_cookie_value`), good for ``/viser`` only. Every WebSocket of ours also checks its
``Origin`` (`origin_ok`): a page from another site must not use a browser's credentials.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from collections.abc import Iterable
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

bearer = HTTPBearer(auto_error=False, description="the studio token (printed by avstudio serve)")
MISSING_TOKEN = (
    "this call changes data: send 'Authorization: Bearer <token>' "
    "(the token avstudio serve printed, or <data-dir>/token)"
)
WRONG_TOKEN = "wrong token: use the one avstudio serve printed"


def token_ok(request_token: str | None, token: str) -> bool:
    return request_token is not None and secrets.compare_digest(
        request_token.encode(), token.encode()
    )


def require_token(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> None:
    if credentials is None:
        raise HTTPException(401, MISSING_TOKEN, headers={"WWW-Authenticate": "Bearer"})
    if not token_ok(credentials.credentials, request.app.state.studio.token):
        raise HTTPException(403, WRONG_TOKEN)


def require_token_to_read(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> None:
    """The token for a read that hands out capabilities (session ids open the viser scene)."""
    if credentials is None:
        raise HTTPException(
            401,
            "sessions are only listed to token holders: send 'Authorization: Bearer <token>' "
            "(the token avstudio serve printed, or <data-dir>/token)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not token_ok(credentials.credentials, request.app.state.studio.token):
        raise HTTPException(403, WRONG_TOKEN)


# -- the viser cookie ------------------------------------------------------------------------
VISER_COOKIE_CONTEXT = b"avstudio viser cookie v1"


def viser_cookie_name(api_port: int) -> str:
    """One name per API port: cookies ignore ports, two studios on one host must not clash."""
    return f"avstudio_viser_{api_port}"


def viser_cookie_value(token: str) -> str:
    """HMAC(token): the cookie opens viser but is not the API token (it cannot call the API);
    a new token invalidates every cookie made from the old one."""
    return hmac.new(token.encode(), VISER_COOKIE_CONTEXT, hashlib.sha256).hexdigest()


def viser_cookie_ok(value: str | None, token: str) -> bool:
    return value is not None and secrets.compare_digest(
        value.encode(), viser_cookie_value(token).encode()
    )


# -- WebSocket Origin ------------------------------------------------------------------------
def _norm_origin(origin: str) -> str:
    scheme, sep, rest = origin.strip().lower().rstrip("/").partition("://")
    if not sep:
        return origin.strip().lower()
    host = rest
    for default in (":80",) if scheme == "http" else (":443",) if scheme == "https" else ():
        host = host.removesuffix(default)
    return f"{scheme}://{host}"


def origin_ok(origin: str | None, scheme: str, host: str | None, also: Iterable[str] = ()) -> bool:
    """Is a WebSocket's ``Origin`` the studio's own origin?

    Browsers always send ``Origin`` on a WebSocket; the studio's own pages come from
    ``{http|https}://{Host}`` of the very request (the socket is on the same port as the pages),
    so that is the origin allowed, plus ``also`` (the public URL when a proxy rewrites Host).
    A page from any other site (``http://evil.example``, ``null``) is refused even when the
    browser would attach the studio's cookie. No ``Origin`` at all is a non-browser client:
    it cannot be a cross-site page, and the token/cookie check still applies to it.
    """
    if origin is None:
        return True
    web_scheme = {"ws": "http", "wss": "https"}.get(scheme, scheme)
    allowed = {_norm_origin(o) for o in also}
    if host:
        allowed.add(_norm_origin(f"{web_scheme}://{host}"))
    return _norm_origin(origin) in allowed


def websocket_origin_ok(websocket) -> bool:
    """`origin_ok` for a Starlette WebSocket of the studio's app."""
    studio = websocket.app.state.studio
    return origin_ok(
        websocket.headers.get("origin"),
        websocket.url.scheme,
        websocket.headers.get("host"),
        also=[studio.api_url],
    )
