"""One APIRouter per resource, mounted under /api by `server.app.create_app`."""

from typing import Annotated, Any

from fastapi import Depends, Request


def studio(request: Request):
    """The `server.studio.Studio` behind the app (a dependency of every route)."""
    return request.app.state.studio


StudioDep = Annotated[Any, Depends(studio)]
