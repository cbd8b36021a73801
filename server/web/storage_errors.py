"""A storage failure no path caught answers 507 or 503, never 500 (`server.core.storage`)."""

from __future__ import annotations

import sqlite3

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

from server.core.storage import is_storage_failure, storage_error


def install(app: FastAPI) -> None:
    """Answer a storage failure that no path caught with 507/503, never 500."""

    async def handler(request: Request, exc: Exception) -> JSONResponse:
        if not is_storage_failure(exc):
            raise exc  # not ours: the catch-all answers it
        error = storage_error(exc, f"{request.method} {request.url.path}")
        return JSONResponse({"detail": str(error)}, status_code=error.status_code)

    app.add_exception_handler(sqlite3.OperationalError, handler)
    app.add_exception_handler(OSError, handler)
