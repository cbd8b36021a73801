"""``/api/train``: retraining jobs, run by the trainer service over Zenoh (docs/closed_loop.md).

``POST`` records the job in the data dir and asks the service to queue it: 202 with the job
once the service has it, 422 when the service refuses it (the reason in ``detail``), 503 when
no service is reachable. ``POST /{id}/cancel`` asks the service to cancel a queued or running
job: 200 with the record (``cancelled``), 404 unknown, 409 ended already, 503 no service.
``GET`` answers from the studio's records, kept live from the service's progress messages
(status, step of total, mean reward, success estimate, ETA).
"""

from __future__ import annotations

from fastapi import APIRouter, Depends

from server.web.auth import require_token
from server.web.models import TrainJob, TrainRequest
from server.web.openapi_docs import GATED, WRITE, errors
from server.web.routes import JobId, StudioDep

router = APIRouter(prefix="/train", tags=["train"])


@router.post(
    "",
    status_code=202,
    response_model=TrainJob,
    dependencies=[Depends(require_token)],
    responses=errors(*WRITE, 409, 503),  # 422: the service refused it, with its reason
)
def train(studio: StudioDep, body: TrainRequest):
    request = body.model_dump(exclude_none=True)
    request["source"] = {"studio": studio.api_url}
    return studio.submit_training(request)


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
