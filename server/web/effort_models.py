"""Response models of ``/api/operators`` (the effort accounting, `demos_store.effort`)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

Timing = Literal["recording", "wall_time", "steps", "untimed"]


class OperatorEffortModel(BaseModel):
    operator: str = Field(description="the name episodes and claims were made under")
    demos_recorded: int = Field(description="vr and av demos stored, any status")
    demos_accepted: int
    demos_rejected: int
    demos_pending: int
    teleop_s: float = Field(description="seconds the operator drove while recording")
    fault_claims: int
    claim_s: float = Field(description="seconds fault claims were held, whatever their end")
    claim_to_accept_s: float = Field(description="seconds of the claims that ended resolved")
    faults_cleared: int = Field(description="resolved faults with this operator's claim or demo")
    human_s: float = Field(description="teleop outside faults + per fault max(claim, teleop)")
    accepted_per_hour: float | None = Field(description="accepted demos per human hour")
    timing: dict[Timing, int] = Field(description="demos per clock that timed them")
    first_at: float | None
    last_at: float | None


class VersionEffortModel(BaseModel):
    version: str
    method: str
    created_at: float = Field(description="unix seconds; the demo selection is replayed before")
    demos_from: Literal["recorded ids", "selection replayed", "no demos"]
    demos: int = Field(description="demos it trained on that this store holds")
    human_s: float = Field(description="human seconds those demos cost")
    new_demos: int = Field(description="of them, the ones its baseline did not train on")
    new_human_s: float
    operators: dict[str, float] = Field(description="human seconds of its demos per operator")
    success_rate: float | None = Field(description="inference success (0-1), None: never run")
    inference_episodes: int
    baseline_version: str | None = Field(description="nearest earlier version with inference")
    baseline_success_rate: float | None
    success_gain: float | None = Field(description="success_rate - baseline_success_rate")
    gain_per_human_hour: float | None = Field(description="success_gain / human hours")
    gain_per_new_human_hour: float | None = Field(description="success_gain / new human hours")
    missing_demos: int = Field(description="recorded ids this store does not hold")


class EffortTotalsModel(BaseModel):
    operators: int
    demos_recorded: int
    demos_accepted: int
    demos_rejected: int
    demos_pending: int
    teleop_s: float
    claim_s: float
    claim_to_accept_s: float
    human_s: float
    faults_cleared: int


class OperatorsReportModel(BaseModel):
    operators: list[OperatorEffortModel] = Field(description="most human time first")
    versions: list[VersionEffortModel] = Field(description="policy versions, oldest first")
    totals: EffortTotalsModel


class EpisodeEffortModel(BaseModel):
    id: str
    operator: str
    mode: str
    status: str
    fault_id: str | None
    n_steps: int
    teleop_s: float
    timing: Timing
    human_s: float = Field(description="teleop_s, or its share of the operator's fault time")
    created_at: float


class OperatorDetailModel(BaseModel):
    operator: OperatorEffortModel
    episodes: list[EpisodeEffortModel] = Field(description="the operator's demos, newest first")
    versions: list[VersionEffortModel] = Field(description="versions trained on their demos")
