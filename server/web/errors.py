"""How every typed error of ours becomes an HTTP answer (the classes: `server.core.errors`).

Each error carries a message a person can act on; the handlers turn them into
``{"detail": ...}`` with 404 (unknown id), 409 (wrong state), 413 (too large) or 422 (bad
input), so no typed error of the store, the twin, perception or the policy registry surfaces
as a 500.
"""

from __future__ import annotations

import logging
from pathlib import Path

from fastapi import FastAPI, Request, WebSocket
from fastapi.responses import JSONResponse

from demos_store import (
    BlobError,
    ClaimError,
    ConflictError,
    EpisodeFormatError,
    InvalidTransitionError,
    NotFoundError,
    SelectionError,
)
from server.core.errors import StudioError
from twin.env_config import EnvConfigError
from twin.parts import PartError
from twin.snapshot import SnapshotError

log = logging.getLogger("avstudio.server")
REPO = Path(__file__).resolve().parents[2]


def _policy_errors() -> list[tuple[type[Exception], int]]:
    try:
        from trainer.policies import PolicyError, PolicyNotFoundError
    except ImportError:  # the trainer is optional for a bare studio
        return []
    return [(PolicyNotFoundError, 404), (PolicyError, 409)]


def _perception_errors() -> list[tuple[type[Exception], int]]:
    try:
        from twin.perception import PerceptionError
    except ImportError:
        return []
    return [(PerceptionError, 422)]


# Order matters: the first matching class wins (subclasses before their bases).
ERROR_STATUS: list[tuple[type[Exception], int]] = [
    (StudioError, 0),
    (NotFoundError, 404),
    *_policy_errors(),
    (ClaimError, 409),
    (InvalidTransitionError, 409),
    (ConflictError, 409),
    (BlobError, 409),
    (EpisodeFormatError, 422),
    (SelectionError, 422),
    (SnapshotError, 422),
    (EnvConfigError, 422),
    (PartError, 422),
    *_perception_errors(),
]


def status_for(exc: Exception) -> int | None:
    for cls, status in ERROR_STATUS:
        if isinstance(exc, cls):
            return status or getattr(exc, "status_code", 400)
    return None


def install(app: FastAPI) -> None:
    """Register the handlers on an app."""

    async def typed(request: Request, exc: Exception) -> JSONResponse:
        status = status_for(exc) or 422
        detail = public_detail(request, str(exc))
        if isinstance(exc, BlobError):
            detail += " (the data directory is damaged: run `avstudio demos check`)"
        return JSONResponse({"detail": detail}, status_code=status)

    for cls, _ in ERROR_STATUS:
        app.add_exception_handler(cls, typed)

    async def value_error(request: Request, exc: Exception) -> JSONResponse:
        return JSONResponse({"detail": public_detail(request, str(exc))}, status_code=422)

    app.add_exception_handler(ValueError, value_error)

    # No ``add_exception_handler(Exception, ...)``: Starlette re-raises after such a handler
    # answers, and uvicorn then drops the keep-alive connection (the client's next request on
    # it gets ECONNRESET). `CatchAll` (added by create_app, outermost) answers and swallows.


def public_detail(request: Request | WebSocket, detail: str) -> str:
    """``detail`` without the server's absolute paths: the data dir reads ``<data-dir>``.

    Messages of the store and the twin name files for the CLI's sake; over HTTP the layout
    of the server's disk is nobody's business (and one step of an attack).
    """
    studio = getattr(request.app.state, "studio", None)
    if studio is None:
        return detail
    roots = {str(Path(studio.data_dir).resolve()): "<data-dir>", str(REPO): "<studio>"}
    if Path(studio.data_dir).is_absolute():
        roots[str(studio.data_dir)] = "<data-dir>"
    for root in sorted(roots, key=len, reverse=True):
        detail = detail.replace(root, roots[root])
    return detail


class CatchAll:
    """Outermost ASGI middleware: an unexpected exception becomes a JSON 500, not re-raised.

    The error is logged with its traceback; the answer names only the exception type (no
    message, no server paths). A failure after the answer started can only be logged.
    """

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as exc:
            log.exception("unexpected error on %s %s", scope.get("method"), scope.get("path"))
            if started:
                return
            detail = f"internal error ({type(exc).__name__}); the server log has details"
            await JSONResponse({"detail": detail}, status_code=500)(scope, receive, send)
