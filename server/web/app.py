"""The FastAPI app: the REST routers under /api, the XR socket, the web pages at /.

``create_app(studio)`` builds it around a `server.core.studio.Studio`; ``avstudio serve`` runs it
with uvicorn next to viser. OpenAPI: ``/api/openapi.json``, Swagger UI at ``/api/docs``.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from server.core.perception_cache import PerceptionCache
from server.core.studio import VERSION, Studio
from server.web import errors, openapi_docs, storage_errors, viser_proxy, xr
from server.web.gate import AuthGate
from server.web.limits import BodyLimit
from server.web.routes import (
    demos,
    faults,
    health,
    inference,
    operators,
    perceive,
    policies,
    scenes,
    sessions,
    train,
)

DESCRIPTION = """\
REST API of AV Studio. Reads (GET) are open; every mutating call needs
`Authorization: Bearer <token>` (the token `avstudio serve` printed, or `<data-dir>/token`).
Errors are `{"detail": "..."}` with 400/401/403/404/409/413/422/503, each route listing its
own. The contract: `docs/api.md`.
"""


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
        parts.append(f"{where}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def create_app(studio: Studio) -> FastAPI:
    app = FastAPI(
        title="AV Studio",
        version=VERSION,
        description=DESCRIPTION,
        docs_url="/api/docs",
        redoc_url=None,
        openapi_url="/api/openapi.json",
    )
    app.state.studio = studio
    app.state.perception = PerceptionCache()  # models built once per app (the warm path)
    errors.install(app)
    storage_errors.install(app)  # a refused disk write: 507/503, never 500
    openapi_docs.install(app)  # our error schema in the OpenAPI; full Allow on a 405

    async def validation(request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(
            {"detail": _validation_detail(exc), "errors": _jsonable(exc.errors())},
            status_code=422,
        )

    app.add_exception_handler(RequestValidationError, validation)
    for module in (health, sessions, demos, scenes, faults, train, policies, inference, operators):
        app.include_router(module.router, prefix="/api")
    app.include_router(perceive.router, prefix="/api")  # the warm perception path (issue 18)
    app.include_router(xr.router, prefix="/api")
    app.include_router(viser_proxy.router)  # /api/login and viser under /viser/
    # Outermost last: CatchAll (a JSON 500, connection kept) → AuthGate (token from the
    # headers, before any body) → BodyLimit (413 before a full read) → the routes.
    app.add_middleware(BodyLimit, upload_limit=int(studio.config.max_upload_mb * 2**20))
    app.add_middleware(AuthGate, studio=studio)
    app.add_middleware(errors.CatchAll)
    webui = studio.config.webui_dir
    if (webui / "node_modules").is_dir():
        app.mount("/vendor", StaticFiles(directory=webui / "node_modules"), name="vendor")
    if webui.is_dir():
        app.mount("/", StaticFiles(directory=webui, html=True), name="webui")
    return app


def _jsonable(errors_list: list) -> list:
    out = []
    for err in errors_list:
        item = {k: v for k, v in err.items() if k in ("loc", "msg", "type")}
        item["loc"] = [str(p) for p in item.get("loc", ())]
        out.append(item)
    return out
