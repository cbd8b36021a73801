"""``/api/demos``: recorded episodes (list, metadata, blob download, review, replay)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Response

from demos_store import EpisodeFilter
from server.core.episode_trim import trim_pending
from server.core.errors import Conflict
from server.core.team import check_review
from server.core.views import demo_view
from server.web.auth import require_token
from server.web.models import Accepted, DemoRecord, Replay, Review
from server.web.openapi_docs import WRITE, errors
from server.web.routes import Id, StudioDep
from server.web.session_models import DemoTrim

router = APIRouter(prefix="/demos", tags=["demos"])
auth = [Depends(require_token)]
MAX_OFFSET = 10**9  # SQLite's OFFSET is a 64-bit integer: a bigger one would overflow (a 500)


@router.get("", response_model=list[DemoRecord], responses=errors(422))
def list_demos(
    studio: StudioDep,
    mode: Literal["vr", "av", "rollout"] | None = None,
    status: Literal["pending", "accepted", "rejected"] | None = None,
    fault_id: Annotated[str | None, Query(max_length=128)] = None,
    input_device: Annotated[str | None, Query(max_length=64)] = None,
    operator: Annotated[str | None, Query(max_length=128)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
):
    """Newest first; ``operator``: who recorded them (the "My demos" page)."""
    flt = EpisodeFilter(
        mode=mode,
        status=status,
        fault_id=fault_id,
        input_device=input_device,
        operator=operator,
    )
    records = studio.store.list(flt, limit=limit, offset=offset, newest_first=True)
    return [demo_view(r) for r in records]


@router.get("/{demo_id}", response_model=DemoRecord, responses=errors(404, 422))
def get_demo(studio: StudioDep, demo_id: Id):
    return demo_view(studio.store.info(demo_id))


@router.get(
    "/{demo_id}/download",
    response_class=Response,
    responses={200: {"content": {"application/octet-stream": {}}}, **errors(404, 409, 422)},
)
def download(studio: StudioDep, demo_id: Id):
    blob = studio.store.get_bytes(demo_id)
    return Response(
        blob,
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'attachment; filename="{demo_id}.ep"'},
    )


def _review(studio, demo_id: str, status: str, body: Review | None) -> dict:
    record = studio.store.info(demo_id)
    if record.status == status:
        raise Conflict(f"demo {demo_id} is {status} already")
    reviewer = (body.reviewer if body and body.reviewer else None) or "reviewer"
    note = body.note if body else None
    # a demo of a fault someone holds is theirs to review: 409 naming them
    check_review(studio, demo_id, reviewer, "accept" if status == "accepted" else "reject")
    record = studio.store.set_status(demo_id, status, reviewer=reviewer, note=note)
    for session in list(studio.sessions.values()):
        session.reviewed_elsewhere(demo_id)
    studio.on_review(demo_id, status)
    return demo_view(record)


@router.post(
    "/{demo_id}/accept",
    response_model=DemoRecord,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def accept(studio: StudioDep, demo_id: Id, body: Review | None = None):
    return _review(studio, demo_id, "accepted", body)


@router.post(
    "/{demo_id}/reject",
    response_model=DemoRecord,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def reject(studio: StudioDep, demo_id: Id, body: Review | None = None):
    return _review(studio, demo_id, "rejected", body)


@router.post(
    "/{demo_id}/trim",
    response_model=DemoRecord,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def trim(studio: StudioDep, demo_id: Id, body: DemoTrim):
    """Replace a pending demo by its steps [start, end) under a new id (the answer's ``id``)."""
    check_review(studio, demo_id, body.reviewer or "reviewer", "trim")
    trimmed = trim_pending(studio.store, demo_id, body.start, body.end)
    for session in list(studio.sessions.values()):
        session.trimmed_elsewhere(demo_id, trimmed.id, trimmed.n_steps)
    return demo_view(studio.store.info(trimmed.id))


@router.post(
    "/{demo_id}/replay",
    status_code=202,
    response_model=Accepted,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def replay(studio: StudioDep, demo_id: Id, body: Replay | None = None):
    """Play the demo back in a session's viser tabs (every tab without ``session_id``)."""
    body = body or Replay()
    episode = studio.store.get(demo_id)
    if body.session_id is not None:
        studio.get_session(body.session_id)  # 404 for an unknown session
    if studio.viser is None:
        raise Conflict("viser is not running in this studio (started without --viser-port)")
    snapshot = studio.scene_snapshot(episode.scene_id) if episode.scene_id else None
    where = studio.viser.replay(episode, snapshot, body.session_id, speed=body.speed)
    return Accepted(status="replaying", detail=f"{len(episode.actions)} steps in {where}")
