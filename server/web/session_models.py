"""Pydantic models of the session routes: create, state, recording, teleop, scene geometry.

Shared rules (`Strict`, patterns, printable text) are `server.web.models`'.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from server.core.teleop import KEYMAP, MAX_COORDINATE_M, RECORD_KEY
from server.web.models import ID_PATTERN, PRINTABLE, Seed, Strict, Vec3, json_int, printable_text

MIN_QUATERNION = 1e-6  # the largest wxyz component must be over this (else: no rotation)


def _finite(values: list[float], n: int, what: str) -> list[float]:
    if len(values) != n:
        raise ValueError(f"{what} needs {n} numbers, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{what} must be finite numbers")
    return values


# -- sessions ---------------------------------------------------------------------------------
InputDevice = Literal["keyboard", "mouse", "webxr", "api"]


_GIVEN = {"not": {"type": "null"}}
SESSION_MODES = {  # the rules `Studio.create_session` enforces, for the OpenAPI
    "oneOf": [
        {
            "properties": {
                "mode": {"const": "vr"},
                "fault_id": {"type": "null"},
                "claim_token": {"type": "null"},
            }
        },
        {
            "properties": {"mode": {"const": "av"}},
            "anyOf": [
                {"required": ["fault_id"], "properties": {"fault_id": _GIVEN}},
                {"required": ["scene_id"], "properties": {"scene_id": _GIVEN}},
            ],
        },
    ]
}


class SessionCreate(Strict):
    """VR: a random twin scene (no fault); AV: a fault's scene (``fault_id``) or a scene."""

    model_config = ConfigDict(json_schema_extra=SESSION_MODES)

    mode: Literal["vr", "av"]
    operator: str = Field(min_length=1, max_length=128, json_schema_extra=PRINTABLE)
    input_device: InputDevice = "keyboard"
    seed: Seed | None = None
    fault_id: str | None = Field(default=None, pattern=ID_PATTERN)
    claim_token: str | None = Field(default=None, max_length=128)
    scene_id: str | None = Field(default=None, pattern=ID_PATTERN)
    close_with_tab: bool = Field(
        default=False,
        description="a session for a browser tab: closed once no viser tab or XR socket has "
        "shown it for the studio's grace period (a recording in progress is stored as pending)",
    )

    @field_validator("operator")
    @classmethod
    def _operator(cls, value: str) -> str:
        return printable_text(value, "operator")


class Pose(BaseModel):
    position: Vec3 = Field(  # metres, bin frame; `_position` checks it
        json_schema_extra={
            "minItems": 3,
            "maxItems": 3,
            "items": {"type": "number", "minimum": -MAX_COORDINATE_M, "maximum": MAX_COORDINATE_M},
        }
    )
    wxyz: list[float] = Field(  # a component over MIN_QUATERNION in size; `_wxyz` normalizes
        json_schema_extra={
            "minItems": 4,
            "maxItems": 4,
            "contains": {"not": {"minimum": -MIN_QUATERNION, "maximum": MIN_QUATERNION}},
        }
    )

    @field_validator("position")
    @classmethod
    def _position(cls, value: list[float]) -> list[float]:
        _finite(value, 3, "position")
        if max(abs(v) for v in value) > MAX_COORDINATE_M:
            raise ValueError(
                f"position must be within ±{MAX_COORDINATE_M:g} m of the bin (metres, bin frame)"
            )
        return value

    @field_validator("wxyz")
    @classmethod
    def _wxyz(cls, value: list[float]) -> list[float]:
        _finite(value, 4, "wxyz")
        peak = max(abs(v) for v in value)  # scale first: 1e308 squared would overflow
        if peak <= MIN_QUATERNION:
            raise ValueError(
                f"wxyz must be a non-zero quaternion (a component over {MIN_QUATERNION:g})"
            )
        scaled = [v / peak for v in value]
        norm = math.sqrt(sum(v * v for v in scaled))
        return [v / norm for v in scaled]


class TargetPose(Pose):
    """A pose in a request: its numbers as JSON numbers (no ``true`` for 1)."""

    model_config = ConfigDict(strict=True)


class ClearanceModel(BaseModel):
    """The nearest gap of the gripper (`server.core.episode_feedback.Clearance`)."""

    distance_m: float | None  # None: nothing within 3 cm; 0.0 when touching
    nearest: Literal["target", "part", "wall", "floor"] | None
    warning: bool  # nearer than 15 mm (5 mm for the target): a collision is one step away


class EpisodeFeedbackModel(BaseModel):
    """The episode as the operator sees it (`server.core.episode_feedback.EpisodeFeedback`)."""

    step: int
    max_steps: int
    robot_time_s: float
    distance_m: float  # TCP to the target's grasp area, true pose (what success judges)
    angle_deg: float
    position_tolerance_m: float
    angle_tolerance_deg: float
    in_tolerance: bool
    clearance: ClearanceModel
    outcome: Literal["success", "collision", "out_of_steps"] | None
    message: str  # "Success: ...", "Collision with ...", "Out of steps ..."; "" while it runs


class SessionStateModel(BaseModel):
    episode: int
    step: int
    reward: float
    return_: float = Field(alias="return")
    collision: str | None
    success: bool
    done: bool
    recording: Literal["idle", "recording", "review"]
    recorded_steps: int
    last_episode_id: str | None
    autopilot: dict[str, Any] | None = None  # `Autopilot` (routes/inference.py): who drives
    tcp: Pose
    feedback: EpisodeFeedbackModel | None = None

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class SessionModel(BaseModel):
    id: str
    mode: Literal["vr", "av"]
    operator: str
    input_device: str
    fault_id: str | None
    scene_id: str | None
    viser_url: str | None
    xr_url: str
    state: SessionStateModel
    clients: int = 0  # viser tabs and XR sockets showing it now
    close_with_tab: bool = False
    fault_taken_over_by: str | None = None  # an AV session whose fault someone took over


class SessionReset(Strict):
    seed: Seed | None = None


class RecordingCommand(Strict):
    action: Literal["start", "stop", "accept", "discard"]


MAX_EDIT_STEPS = 100_000  # far over any episode's max_steps: the take's own length is checked
EditCount = json_int(1, MAX_EDIT_STEPS)
EditIndex = json_int(0, MAX_EDIT_STEPS)


class RecordingUndo(Strict):
    """Undo the last ``steps`` steps of the recording in progress (at most what it has)."""

    steps: EditCount = 1


class RecordingTrim(Strict):
    """Keep steps [start, end) of the take; ``end`` past the take's length is a 422."""

    start: EditIndex
    end: EditCount


class DemoTrim(RecordingTrim):
    """``POST /api/demos/{id}/trim``: a pending demo's steps [start, end), by whom."""

    reviewer: str | None = Field(default=None, max_length=128, json_schema_extra=PRINTABLE)

    @field_validator("reviewer")
    @classmethod
    def _reviewer(cls, value: str | None) -> str | None:
        return None if value is None else printable_text(value, "reviewer")


def _exactly_one(*names: str) -> dict[str, Any]:
    """JSON Schema for "exactly one of these fields is given (not null)", for the OpenAPI."""
    return {
        "oneOf": [
            {
                "required": [name],
                "properties": {n: _GIVEN if n == name else {"type": "null"} for n in names},
            }
            for name in names
        ]
    }


TELEOP_KEYS = [k for key in (*KEYMAP, RECORD_KEY) for k in (key, key.lower())]


class Teleop(Strict):
    """Exactly one of ``key``, ``action`` or ``target``."""

    model_config = ConfigDict(json_schema_extra=_exactly_one("key", "action", "target"))

    key: str | None = Field(
        default=None, min_length=1, max_length=1, json_schema_extra={"enum": [*TELEOP_KEYS, None]}
    )
    action: list[float] | None = Field(  # the env's action space; `_action` checks it
        default=None,
        json_schema_extra={"minItems": 6, "maxItems": 6, "items": {"minimum": -1, "maximum": 1}},
    )
    target: TargetPose | None = None

    @field_validator("action")
    @classmethod
    def _action(cls, value: list[float] | None) -> list[float] | None:
        if value is None:
            return None
        _finite(value, 6, "action")
        if any(abs(v) > 1.0 for v in value):
            raise ValueError("action components must be within [-1, 1] (env action space)")
        return value

    def model_post_init(self, __context: Any) -> None:
        given = [n for n in ("key", "action", "target") if getattr(self, n) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of key, action or target")


# -- scene geometry ---------------------------------------------------------------------------
class Box(BaseModel):
    size: Vec3
    position: Vec3
    wxyz: list[float]


class Mesh(BaseModel):
    vertices: list[float]
    faces: list[int]


class PartGeometry(BaseModel):
    slot: int
    class_: str = Field(alias="class")
    target: bool
    position: Vec3
    wxyz: list[float]
    mesh: Mesh

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class GraspArea(BaseModel):
    position: Vec3
    wxyz: list[float]
    half_length: float


class Estimate(BaseModel):
    class_: str = Field(alias="class")
    confidence: float
    position: Vec3
    wxyz: list[float]

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class BinGeometry(BaseModel):
    boxes: list[Box]


class GripperGeometry(BaseModel):
    mesh: Mesh


class SceneGeometry(BaseModel):
    bin: BinGeometry
    parts: list[PartGeometry]
    grasp_area: GraspArea
    gripper: GripperGeometry
    tcp: Pose
    cloud_url: str | None
    estimates: list[Estimate]
