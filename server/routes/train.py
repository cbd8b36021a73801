"""``/api/train``: queue a retraining job (the trainer service runs it)."""

from __future__ import annotations

import json

from fastapi import APIRouter, Depends

from server.auth import require_token
from server.models import TrainJob, TrainRequest
from server.routes import StudioDep

router = APIRouter(prefix="/train", tags=["train"])


@router.post("", status_code=202, response_model=TrainJob, dependencies=[Depends(require_token)])
def train(studio: StudioDep, body: TrainRequest):
    job = studio.jobs.create(body.method, body.steps, body.seed)
    studio.publish_json(f"train/jobs/{job['job_id']}", json.dumps(job).encode())
    return job


@router.get("", response_model=list[TrainJob])
def list_jobs(studio: StudioDep):
    return studio.jobs.list()


@router.get("/{job_id}", response_model=TrainJob)
def get_job(studio: StudioDep, job_id: str):
    return studio.jobs.get(job_id)
