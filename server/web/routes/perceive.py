"""``POST /api/perceive``: a scan's part estimates from the running studio, nothing stored.

The warm path of issue 18: `avstudio perceive --studio URL` sends its files here, so the CLI's
interpreter start and model building are paid once, by the studio; the models stay in the
app's `server.core.perception_cache.PerceptionCache`. Same form and checks as the scan upload
(`server.web.scan_form`), plus the CLI's ``min_confidence``, ``units`` and ``drop_invalid``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, File, Form, UploadFile
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from server.core.scan_perception import perceive_scan
from server.core.scenes import parse_models
from server.web.auth import require_token
from server.web.openapi_docs import errors
from server.web.routes import PerceptionDep, StudioDep
from server.web.scan_form import (
    SCAN_SUFFIXES,
    BinMode,
    BinModel,
    Color,
    DepthScale,
    Intrinsics,
    Models,
    Roi,
    read_scan,
    scan_options,
)

router = APIRouter(tags=["perception"])


class PartEstimate(BaseModel):
    part_class: str = Field(alias="class", description="the model's name")
    confidence: float
    rotation: list[list[float]]  # 3×3, model → camera
    translation: list[float]  # m, model → camera
    frame: str


class Perception(BaseModel):
    """What ``avstudio perceive --json`` prints (``n_points``, ``timings_s``, ``parts``), plus
    the estimator's total, the models used, and the request's own costs and cache counters."""

    n_points: int
    timings_s: dict[str, float]
    parts: list[PartEstimate]
    total_s: float
    estimator: str
    models: dict[str, str]
    server_s: dict[str, float]
    cache: dict[str, int]


@router.post(
    "/perceive",
    response_model=Perception,
    response_model_by_alias=True,
    dependencies=[Depends(require_token)],
    responses=errors(400, 401, 403, 413, 422),
)
async def perceive(
    studio: StudioDep,
    cache: PerceptionDep,
    file: Annotated[
        UploadFile, File(description=".ply/.pcd point cloud (camera frame) or 16-bit .png depth")
    ],
    depth_scale: DepthScale = None,
    intrinsics: Intrinsics = None,
    model: Models = None,
    bin_mode: BinMode = "auto",
    bin_model: BinModel = None,
    roi: Roi = None,
    color: Color = None,
    min_confidence: Annotated[
        float, Form(ge=0, le=1, description="report parts at least this confident")
    ] = 0.35,
    units: Annotated[
        Literal["m", "cm", "mm", "in"], Form(description="unit of a cloud file")
    ] = "m",
    drop_invalid: Annotated[bool, Form(description="drop NaN/inf points of a cloud")] = False,
) -> Any:
    """Detect known parts in a scan: class, confidence and pose (model → camera) per part.

    The CLI's estimator on the studio's cached models (built once, then reused: a warm call
    costs the estimation only). Nothing is stored; ``POST /api/scenes`` stores a scan as a
    scene. Models name built-in parts or files in ``<data-dir>/models/``.
    """
    scan = await read_scan(file, SCAN_SUFFIXES, what="send")
    options = await scan_options(
        scan,
        depth_scale=depth_scale,
        intrinsics=intrinsics,
        bin_mode=bin_mode,
        bin_model=bin_model,
        roi=roi,
        color=color,
        min_confidence=min_confidence,
        units=units,
        drop_invalid=drop_invalid,
    )
    models_dir = studio.data_dir / "models"
    models = parse_models(model or [], models_dir)
    return await run_in_threadpool(
        perceive_scan, cache, scan.data, f"scan{scan.suffix}", options, models, models_dir
    )
