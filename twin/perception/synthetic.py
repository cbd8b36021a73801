"""The twin's synthetic scenes written as a BOP-format dataset (an adapter: it runs the twin).

One image per scene: the virtual sensor's depth (16-bit PNG, 0.1 mm units), its camera, the
true poses of the parts in the bin, their visible fractions, and the part models as PLY in
millimetres with ``models_info.json`` (diameter, symmetries). The same evaluator
(:mod:`twin.perception.evaluate`) then scores twin sets and real ones.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from twin.perception.bop import camera_entry, gt_entry, model_info, write_json
from twin.perception.frames import scene_models
from twin.perception.io import save_depth_png
from twin.sensor import DepthFrame, VirtualSensor

DEPTH_SCALE_M = 0.0001  # 0.1 mm per PNG unit


def write_models(out: Path, models) -> dict[str, int]:
    """models/obj_NNNNNN.ply (mm) + models_info.json; {model name: obj_id}."""
    ids, info = {}, {}
    for i, model in enumerate(models, start=1):
        mesh = model.mesh.copy()
        mesh.apply_scale(1000.0)
        (out / "models").mkdir(parents=True, exist_ok=True)
        mesh.export(out / "models" / f"obj_{i:06d}.ply")
        info[str(i)] = {
            **model_info(model.diameter, model.points, model.symmetry),
            "name": model.name,
        }
        ids[model.name] = i
    write_json(out / "models" / "models_info.json", info)
    return ids


def write_frame(
    scene_dir: Path, im_id: int, frame: DepthFrame, ids: dict[str, int], rgb=None
) -> None:
    """One image of a scene: depth (and colour), camera, ground truth, visible fractions."""
    from PIL import Image

    (scene_dir / "depth").mkdir(parents=True, exist_ok=True)
    (scene_dir / "depth" / f"{im_id:06d}.png").write_bytes(
        save_depth_png(frame.depth, DEPTH_SCALE_M)
    )
    if rgb is not None:
        (scene_dir / "rgb").mkdir(parents=True, exist_ok=True)
        Image.fromarray(rgb).save(scene_dir / "rgb" / f"{im_id:06d}.png")
    cam = frame.camera
    to_cam = np.linalg.inv(cam.pose)
    gt, info = [], []
    for k, name in enumerate(frame.part_names):
        if not frame.in_bin[k]:
            continue
        gt.append(gt_entry(ids[name], to_cam @ frame.part_poses[k]))
        info.append({"visib_fract": round(float(frame.visible_fraction[k]), 4)})
    for fname, data in (
        ("scene_camera.json", {str(im_id): camera_entry(cam.matrix, DEPTH_SCALE_M)}),
        ("scene_gt.json", {str(im_id): gt}),
        ("scene_gt_info.json", {str(im_id): info}),
    ):
        write_json(scene_dir / fname, data)


def write_twin_set(
    out: str | Path,
    envs: list,
    n_scenes: int,
    *,
    sensor_for: Callable | None = None,
    seed: int = 0,
) -> Path:
    """``n_scenes`` seeded fills, alternating over ``envs``, as ``out/test/NNNNNN``.

    ``sensor_for(env) -> sensor`` builds each env's sensor (default: :class:`VirtualSensor`);
    a sensor whose ``capture`` returns (frame, rgb) writes colour too.
    """
    out = Path(out)
    models, seen = [], set()
    for env in envs:
        for m in scene_models(env.unwrapped.scene):
            if m.name not in seen:
                seen.add(m.name)
                models.append(m)
    ids = write_models(out, models)
    sensors = [(sensor_for or (lambda e: VirtualSensor(e.unwrapped.scene)))(env) for env in envs]
    for i in range(n_scenes):
        env, sensor = envs[i % len(envs)], sensors[i % len(envs)]
        env.reset(seed=seed + i, options={"fill_index": seed + i})
        captured = sensor.capture(env.unwrapped.data, seed=seed + i)
        frame, rgb = captured if isinstance(captured, tuple) else (captured, None)
        write_frame(out / "test" / f"{i:06d}", 0, frame, ids, rgb)
    return out


def write_packed_set(out: str | Path, n_scenes: int, *, seed: int = 0, rolled: float = 0.0) -> Path:
    """The "packed boxes in a foreign tote" set: structured-light depth + colour, BOP format.

    Part colours vary per scene (each box gets its own shade), so colour separates touching
    boxes of one size as it does on real products; the tote's dark floor returns no depth.
    ``rolled``: the share of near-square boxes on their other long side (see
    :meth:`PackedScene.pack`).
    """
    from twin.perception.packed import PackedScene
    from twin.perception.structured_light import StructuredLight, StructuredLightSensor

    out = Path(out)
    packed = PackedScene.build()
    models = scene_models(packed.scene)
    ids = write_models(out, models)
    _write_tote(out, packed.scene.config.carrier)
    for i in range(n_scenes):
        rng = np.random.default_rng(10_000 + seed + i)
        packed.pack(seed + i, rolled=rolled)
        colours = {}
        for slot, spec in enumerate(packed.scene.specs):
            base = np.array(spec.rgba[:3]) * 255
            colours[slot] = tuple(int(c) for c in np.clip(base + rng.normal(0, 35, 3), 0, 255))
        glossy = tuple(int(s) for s in rng.choice(len(packed.scene.specs), 3, replace=False))
        sl = StructuredLight(part_colours=colours, specular_labels=glossy)
        sensor = StructuredLightSensor(packed.scene, sl=sl)
        frame, rgb = sensor.capture(packed.data, seed=seed + i)
        write_frame(out / "test" / f"{i:06d}", 0, frame, ids, rgb)
    return out


def _write_tote(out: Path, tote) -> None:
    """The tote as a mesh in the bin frame (mm), for ``--bin-model``."""
    import trimesh

    meshes = []
    for _, half, centre in tote.boxes():
        box = trimesh.creation.box(extents=2000 * np.asarray(half))
        box.apply_translation(1000 * np.asarray(centre))
        meshes.append(box)
    trimesh.util.concatenate(meshes).export(out / "tote.stl")
