"""``/api/sessions``: operator sessions (VR: a random twin scene, AV: a fault's snapshot)."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Response
from fastapi.concurrency import run_in_threadpool

from server.core.errors import Conflict, Invalid, NotFound
from server.core.geometry import cloud_points, quat_matrix
from server.core.teleop import RECORD_KEY, TeleopError
from server.core.views import session_view
from server.web.auth import require_token, require_token_to_read
from server.web.openapi_docs import GATED, WRITE, errors
from server.web.routes import Id, StudioDep
from server.web.session_models import (
    RecordingCommand,
    RecordingTrim,
    RecordingUndo,
    SceneGeometry,
    SessionCreate,
    SessionModel,
    SessionReset,
    Teleop,
)

router = APIRouter(prefix="/sessions", tags=["sessions"])
auth = [Depends(require_token)]
read_auth = [Depends(require_token_to_read)]  # session ids are capabilities
TELEOP_TIMEOUT_S = 5.0


@router.post(
    "",
    status_code=201,
    response_model=SessionModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def create_session(studio: StudioDep, body: SessionCreate):
    session = studio.create_session(**body.model_dump())
    return session_view(studio, session)


@router.get(
    "", response_model=list[SessionModel], dependencies=read_auth, responses=errors(401, 403)
)
def list_sessions(studio: StudioDep):
    return [session_view(studio, s) for s in list(studio.sessions.values())]


@router.get(
    "/{session_id}",
    response_model=SessionModel,
    dependencies=read_auth,
    responses=errors(401, 403, 404, 422),
)
def get_session(studio: StudioDep, session_id: Id):
    return session_view(studio, studio.get_session(session_id))


@router.delete(
    "/{session_id}", status_code=204, dependencies=auth, responses=errors(*GATED, 404, 422)
)
def close_session(studio: StudioDep, session_id: Id):
    studio.close_session(session_id)
    return Response(status_code=204)


@router.post(
    "/{session_id}/reset",
    response_model=SessionModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def reset_session(studio: StudioDep, session_id: Id, body: SessionReset | None = None):
    session = studio.get_session(session_id)
    session.reset(body.seed if body else None)
    return session_view(studio, session)


@router.post(
    "/{session_id}/recording",
    response_model=SessionModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def recording(studio: StudioDep, session_id: Id, body: RecordingCommand):
    session = studio.get_session(session_id)
    session.recording_command(body.action)
    return session_view(studio, session)


@router.post(
    "/{session_id}/recording/undo",
    response_model=SessionModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def undo(studio: StudioDep, session_id: Id, body: RecordingUndo | None = None):
    """The twin goes back ``steps`` steps (default 1) and the recording drops them."""
    session = studio.get_session(session_id)
    session.undo(body.steps if body else 1)
    return session_view(studio, session)


@router.post(
    "/{session_id}/recording/rerecord",
    response_model=SessionModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def rerecord(studio: StudioDep, session_id: Id):
    """Throw the take away (a stored pending one is rejected) and record again from the start."""
    session = studio.get_session(session_id)
    session.rerecord()
    return session_view(studio, session)


@router.post(
    "/{session_id}/recording/trim",
    response_model=SessionModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def trim(studio: StudioDep, session_id: Id, body: RecordingTrim):
    """Keep steps [start, end) of the take (in review: a new pending episode replaces it)."""
    session = studio.get_session(session_id)
    session.trim(body.start, body.end)
    return session_view(studio, session)


@router.post(
    "/{session_id}/teleop",
    response_model=SessionModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
async def teleop(studio: StudioDep, session_id: Id, body: Teleop):
    """One input; answers with the state after the control tick that applied it."""
    session = studio.get_session(session_id)
    source = session.input_device
    try:
        if body.key is not None:
            if body.key.upper() == RECORD_KEY:
                await run_in_threadpool(session.toggle_recording, None)
                return session_view(studio, session)
            future = session.submit_key(body.key, "keyboard")
        elif body.action is not None:
            future = session.submit_action(body.action, source)
        else:
            rot = quat_matrix(body.target.wxyz)
            future = session.set_target(body.target.position, rot, source)
    except TeleopError as exc:
        raise Invalid(str(exc)) from None
    try:
        await asyncio.wait_for(asyncio.wrap_future(future), TELEOP_TIMEOUT_S)
    except TimeoutError:
        raise Conflict("the session did not step in time (is it closing?)") from None
    return session_view(studio, session)


@router.get(
    "/{session_id}/scene",
    response_model=SceneGeometry,
    dependencies=read_auth,
    responses=errors(401, 403, 404, 422),
)
def scene(studio: StudioDep, session_id: Id):
    session = studio.get_session(session_id)
    cloud_url = f"/api/sessions/{session_id}/cloud"
    return session.scene_geometry(cloud_url)


@router.get(
    "/{session_id}/cloud",
    response_class=Response,
    dependencies=read_auth,
    responses={200: {"content": {"application/octet-stream": {}}}, **errors(401, 403, 404, 422)},
)
def cloud(studio: StudioDep, session_id: Id):
    """The AV point cloud: float32 little-endian N×3 in the world frame."""
    session = studio.get_session(session_id)
    points = cloud_points(session.scene_snapshot)
    if points is None:
        raise NotFound(f"session {session_id} has no point cloud ({session.mode} scene)")
    return Response(
        points.tobytes(),
        media_type="application/octet-stream",
        headers={"X-Points": str(len(points))},
    )
