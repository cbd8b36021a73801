"""``/api/train``: retraining jobs, run by the trainer service over Zenoh (docs/closed_loop.md).

``POST`` records the job in the data dir and asks the service to queue it: 202 with the job
once the service has it, 422 when the service refuses it (the reason in ``detail``), 503 when
no service is reachable. ``POST /{id}/cancel`` asks the service to cancel a queued or running
job: 200 with the record (``cancelled``), 404 unknown, 409 ended already, 503 no service.
``GET`` answers from the studio's records, kept live from the service's progress messages
(status, step of total, mean reward, success estimate, ETA). ``GET /methods`` lists the
methods a job may name (every config of this install's ``configs/``, with its one-line
description); any other method is a 422 naming them. ``GET /requirements?method=&selection=``
says what a method's demo selection needs and what the store has, before submit
(`server.core.train_check`); a request's ``selection`` becomes the job's demos there too.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.concurrency import run_in_threadpool

from server.core.train_check import methods, requirements, resolve_request
from server.web.auth import require_token
from server.web.openapi_docs import GATED, WRITE, errors
from server.web.routes import JobId, StudioDep
from server.web.train_models import (
    DemoSelectionName,
    MethodQuery,
    TrainJob,
    TrainMethod,
    TrainRequest,
    TrainRequirements,
)

router = APIRouter(prefix="/train", tags=["train"])


@router.post(
    "",
    status_code=202,
    response_model=TrainJob,
    dependencies=[Depends(require_token)],
    responses=errors(*WRITE, 409, 503),  # 422: unknown method, or the service refused it
)
def train(studio: StudioDep, body: TrainRequest):
    request = resolve_request(body.model_dump(exclude_none=True))
    request["source"] = {"studio": studio.api_url}
    return studio.submit_training(request)


@router.get("/methods", response_model=list[TrainMethod])
async def train_methods():
    """The methods a job may name, in the start page's order: the paper's (REF, RL-IL, RL)
    first, then the others by name, each with its config's one-line description."""
    return await run_in_threadpool(methods)


@router.get("/requirements", response_model=TrainRequirements, responses=errors(422))
async def train_requirements(
    studio: StudioDep,
    method: MethodQuery,
    selection: DemoSelectionName = "config",
):
    """Before submit: the demos `method` needs with `selection`, what the store has, and a
    sentence saying so (``ready`` false: a job would fail for want of demos)."""
    return await run_in_threadpool(requirements, studio.store, method, selection)


@router.get("", response_model=list[TrainJob])
def list_jobs(studio: StudioDep):
    return studio.jobs.list()


@router.get("/{job_id}", response_model=TrainJob, responses=errors(404, 422))
def get_job(studio: StudioDep, job_id: JobId):
    return studio.jobs.get(job_id)


@router.post(
    "/{job_id}/cancel",
    response_model=TrainJob,
    dependencies=[Depends(require_token)],
    responses=errors(*GATED, 404, 409, 422, 503),  # 409: ended already
)
def cancel_job(studio: StudioDep, job_id: JobId):
    """The service ends the job's worker (a queued job never starts); no policy comes of it."""
    return studio.cancel_training(job_id)
