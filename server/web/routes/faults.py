"""``/api/faults``: the queue of failed grasps waiting for clearance demos."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends

from demos_store import ClaimError
from server.core.errors import Conflict
from server.core.inference import publish_fault
from server.core.team import discard_fault, take_over_fault
from server.core.views import fault_view
from server.web.auth import require_token
from server.web.models import (
    ClaimModel,
    ClaimRequest,
    DiscardRequest,
    FaultModel,
    FaultReport,
    ReleaseRequest,
    TakeoverModel,
    TakeoverRequest,
)
from server.web.openapi_docs import WRITE, errors
from server.web.routes import Id, StudioDep

router = APIRouter(prefix="/faults", tags=["faults"])
auth = [Depends(require_token)]


@router.post(
    "",
    status_code=201,
    response_model=FaultModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def report(studio: StudioDep, body: FaultReport):
    fault = studio.store.faults.report(**body.model_dump())
    publish_fault(studio, fault)  # the same JSON record as the inference runner's faults
    return fault_view(studio.store, fault)


@router.get("", response_model=list[FaultModel], responses=errors(422))
def list_faults(
    studio: StudioDep,
    status: Literal["open", "claimed", "resolved", "discarded"] | None = None,
):
    """Oldest first (the order operators work in)."""
    return [fault_view(studio.store, f) for f in studio.store.faults.list(status)]


@router.get("/{fault_id}", response_model=FaultModel, responses=errors(404, 422))
def get_fault(studio: StudioDep, fault_id: Id):
    return fault_view(studio.store, studio.store.faults.get(fault_id))


@router.post(
    "/{fault_id}/claim",
    response_model=ClaimModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def claim(studio: StudioDep, fault_id: Id, body: ClaimRequest):
    """409 naming the holder while someone else holds it (``/takeover`` takes it anyway);
    pass the token to ``POST /api/sessions`` (mode av)."""
    held = studio.store.faults.claim(fault_id, body.operator.strip())
    fault = studio.store.faults.get(fault_id)
    return {
        "token": held.token,
        "expires_at": held.expires_at,
        "fault": fault_view(studio.store, fault),
    }


@router.post(
    "/{fault_id}/release",
    response_model=FaultModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def release(studio: StudioDep, fault_id: Id, body: ReleaseRequest):
    """409 naming the holder for a token that does not hold the fault."""
    fault = studio.store.faults.get(fault_id)  # 404 first
    if fault.status != "claimed":
        raise Conflict(f"fault {fault_id} is {fault.status}, not claimed")
    try:
        released = studio.store.faults.release(body.token)
    except ClaimError:
        raise Conflict(
            f"fault {fault_id} is claimed by {fault.claimed_by}: that token does not hold it "
            "(taken over, or expired)"
        ) from None
    if released.id != fault_id:
        raise Conflict(f"that token holds fault {released.id}, not {fault_id}")
    return fault_view(studio.store, released)


@router.post(
    "/{fault_id}/discard",
    response_model=FaultModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def discard(studio: StudioDep, fault_id: Id, body: DiscardRequest):
    """A claimed fault only by its holder (``operator`` or ``token``): else 409 naming them."""
    by = (body.operator or "").strip()  # "": named nobody, which holds no fault
    fault = discard_fault(studio, fault_id, body.reason.strip(), by=by, token=body.token)
    return fault_view(studio.store, fault)


@router.post(
    "/{fault_id}/takeover",
    response_model=TakeoverModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def takeover(studio: StudioDep, fault_id: Id, body: TakeoverRequest):
    """Take a fault someone else holds (an open one is simply claimed). The previous holder's
    sessions are told and stop counting their demos for it (their accept answers 409)."""
    held = take_over_fault(studio, fault_id, body.operator.strip())
    return {
        "token": held.token,
        "expires_at": held.expires_at,
        "taken_from": held.taken_from,
        "fault": fault_view(studio.store, studio.store.faults.get(fault_id)),
    }
