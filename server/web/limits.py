"""Request body limits, enforced before a route reads the body (413, never a full read).

``POST /api/scenes`` and ``POST /api/perceive`` (scans) may carry ``max_upload_mb`` (default
200 MB); every other API body is capped at 4 MB. A declared ``Content-Length`` over the limit
is refused at once; a chunked body is counted as it streams in and cut off when it passes the
limit.
"""

from __future__ import annotations

import json

from fastapi import HTTPException

JSON_LIMIT = 4 * 1024 * 1024
UPLOAD_PATHS = ("/api/scenes", "/api/perceive")  # scans: point clouds and depth images


class _TooLarge(HTTPException):
    """Raised from ``receive``; an HTTPException so FastAPI's body parser passes it on."""

    def __init__(self, detail: str) -> None:
        super().__init__(413, detail)


class BodyLimit:
    def __init__(self, app, upload_limit: int, upload_paths: tuple[str, ...] = UPLOAD_PATHS):
        self.app, self.upload_limit, self.upload_paths = app, int(upload_limit), upload_paths

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        upload = scope["path"].rstrip("/") in self.upload_paths
        limit = self.upload_limit if upload else JSON_LIMIT
        what = f"{limit / 2**20:.0f} MB" + (" (--max-upload-mb)" if upload else "")
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > limit:
                    await _refuse(
                        send, f"request body of {declared} bytes is over the {what} limit"
                    )
                    return
        seen = 0
        started = False

        async def counted_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise _TooLarge(f"request body is over the {what} limit")
            return message

        async def tracking_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counted_receive, tracking_send)
        except _TooLarge:
            if not started:
                await _refuse(send, f"request body is over the {what} limit")


async def _refuse(send, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [(b"content-type", b"application/json"), (b"connection", b"close")],
        }
    )
    await send({"type": "http.response.body", "body": body})
