"""What each route can answer besides its success, documented in one place for the OpenAPI.

Every error of this API is ``{"detail": "<one line>"}`` (`ErrorResponse`); a 422 from request
validation also lists the failing fields in ``errors`` (`ValidationErrorResponse`). Routes say
which statuses they can return with ``responses=errors(...)``, e.g.
``errors(*WRITE, 404, 409)`` for a token-gated POST with a JSON body on an id.

`install` makes the served schema match what the server does: FastAPI's default 422 schema
(``HTTPValidationError``, whose ``detail`` is a list) is replaced by ours wherever a route did
not name 422, and a wrong method on an API path is a 405 whose ``Allow`` lists every method
the schema documents for the path. (The web pages' mount at ``/`` matches every path, so
Starlette would answer ``GET /api/login`` 404 and ``OPTIONS /api/sessions/x`` 405 with
``Allow: GET, HEAD``.)
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse
from starlette.routing import compile_path

from server.web.models import ErrorResponse, ValidationErrorResponse

DESCRIPTIONS = {
    400: "The body could not be parsed (not JSON, or not a multipart form).",
    401: "No token: send `Authorization: Bearer <token>` (checked before the body is read).",
    403: "Wrong token.",
    404: "No such id (or the feature it needs is not in this studio).",
    409: "The resource is in the wrong state for this call (`detail` says which).",
    413: "The request body is over its size limit.",
    422: "Invalid input: `detail` names the field and the reason.",
    503: "A service this call needs is not reachable (the trainer service on the bus), or the "
    "data directory refused the write (not writable): nothing was stored.",
    507: "The data directory's disk is full: nothing was stored.",
}
STORED = (503, 507)
"""A write the data directory can refuse (`server.core.storage`): not writable, or full."""
GATED = (401, 403, 413, *STORED)
"""A token-gated call without a body: auth, the body limit (any non-GET method), its writes."""
WRITE = (400, *GATED, 422)
"""A token-gated call with a JSON body: also unparseable (400) or invalid (422)."""
FALLBACK_422 = "HTTPValidationError"
REF = "#/components/schemas/"


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` of a route: each status with its description and error schema."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in sorted(set(codes)):
        model = ValidationErrorResponse if code == 422 else ErrorResponse
        out[code] = {"model": model, "description": DESCRIPTIONS[code]}
    return out


def _replace_default_422(schema: dict[str, Any]) -> None:
    """Point any leftover FastAPI 422 at our schema and drop FastAPI's models."""
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    replaced = False
    for ops in schema.get("paths", {}).values():
        for op in ops.values():
            content = op.get("responses", {}).get("422", {}).get("content", {})
            body = content.get("application/json", {})
            if body.get("schema", {}).get("$ref", "").endswith("/" + FALLBACK_422):
                body["schema"] = {"$ref": f"{REF}{ValidationErrorResponse.__name__}"}
                op["responses"]["422"]["description"] = DESCRIPTIONS[422]
                replaced = True
    if replaced and ValidationErrorResponse.__name__ not in components:
        ours = ValidationErrorResponse.model_json_schema(ref_template=REF + "{model}")
        components.update(ours.pop("$defs", {}))
        components[ValidationErrorResponse.__name__] = ours
    for name in (FALLBACK_422, "ValidationError"):
        components.pop(name, None)


def documented_methods(app: FastAPI, path: str) -> set[str] | None:
    """The methods the OpenAPI documents for ``path`` (None: no API path matches it)."""
    table = getattr(app.state, "documented_methods", None)
    if table is None:
        table = []
        for template, ops in app.openapi()["paths"].items():
            methods = {m.upper() for m in ops} | ({"HEAD"} if "get" in ops else set())
            table.append((compile_path(template)[0], methods))
        app.state.documented_methods = table
    return next((methods for regex, methods in table if regex.match(path)), None)


def install(app: FastAPI) -> None:
    """Serve the corrected schema and answer 405 with the path's full ``Allow`` header."""
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            _replace_default_422(generate())  # FastAPI caches it in app.openapi_schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    async def wrong_method(request: Request, exc: HTTPException) -> JSONResponse:
        """405 with the full ``Allow``; also for a path the web pages' mount answered 404."""
        path = request.url.path  # the full path: the answer may come from inside the "/" mount
        methods = documented_methods(request.app, path)
        if methods is None or request.method in methods:
            if exc.status_code == 405:
                methods = set((exc.headers or {}).get("Allow", "").split(", ")) - {""}
            else:
                return JSONResponse({"detail": exc.detail}, exc.status_code, exc.headers)
        listed = ", ".join(sorted(methods))
        return JSONResponse(
            {"detail": f"{request.method} is not allowed on {path} (use {listed})"},
            status_code=405,
            headers={"Allow": listed},
        )

    app.add_exception_handler(404, wrong_method)
    app.add_exception_handler(405, wrong_method)
