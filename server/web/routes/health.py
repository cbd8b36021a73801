"""``GET /api/health``: is the studio up, where is viser, what is in the store."""

from __future__ import annotations

from fastapi import APIRouter

from server.core.studio import VERSION
from server.web.models import Health
from server.web.routes import StudioDep

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
def health(studio: StudioDep) -> Health:
    return Health(
        version=VERSION,
        viser_url=studio.viser_url(),
        sessions=len(studio.sessions),
        active_policy=studio.active_policy(),
        counts=studio.counts(),
    )
