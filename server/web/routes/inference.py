"""``/api/inference``: the active policy in the twin, failures → faults; session autopilot.

``POST /api/inference {"episodes": n, "seed": s?}`` or ``{"continuous": true}`` → 202 with a
run; ``GET /api/inference/{id}`` its progress; ``POST /api/inference/{id}/stop``;
``GET /api/inference/stats`` (JSON) and ``/stats.png`` (success per policy version).
``POST /api/sessions/{id}/autopilot {"on": bool}``: the policy drives a session (``on`` again
after a takeover hands back). See `server.core.inference` and `server.core.takeover`.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, model_validator

from server.core.inference_stats import stats_png
from server.core.takeover import engage
from server.web.auth import require_token, require_token_to_read
from server.web.models import DemoCount, Seed, Strict, json_int
from server.web.openapi_docs import GATED, WRITE, errors
from server.web.routes import Id, StudioDep

router = APIRouter(tags=["inference"])
auth = [Depends(require_token)]


class InferenceRequest(Strict):
    """Exactly one of ``episodes`` (on demand) or ``continuous: true``."""

    model_config = ConfigDict(  # the rule of `_one_kind`, for the OpenAPI
        json_schema_extra={
            "oneOf": [
                {
                    "required": ["episodes"],
                    "properties": {"episodes": {"type": "integer"}, "continuous": {"const": False}},
                },
                {
                    "required": ["continuous"],
                    "properties": {
                        "continuous": {"const": True},
                        "episodes": {"type": "null"},
                        "seed": {"type": "null"},
                    },
                },
            ]
        }
    )

    episodes: json_int(1, 10_000) | None = None
    seed: Seed | None = None
    continuous: bool = False
    perception: bool = True  # fault scenes as the twin camera sees them (cloud + estimates)
    required_demos: DemoCount = 10

    @model_validator(mode="after")
    def _one_kind(self):
        if self.continuous == (self.episodes is not None):
            raise ValueError('give either "episodes": n or "continuous": true')
        if self.continuous and self.seed is not None:
            raise ValueError("a continuous run draws its own seeds: drop seed")
        return self


class InferenceRunModel(BaseModel):
    id: str
    continuous: bool
    episodes: int | None
    seed: int | None
    perception: bool
    required_demos: int
    policy_version: str | None
    status: Literal["queued", "running", "done", "stopped", "failed", "interrupted"]
    done: int
    successes: int
    success_rate: float | None
    wilson_95: list[float]
    mean_length: float | None
    faults: list[str]
    versions: dict[str, int]
    error: str | None
    created_at: float
    started_at: float | None
    finished_at: float | None


class VersionStats(BaseModel):
    policy_version: str
    episodes: int
    successes: int
    success_rate: float
    wilson_95: list[float]
    mean_length: float
    mean_return: float
    faults: int
    first_at: float
    last_at: float


class AutopilotRequest(Strict):
    on: bool


class AutopilotModel(BaseModel):
    on: bool
    driver: Literal["policy", "operator"]
    policy_version: str | None
    pre_window: int
    takeovers: int
    handbacks: int


@router.post(
    "/inference",
    status_code=202,
    response_model=InferenceRunModel,
    dependencies=auth,
    responses=errors(*WRITE, 409),
)
def start_run(studio: StudioDep, body: InferenceRequest):
    """409 without an active policy, or while another continuous run is going."""
    run = studio.inference.submit(**body.model_dump())
    return run.view()


@router.get("/inference", response_model=list[InferenceRunModel])
def list_runs(studio: StudioDep):
    return [r.view() for r in studio.inference.list()]


@router.get("/inference/stats", response_model=list[VersionStats])
def stats(studio: StudioDep):
    """Per policy version, oldest first: every inference episode this studio ran."""
    return studio.inference.stats.per_version()


@router.get(
    "/inference/stats.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
async def stats_image(studio: StudioDep):
    png = await run_in_threadpool(stats_png, studio.inference.stats.per_version())
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})


@router.get("/inference/{run_id}", response_model=InferenceRunModel, responses=errors(404, 422))
def get_run(studio: StudioDep, run_id: Id):
    return studio.inference.get(run_id).view()


@router.post(
    "/inference/{run_id}/stop",
    response_model=InferenceRunModel,
    dependencies=auth,
    responses=errors(*GATED, 404, 409, 422),
)
def stop_run(studio: StudioDep, run_id: Id):
    """Stops after the episode under way (a queued run at once); 409 if it has finished."""
    return studio.inference.stop(run_id).view()


@router.get(
    "/sessions/{session_id}/autopilot",
    response_model=AutopilotModel,
    dependencies=[Depends(require_token_to_read)],  # a session's sub-resource: token holders
    responses=errors(401, 403, 404, 422),
)
def get_autopilot(studio: StudioDep, session_id: Id):
    return studio.get_session(session_id).autopilot_state()


@router.post(
    "/sessions/{session_id}/autopilot",
    response_model=AutopilotModel,
    dependencies=auth,
    responses=errors(*WRITE, 404, 409),
)
def set_autopilot(studio: StudioDep, session_id: Id, body: AutopilotRequest):
    """``on``: the active policy drives (again, after a takeover: hand back); ``off``: stop."""
    session = studio.get_session(session_id)
    if body.on:
        return engage(studio, session)
    return session.disengage_autopilot()
