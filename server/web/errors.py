"""How every typed error of ours becomes an HTTP answer: by package root, in this one place.

Each package raises its own root and the kinds below it, with a message a person can act on:
`server.core.errors.StudioError` (its `status_code`), `demos_store.StoreError`,
`twin.errors.TwinError` (bad input: 422) and `trainer.errors.TrainerError`. The handlers turn
them into ``{"detail": ...}`` with 404 (unknown id), 409 (wrong state), 413 (too large), 422
(bad input) or 503. Anything else is a bug: `CatchAll` answers it with a 500 "internal error"
and logs it; a bare ``ValueError`` is not taken for bad input. Request validation (pydantic,
FastAPI's own) stays a 422 by FastAPI's handler.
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
    StoreError,
)
from demos_store.errors import ReadOnlyStoreError
from server.core.errors import StudioError
from trainer.errors import TrainerError
from trainer.policy_errors import PolicyError, PolicyNotFoundError
from twin.errors import TwinError

log = logging.getLogger("avstudio.server")
REPO = Path(__file__).resolve().parents[2]

# The package roots: a handler is registered for each (Starlette finds it by the MRO).
ROOTS: tuple[type[Exception], ...] = (StudioError, StoreError, TwinError, TrainerError)

# Order matters: the first matching class wins (kinds before their roots). 0: the error's own
# `status_code`.
ERROR_STATUS: list[tuple[type[Exception], int]] = [
    (StudioError, 0),
    # demos_store
    (NotFoundError, 404),
    (ClaimError, 409),
    (InvalidTransitionError, 409),
    (ConflictError, 409),
    (BlobError, 409),
    (EpisodeFormatError, 422),
    (SelectionError, 422),
    (ReadOnlyStoreError, 503),
    (StoreError, 409),
    # twin: every kind is a refusal of input
    (TwinError, 422),
    # trainer (the service client's errors become studio errors in server.core.jobs)
    (PolicyNotFoundError, 404),
    (PolicyError, 409),
    (TrainerError, 422),
]


def status_for(exc: Exception) -> int | None:
    """The HTTP status of one of our typed errors; None for anything else (a bug: 500)."""
    for cls, status in ERROR_STATUS:
        if isinstance(exc, cls):
            return status or getattr(exc, "status_code", 400)
    return None


def install(app: FastAPI) -> None:
    """Register the handlers on an app: one per package root."""

    async def typed(request: Request, exc: Exception) -> JSONResponse:
        status = status_for(exc)
        if status is None:  # a root's handler only sees its own kinds
            raise exc
        detail = public_detail(request, str(exc))
        if isinstance(exc, BlobError):
            detail += " (the data directory is damaged: run `avstudio demos check`)"
        return JSONResponse({"detail": detail}, status_code=status)

    for root in ROOTS:
        app.add_exception_handler(root, typed)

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
