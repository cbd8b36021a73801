"""``/api/operators``: human effort per operator and per policy version (issue 16)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Annotated

from fastapi import APIRouter, Path
from starlette.concurrency import run_in_threadpool

from server.core.effort import studio_effort
from server.core.errors import NotFound
from server.web.effort_models import OperatorDetailModel, OperatorsReportModel
from server.web.openapi_docs import errors
from server.web.routes import StudioDep

router = APIRouter(prefix="/operators", tags=["operators"])
Operator = Annotated[str, Path(min_length=1, max_length=128, description="an operator name")]


@router.get("", response_model=OperatorsReportModel)
async def operators(studio: StudioDep):
    """Every operator's demos, time and faults, and what each policy version gained per
    human hour (docs/server.md, "Effort accounting"); computed on each call."""
    report = await run_in_threadpool(studio_effort, studio)
    return report.as_dict()


@router.get("/{operator}", response_model=OperatorDetailModel, responses=errors(404, 422))
async def operator_detail(studio: StudioDep, operator: Operator):
    """One operator's row, their demos with what each cost, and the versions trained on them."""
    report = await run_in_threadpool(studio_effort, studio)
    row = next((o for o in report.operators if o.operator == operator), None)
    if row is None:
        raise NotFound(f"no operator {operator!r} has recorded a demo or claimed a fault")
    episodes = [asdict(e) for e in reversed(report.episodes) if e.operator == operator]
    versions = [v.as_dict() for v in report.versions if operator in v.operators]
    return {"operator": row.as_dict(), "episodes": episodes, "versions": versions}
