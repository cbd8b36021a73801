"""``/api/scenes``: scene snapshots (uploads go through the perception pipeline)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, File, Form, Query, Response, UploadFile
from fastapi.concurrency import run_in_threadpool

from demos_store.episode import ID_RE
from server.core.errors import Invalid, NotFound
from server.core.scenes import (
    check_scene,
    load_container,
    load_models,
    load_snapshot,
    model_labels,
    parse_models,
    top_view_png,
)
from server.core.views import scene_view
from server.web.auth import require_token
from server.web.models import SceneInfo
from server.web.openapi_docs import STORED, WRITE, errors
from server.web.routes import Id, StudioDep
from twin.perception.generate import snapshot_from_files, store_snapshot
from twin.perception.pipeline import make_estimator
from twin.snapshot_check import check_snapshot

router = APIRouter(prefix="/scenes", tags=["scenes"])
CLOUD_SUFFIXES = (".ply", ".pcd", ".png", ".npz")
UPLOAD_HELP = ".ply/.pcd point cloud, 16-bit .png depth image, or a twin snapshot .npz"


def _intrinsics(text: str | None) -> tuple[float, float, float, float] | None:
    if not text:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or min(values[:2]) <= 0:
        raise Invalid(f"intrinsics must be 'fx,fy,cx,cy' with fx, fy > 0, got {text[:80]!r}")
    return values  # type: ignore[return-value]


def _perceive(data: bytes, filename: str, options: dict, models, models_dir, store):
    """Run the perception pipeline on an uploaded cloud / depth image; the new scene id.

    The estimator is the CLI's (`twin.perception.pipeline.make_estimator`): the bin found
    from its walls by default, a container mesh from the models folder, the RGB-D estimator
    when a colour image comes with a depth image."""
    kwargs: dict = {"filename": filename, "roi": options["roi"]}
    if filename.lower().endswith(".png"):
        kwargs.update(
            depth_bytes=data,
            depth_scale=options["depth_scale"],
            intrinsics=options["intrinsics"],
            color=options["color"],
        )
    else:
        kwargs.update(cloud_bytes=data)
        if options["intrinsics"] is not None:
            kwargs["intrinsics"] = options["intrinsics"]
    part_models = load_models(models, models_dir) if models else None
    if part_models:
        kwargs["models"] = part_models
    container = load_container(options["bin_model"], models_dir) if options["bin_model"] else None
    kwargs["estimator"] = make_estimator(
        options["bin_mode"], container, color=options["color"] is not None
    )
    snapshot = snapshot_from_files(**kwargs)  # PerceptionError → 422
    if part_models:
        snapshot.meta["perception"]["models"] = model_labels(part_models, models_dir)
    check_snapshot(snapshot)  # e.g. more part slots than a scene may hold → 422
    return store_snapshot(store, snapshot)


@router.post(
    "",
    status_code=201,
    response_model=SceneInfo,
    dependencies=[Depends(require_token)],
    responses=errors(*WRITE, 409),
)
async def upload(
    studio: StudioDep,
    file: Annotated[UploadFile, File(description=UPLOAD_HELP)],
    depth_scale: Annotated[float | None, Form(gt=0)] = None,
    intrinsics: Annotated[str | None, Form(description="fx,fy,cx,cy")] = None,
    model: Annotated[
        list[str] | None,
        Form(description="NAME=builtin or NAME=<file in <data-dir>/models/>, repeatable"),
    ] = None,
    bin_mode: Annotated[
        Literal["auto", "planes", "none"],
        Form(
            alias="bin",
            description="unknown container: auto (found from its walls), planes (the old "
            "large-plane removal), none",
        ),
    ] = "auto",
    bin_model: Annotated[
        str | None,
        Form(description="container mesh FILE[:unit] in <data-dir>/models/ (inner floor centre)"),
    ] = None,
    roi: Annotated[
        str | None,
        Form(description="crop: pixels u0,v0,u1,v1 or a camera-frame box x0,y0,z0,x1,y1,z1 (m)"),
    ] = None,
    color: Annotated[
        UploadFile | None,
        File(description="colour PNG/JPEG aligned with a depth PNG: splits touching parts"),
    ] = None,
):
    shown = "".join(c for c in Path(file.filename or "").name if c.isprintable())[:128]
    suffix = Path(shown).suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise Invalid(f"file {shown!r}: upload one of {', '.join(CLOUD_SUFFIXES)}")
    data = await file.read()
    if not data:
        raise Invalid("the uploaded file is empty")
    k = _intrinsics(intrinsics)
    colour = await color.read() if color is not None else None
    if colour is not None and (suffix != ".png" or not colour):
        raise Invalid("a colour image goes with a depth .png (aligned with it), and not empty")
    models_dir = studio.data_dir / "models"
    models = parse_models(model or [], models_dir)
    store = studio.store
    if suffix == ".npz":
        snapshot = await run_in_threadpool(load_snapshot, data)  # SnapshotError → 422
        check_scene(snapshot)  # an unknown carrier / part / option → 422
        scene_id = store.put_scene(
            data, {"source": "upload", "filename": shown, "target": snapshot.target}
        )
    else:
        name = f"upload{suffix}"
        options = {
            "depth_scale": depth_scale,
            "intrinsics": k,
            "bin_mode": bin_mode,
            "bin_model": bin_model,
            "roi": roi.strip() if roi and roi.strip() else None,
            "color": colour,
        }
        scene_id = await run_in_threadpool(
            _perceive, data, name, options, models, models_dir, store
        )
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
