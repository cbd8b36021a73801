"""One APIRouter per resource, mounted under /api by `server.web.app.create_app`."""

from typing import Annotated

from fastapi import Depends, Path, Request

from server.core.perception_cache import PerceptionCache
from server.core.studio import Studio
from server.web.models import ID_PATTERN, VERSION_PATTERN


def studio(request: Request) -> Studio:
    """The `server.core.studio.Studio` behind the app (a dependency of every route)."""
    return request.app.state.studio


StudioDep = Annotated[Studio, Depends(studio)]


def perception_cache(request: Request) -> PerceptionCache:
    """The app's part / container model cache (`server.core.perception_cache`): one per app."""
    return request.app.state.perception


PerceptionDep = Annotated[PerceptionCache, Depends(perception_cache)]

# Path ids: a pattern (and so a length) on every one, so a malformed id is a 422 that says
# what an id looks like, never a file-name error (OSError) or a 500.
Id = Annotated[str, Path(pattern=ID_PATTERN, description="letters, digits, _ and -; 1-128")]
JobId = Annotated[
    str,
    Path(pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$", description="a training job id"),
]
Version = Annotated[str, Path(pattern=VERSION_PATTERN, description="a policy version")]
