"""``/api/scenes``: scene snapshots (uploads go through the perception pipeline)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Query, Response, UploadFile
from fastapi.concurrency import run_in_threadpool

from demos_store.episode import ID_RE
from server.core.errors import NotFound
from server.core.scan_perception import upload_scene
from server.core.scenes import check_scene, load_snapshot, parse_models, top_view_png
from server.core.views import scene_view
from server.web.auth import require_token
from server.web.models import SceneInfo
from server.web.openapi_docs import STORED, WRITE, errors
from server.web.routes import Id, PerceptionDep, StudioDep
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

router = APIRouter(prefix="/scenes", tags=["scenes"])
UPLOAD_HELP = ".ply/.pcd point cloud, 16-bit .png depth image, or a twin snapshot .npz"


@router.post(
    "",
    status_code=201,
    response_model=SceneInfo,
    dependencies=[Depends(require_token)],
    responses=errors(*WRITE, 409),
)
async def upload(
    studio: StudioDep,
    cache: PerceptionDep,
    file: Annotated[UploadFile, File(description=UPLOAD_HELP)],
    depth_scale: DepthScale = None,
    intrinsics: Intrinsics = None,
    model: Models = None,
    bin_mode: BinMode = "auto",
    bin_model: BinModel = None,
    roi: Roi = None,
    color: Color = None,
):
    """A scan through the perception pipeline (the CLI's estimator, the studio's cached
    models: `server.core.scan_perception`), rebuilt as a physics twin; or a snapshot as is."""
    scan = await read_scan(file, (*SCAN_SUFFIXES, ".npz"))
    options = await scan_options(
        scan,
        depth_scale=depth_scale,
        intrinsics=intrinsics,
        bin_mode=bin_mode,
        bin_model=bin_model,
        roi=roi,
        color=color,
    )
    models_dir = studio.data_dir / "models"
    models = parse_models(model or [], models_dir)
    store = studio.store
    if scan.suffix == ".npz":
        snapshot = await run_in_threadpool(load_snapshot, scan.data)  # SnapshotError → 422
        check_scene(snapshot)  # an unknown carrier / part / option → 422
        scene_id = store.put_scene(
            scan.data, {"source": "upload", "filename": scan.shown, "target": snapshot.target}
        )
    else:
        scene_id = await run_in_threadpool(
            upload_scene, cache, scan.data, f"upload{scan.suffix}", options, models, models_dir,
            store,
        )  # fmt: skip
    rows = {r["id"]: r for r in store.list_scenes()}
    return scene_view(rows[scene_id])


@router.get("", response_model=list[SceneInfo])
def list_scenes(studio: StudioDep):
    return [scene_view(r) for r in studio.store.list_scenes()]


@router.get("/{scene_id}", response_model=SceneInfo, responses=errors(404, 422))
def get_scene(studio: StudioDep, scene_id: Id):
    for row in studio.store.list_scenes():
        if row["id"] == scene_id:
            return scene_view(row)
    raise NotFound(f"no scene {scene_id!r}")


@router.get(
    "/{scene_id}/thumbnail.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}, **errors(404, 409, 422, *STORED)},
)
def thumbnail(
    studio: StudioDep,
    scene_id: Id,
    size: Annotated[int, Query(ge=32, le=1024, description="pixels")] = 256,
):
    if not ID_RE.match(scene_id):
        raise NotFound(f"no scene {scene_id!r}")
    cache = studio.data_dir / "thumbnails" / f"{scene_id}_{size}.png"
    if cache.is_file():
        return Response(cache.read_bytes(), media_type="image/png")
    blob, _ = studio.store.get_scene(scene_id)  # 404 for unknown ids
    png = top_view_png(load_snapshot(blob), size)
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_bytes(png)
    return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=3600"})
