"""The ``/api/train`` routes' models beyond `server.web.models`: the demo selection a request
may name, the job record's copy of it, the methods of ``GET /methods`` and the preflight answer
of ``GET /requirements``.

`TrainRequest` and `TrainJob` extend the base models of the same name (so the OpenAPI keeps
their names); `server.core.train_check` gives the selections their meaning.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Query
from pydantic import BaseModel, ConfigDict, Field, model_validator

from server.core.train_check import CONFIGS
from server.web import models
from trainer.methods import method_names

DemoSelectionName = Literal["config", "available", "accepted", "faults"]
# The OpenAPI's enum: the methods this install shipped when the studio started. The check itself
# (`server.core.train_check.check_method`) reads the folder on every request, with its own 422.
SHIPPED_METHODS = method_names(CONFIGS)
_METHOD: dict[str, Any] = {
    "min_length": 1,
    "max_length": 64,
    "description": "a method config's name, one of GET /api/train/methods; any other is a 422 "
    "naming them",
    # an empty enum is no valid schema: without configs the OpenAPI says only "a string"
    "json_schema_extra": {"enum": SHIPPED_METHODS} if SHIPPED_METHODS else None,
}
MethodQuery = Annotated[str, Query(**_METHOD)]


class TrainRequest(models.TrainRequest):
    """A job: ``demos`` (explicit parts) or a ``selection``, not both."""

    model_config = ConfigDict(  # the rule of `_demos_or_selection`, for the OpenAPI
        json_schema_extra={
            "not": {
                "required": ["demos", "selection"],
                "properties": {"demos": {"type": "array"}, "selection": {"type": "string"}},
            }
        }
    )

    method: str = Field(**_METHOD)
    selection: DemoSelectionName | None = Field(
        default=None,
        description="config: the method's parts in full; available: its parts, whatever the "
        "store has; accepted: every accepted demo; faults: every accepted AV fault demo",
    )

    @model_validator(mode="after")
    def _demos_or_selection(self):
        if self.demos is not None and self.selection is not None:
            raise ValueError("give either demos (explicit parts) or selection, not both")
        return self


class TrainJob(models.TrainJob):
    selection: str | None = None  # the request's selection (None: the method's own)
    strict_demos: bool = True  # False: the job takes what the store has


class TrainMethod(BaseModel):
    """A method a job may name: a config of this install's ``configs/`` folder."""

    name: str  # what ``POST /api/train`` takes as ``method``
    description: str  # the config's one line, e.g. "PPO + BC + GAIL on 350 accepted VR demos"
    trainer_type: str  # ppo or sac


class RequirementPart(BaseModel):
    mode: str
    status: str
    fault: bool | None
    limit: int | None  # None: every matching demo
    have: int
    missing: int
    label: str  # e.g. "accepted random-scene VR demos"


class TrainRequirements(BaseModel):
    """What a method's demo selection needs from the studio's store, and what it has."""

    method: str
    selection: str
    uses_demos: bool
    strict: bool
    ready: bool  # false: a job would fail for want of demos
    total: int
    message: str
    parts: list[RequirementPart]
