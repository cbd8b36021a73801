"""Stored scenes as twin envs: load a snapshot, build the env it fits, draw a top view.

A scene in the store is a twin ``Snapshot`` blob (from the twin itself, or from the perception
pipeline, which adds the point cloud and pose estimates). :func:`env_for_snapshot` builds an
env with the snapshot's own part slots and options, so restoring it rebuilds exactly that
scene.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from server.errors import Invalid
from twin.env import BinPickingEnv
from twin.env_config import EnvConfig
from twin.klt import KLT_4147, KLT_6429
from twin.parts import resolve_part
from twin.rotations import quat_to_mat
from twin.scene import SceneConfig
from twin.snapshot import Snapshot

CARRIERS = {KLT_4147.name: KLT_4147, KLT_6429.name: KLT_6429}


def load_snapshot(blob: bytes) -> Snapshot:
    return Snapshot.from_bytes(blob)


def env_config_for(snapshot: Snapshot, **overrides: Any) -> EnvConfig:
    cfg = dict(snapshot.config)
    scene = cfg.pop("scene", {}) or {}
    carrier = CARRIERS.get(scene.get("carrier", KLT_4147.name))
    if carrier is None:
        raise Invalid(f"scene uses carrier {scene.get('carrier')!r}, which this studio lacks")
    parts = tuple(scene.get("parts") or ())
    if not parts:
        raise Invalid("scene snapshot names no part slots")
    for name in parts:
        resolve_part(name)  # PartError (422) names the known parts
    cfg["fill_cache_dir"] = "default"
    known = set(EnvConfig.__dataclass_fields__)
    options = {k: v for k, v in cfg.items() if k in known}
    options.update(overrides)
    return EnvConfig(
        scene=SceneConfig(parts=parts, carrier=carrier, friction=scene.get("friction", 0.6)),
        **options,
    )


def env_for_snapshot(snapshot: Snapshot, **overrides: Any) -> BinPickingEnv:
    return BinPickingEnv(env_config_for(snapshot, **overrides))


def top_view_png(snapshot: Snapshot, size: int = 256) -> bytes:
    """A top view of the bin: walls, parts (target in orange), the point cloud if any.

    Uses the perception engineer's ``twin.perception.thumbnail.top_view_png`` when present.
    """
    try:
        from twin.perception.thumbnail import top_view_png as perception_view
    except ImportError:
        perception_view = None
    if perception_view is not None:
        return perception_view(snapshot, size)
    return _draw_top_view(snapshot, size)


def _draw_top_view(snapshot: Snapshot, size: int) -> bytes:
    from PIL import Image, ImageDraw

    scene = snapshot.config.get("scene", {})
    carrier = CARRIERS.get(scene.get("carrier"), KLT_4147)
    ox, oy = carrier.outer_length / 2, carrier.outer_width / 2
    margin = 0.01
    scale = (size - 8) / (2 * (max(ox, oy) + margin))
    img = Image.new("RGB", (size, size), (36, 38, 42))
    draw = ImageDraw.Draw(img)

    def px(x: float, y: float) -> tuple[float, float]:
        return size / 2 + x * scale, size / 2 - y * scale

    draw.rectangle([*px(-ox, oy), *px(ox, -oy)], fill=(41, 82, 158))
    hx, hy = carrier.half_inner
    draw.rectangle([*px(-hx, hy), *px(hx, -hy)], fill=(70, 72, 78))
    cloud = None
    for name in ("points", "cloud", "point_cloud"):
        if name in snapshot.arrays:
            cloud = np.asarray(snapshot.arrays[name])[:, :3]
            break
    if cloud is not None and len(cloud):
        pick = cloud[:: max(1, len(cloud) // 4000)]
        for x, y in pick[:, :2]:
            draw.point(px(float(x), float(y)), fill=(120, 200, 140))
    parts = list(scene.get("parts") or ())
    order = np.argsort(snapshot.fill_qpos[:, 2])  # lower parts first
    for slot in order:
        if slot >= len(parts) or not snapshot.fill_in_bin[slot]:
            continue
        spec = resolve_part(parts[slot])
        mesh = spec.mesh()
        qpos = snapshot.fill_qpos[slot]
        verts = np.asarray(mesh.vertices) @ quat_to_mat(qpos[3:]).T + qpos[:3]
        colour = (240, 140, 40) if slot == snapshot.target else (185, 188, 196)
        for face in mesh.faces[:: max(1, len(mesh.faces) // 400)]:
            draw.polygon([px(*verts[i, :2]) for i in face], fill=colour)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()
