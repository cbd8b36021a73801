"""Pydantic models of every REST request and response (the contract in docs/api.md).

Requests forbid unknown fields, so a typo in a body is a 422 that names the field instead of
a silently ignored option.
"""

from __future__ import annotations

import unicodedata
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator

ID_PATTERN = r"^[A-Za-z0-9_-]{1,128}$"
VERSION_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$"  # policy versions (may hold dots)
Vec3 = list[float]
# Characters no name or note may hold: line breaks, bidi overrides/isolates (they reorder what a
# reviewer reads), and the zero-width ones (fine inside a word, but not a name on their own).
_BIDI = frozenset("\u061c\u200e\u200f\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")
_INVISIBLE = frozenset("\u200b\u200c\u200d\u2060\ufeff\u00ad\u180e")


def _json_int(value: Any) -> Any:
    """JSON's integers (``3``, and ``3.0`` as JSON Schema counts it), never ``true`` or ``"3"``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError("Input should be a valid integer")
    return value


def json_int(ge: int, le: int) -> Any:
    """An integer field of a request body within ``[ge, le]``: ``3`` or ``3.0``, not ``true``.

    `Strict` models are strict (no coercion), but JSON Schema counts ``3.0`` as an integer; the
    bounds sit before the check so that the OpenAPI shows them as minimum/maximum.
    """
    return Annotated[int, Field(strict=False, ge=ge, le=le), BeforeValidator(_json_int)]


Seed = json_int(0, 2**31 - 1)
Count = json_int(1, 10**9)
DemoCount = json_int(1, 1000)


class Strict(BaseModel):
    """A request body: unknown fields refused, and no type coercion (``0`` is not ``false``,
    ``false`` is not ``0``, ``"1"`` is not ``1``), so what passes is what the OpenAPI says."""

    model_config = ConfigDict(extra="forbid", strict=True)


def printable_text(value: str, what: str) -> str:
    """``value`` stripped, or ValueError: printable text only, something visible in it.

    Refused: control characters (NUL, newlines, tabs, ESC …), line/paragraph separators,
    surrogates and private-use characters, bidi overrides and isolates (U+202A–U+202E,
    U+2066–U+2069, LRM/RLM/ALM), and a value that is only whitespace or zero-width characters.
    """
    for ch in value:
        category = unicodedata.category(ch)
        if category in ("Cc", "Zl", "Zp", "Cs", "Co", "Cn") or ch in _BIDI:
            raise ValueError(f"{what} must be printable text (no U+{ord(ch):04X})")
    text = value.strip()
    if not any(not ch.isspace() and ch not in _INVISIBLE for ch in text):
        raise ValueError(f"{what} must not be blank")
    return text


PRINTABLE = {  # the OpenAPI's name for what `printable_text` accepts
    "format": "printable-text",
    "description": "printable text with something visible in it (no control, line separator, "
    "surrogate, private-use, unassigned or bidi-control characters)",
}


# -- errors (every 4xx; server/web/openapi_docs.py documents them on each route) ------------------
class ErrorResponse(BaseModel):
    """Every error answer of this API: one line a person can act on."""

    detail: str


class FieldError(BaseModel):
    """One failing field of a request (``loc`` as strings: ``["body", "operator"]``)."""

    loc: list[str]
    msg: str
    type: str


class ValidationErrorResponse(ErrorResponse):
    """A 422: ``detail`` sums up the failing fields; ``errors`` lists them when the request
    failed validation (a 422 raised from a typed error has ``detail`` only)."""

    errors: list[FieldError] | None = None


# -- health -----------------------------------------------------------------------------------
class Counts(BaseModel):
    demos: int
    faults_open: int
    faults_claimed: int = 0  # active too: someone holds them


class Health(BaseModel):
    status: Literal["ok"] = "ok"
    version: str
    viser_url: str | None
    sessions: int
    active_policy: str | None
    counts: Counts


# -- demos ------------------------------------------------------------------------------------
class DemoRecord(BaseModel):
    id: str
    mode: str
    status: str
    scene_id: str | None
    fault_id: str | None
    operator: str
    input_device: str
    policy_version: str | None
    success: bool
    return_: float = Field(alias="return")
    n_steps: int
    duration: float
    created_at: float
    stored_at: float
    size: int
    reviewer: str | None
    reviewed_at: float | None
    review_note: str | None
    download_url: str

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class Review(Strict):
    reviewer: str | None = Field(default=None, max_length=128, json_schema_extra=PRINTABLE)
    note: str | None = Field(default=None, max_length=256, json_schema_extra=PRINTABLE)

    @field_validator("reviewer", "note")
    @classmethod
    def _text(cls, value: str | None, info) -> str | None:
        return None if value is None else printable_text(value, info.field_name)


class Replay(Strict):
    session_id: str | None = Field(default=None, pattern=ID_PATTERN)
    speed: float = Field(default=1.0, gt=0.0, le=20.0)


class Accepted(BaseModel):
    status: str
    detail: str


# -- scenes -----------------------------------------------------------------------------------
class SceneInfo(BaseModel):
    scene_id: str
    meta: dict[str, Any]
    created_at: float | None = None
    thumbnail_url: str


# -- faults -----------------------------------------------------------------------------------
class FaultReport(Strict):
    scene_id: str = Field(pattern=ID_PATTERN)
    policy_version: str | None = Field(default=None, max_length=256, json_schema_extra=PRINTABLE)
    rollout_episode_id: str | None = Field(default=None, pattern=ID_PATTERN)
    required_demos: DemoCount = 10

    @field_validator("policy_version")
    @classmethod
    def _version(cls, value: str | None) -> str | None:
        return None if value is None else printable_text(value, "policy_version")


class FaultModel(BaseModel):
    id: str
    status: str
    created_at: float
    age_s: float
    policy_version: str | None
    scene_id: str | None
    rollout_episode_id: str | None
    required_demos: int
    accepted_demos: int
    pending_demos: int
    claimed_by: str | None
    claim_expires_at: float | None
    discard_reason: str | None
    thumbnail_url: str | None


class ClaimRequest(Strict):
    operator: str = Field(min_length=1, max_length=128, json_schema_extra=PRINTABLE)

    @field_validator("operator")
    @classmethod
    def _operator(cls, value: str) -> str:
        return printable_text(value, "operator")


class ClaimModel(BaseModel):
    token: str
    expires_at: float
    fault: FaultModel


class ReleaseRequest(Strict):
    token: str = Field(min_length=1, max_length=128)


class DiscardRequest(Strict):
    """A claimed fault is its holder's: name yourself (``operator``) or pass the claim
    ``token``; anyone else gets 409 naming the holder."""

    reason: str = Field(min_length=1, max_length=512, json_schema_extra=PRINTABLE)
    operator: str | None = Field(default=None, max_length=128, json_schema_extra=PRINTABLE)
    token: str | None = Field(default=None, min_length=1, max_length=128)

    @field_validator("reason", "operator")
    @classmethod
    def _text(cls, value: str | None, info) -> str | None:
        return None if value is None else printable_text(value, info.field_name)


class TakeoverRequest(ClaimRequest):
    """Who takes the fault over (its holder's sessions are told)."""


class TakeoverModel(ClaimModel):
    taken_from: str | None  # the previous holder (None: the fault was open)


class LoginRequest(Strict):
    """Who signs in: the viser tabs this browser opens record under this operator."""

    operator: str | None = Field(default=None, max_length=128, json_schema_extra=PRINTABLE)

    @field_validator("operator")
    @classmethod
    def _operator(cls, value: str | None) -> str | None:
        return None if value is None else printable_text(value, "operator").strip() or None


# -- training and policies --------------------------------------------------------------------
class DemoSelectionModel(Strict):
    """Which stored demos a job trains on (replaces its config's selection)."""

    mode: Literal["vr", "av", "rollout"]
    status: Literal["pending", "accepted", "rejected"] = "accepted"
    fault: bool | None = None
    limit: Count | None = None


class TrainRequest(Strict):
    method: str  # its documented field: `server.web.train_models.TrainRequest`
    steps: Count | None = None
    seed: Seed | None = None
    overrides: dict[str, Any] = Field(
        default_factory=dict, description="dotted config keys, e.g. {'env.n_envs': 4}"
    )
    demos: list[DemoSelectionModel] | None = Field(
        default=None, description="replaces the method config's demo selection"
    )


class TrainProgress(BaseModel):
    step: int | None = 0
    total: int | None = None
    mean_reward: float | None = None
    success: float | None = None
    eta_s: float | None = None
    fps: float | None = None


class TrainJob(BaseModel):
    job_id: str
    status: Literal["submitting", "queued", "running", "done", "failed", "cancelled"]
    method: str | None = None
    steps: int | None = None
    seed: int | None = None
    overrides: dict[str, Any] = Field(default_factory=dict)
    demos: list[dict[str, Any]] | None = None
    created_at: float | None = None
    updated_at: float | None = None
    progress: TrainProgress = Field(default_factory=TrainProgress)
    policy_version: str | None = None
    error: str | None = None
    message: str | None = None
    attempt: int = 0
    service_unreachable_since: float | None = None  # unix time its trainer service went


class PolicyModel(BaseModel):
    version: str
    method: str
    created_at: str
    metrics: dict[str, Any]
    active: bool
