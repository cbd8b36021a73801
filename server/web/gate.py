"""The token gate: mutating API calls are authenticated from their headers, before any body.

An ASGI middleware, so a POST/PUT/PATCH/DELETE under ``/api`` without a valid
``Authorization: Bearer <token>`` is answered 401 (no token) or 403 (wrong token) before the
route's body parser runs: an unauthenticated 190 MB upload is refused without reading or
spooling a byte of it, and malformed JSON without a token gets 401, not 422. The routes keep
their ``require_token`` dependency (it documents the security scheme in the OpenAPI).

Not gated: reads (GET/HEAD/OPTIONS), paths outside ``/api`` (the web pages), and WebSockets
(the XR socket checks its ``?token=`` itself).
"""

from __future__ import annotations

import json

from server.web.auth import MISSING_TOKEN, WRONG_TOKEN, token_ok
from server.web.openapi_docs import documented_methods

MUTATING = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def bearer_token(headers: list[tuple[bytes, bytes]]) -> str | None:
    """The credentials of an ``Authorization: Bearer ...`` header, or None."""
    for name, value in headers:
        if name.lower() == b"authorization":
            scheme, _, credentials = value.decode("latin-1").strip().partition(" ")
            if scheme.lower() == "bearer" and credentials.strip():
                return credentials.strip()
            return None
    return None


class AuthGate:
    """Refuse unauthenticated mutating ``/api`` calls from the headers alone."""

    def __init__(self, app, studio, prefix: str = "/api") -> None:
        self.app, self.studio, self.prefix = app, studio, prefix

    async def __call__(self, scope, receive, send) -> None:
        if (
            scope["type"] != "http"
            or scope["method"] not in MUTATING
            or not (scope["path"] == self.prefix or scope["path"].startswith(self.prefix + "/"))
        ):
            await self.app(scope, receive, send)
            return
        methods = documented_methods(scope["app"], scope["path"])
        if methods is not None and scope["method"] not in methods:
            await self.app(scope, receive, send)  # no route takes it: a 405, no body read
            return
        given = bearer_token(scope.get("headers", []))
        if given is None:
            await _refuse(send, scope, 401, MISSING_TOKEN)
        elif not token_ok(given, self.studio.token):
            await _refuse(send, scope, 403, WRONG_TOKEN)
        else:
            await self.app(scope, receive, send)


def _has_body(headers: list[tuple[bytes, bytes]]) -> bool:
    for name, value in headers:
        if name.lower() == b"transfer-encoding":
            return True
        if name.lower() == b"content-length" and value.strip() not in (b"", b"0"):
            return True
    return False


async def _refuse(send, scope, status: int, detail: str) -> None:
    headers = [(b"content-type", b"application/json")]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    if _has_body(scope.get("headers", [])):  # the unread body must not be parsed as a request
        headers.append((b"connection", b"close"))
    body = json.dumps({"detail": detail}).encode()
    headers.append((b"content-length", str(len(body)).encode()))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
