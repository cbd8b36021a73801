"""The AV scene generator: scene snapshots from the twin's sensor or from real files.

A perception snapshot is a :class:`~twin.snapshot.Snapshot` (so ``snapshot.restore(env)``
loads it like any other) whose extras hold what the camera saw and what was estimated:

- ``arrays["cloud"]``: float32 (N, 3) point cloud of the SLC area, in the twin's world frame
  (the bin frame: origin at the centre of the inner floor, z up);
- ``arrays["estimate_poses"]``: (K, 4, 4) estimated part poses, model → world;
- ``arrays["truth_poses"]`` (twin only): (n_slots, 4, 4) true part poses;
- ``meta["perception"]``: source, camera intrinsics / image size / extrinsics (camera →
  world), estimator, models, per-estimate class, confidence, pose (model → world and model →
  camera) and localization (centre and world bounding box), the ground truth (twin: class,
  pose, visible fraction), stage timings, and for a rebuilt twin the settle report.

Online (:func:`snapshot_from_env`) the twin is the truth and the estimates ride along;
offline (:func:`snapshot_from_files`) the twin is *rebuilt from* the estimates.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from twin.klt import KLT_4147, Klt
from twin.perception.container import crop_roi
from twin.perception.data import BinPrior, Observation, PerceptionResult
from twin.perception.errors import PerceptionError
from twin.perception.frames import observation_from_frame, scene_models
from twin.perception.io import Intrinsics, depth_to_cloud, load_cloud, load_color, load_depth
from twin.perception.models import PartModel
from twin.perception.pipeline import perceive, resolve_models
from twin.perception.sanity import check_camera_frame, check_cloud_range
from twin.perception.segment import estimate_bin_pose
from twin.sensor import DepthCamera, NoiseModel, VirtualSensor
from twin.snapshot import Snapshot

PathLike = str | os.PathLike


def snapshot_from_env(
    env,
    camera: DepthCamera | None = None,
    *,
    noise: NoiseModel | None = None,
    seed: int = 0,
    estimator=None,
    known_bin: bool = True,
) -> Snapshot:
    """A snapshot of the env's current state plus what its virtual sensor sees and estimates."""
    env = getattr(env, "unwrapped", env)
    snapshot = Snapshot.from_env(env)
    sensor = VirtualSensor(env.scene, camera, noise)
    frame = sensor.capture(env.data, seed)
    observation = observation_from_frame(frame, env.scene, known_bin=known_bin)
    models = scene_models(env.scene)
    result = perceive(observation, models, estimator)
    by_name = {m.name: m for m in models}
    truth = [
        {
            "slot": i,
            "class": name,
            "pose": np.round(frame.part_poses[i], 6).tolist(),
            "in_bin": bool(frame.in_bin[i]),
            "visible_fraction": round(float(frame.visible_fraction[i]), 4),
        }
        for i, name in enumerate(frame.part_names)
    ]
    _attach(snapshot, "twin", observation, result, by_name, world_from_camera=frame.camera.pose)
    snapshot.meta["perception"]["truth"] = truth
    snapshot.meta["perception"]["models"] = {m.name: "builtin" for m in models}
    snapshot.arrays["truth_poses"] = frame.part_poses.astype(np.float64)
    return snapshot


def load_observation(
    *,
    cloud: PathLike | None = None,
    depth: PathLike | None = None,
    depth_scale: float | None = None,
    intrinsics: Any = None,
    extrinsics: Any = None,
    units: str = "m",
    cloud_bytes: bytes | None = None,
    depth_bytes: bytes | None = None,
    filename: str | None = None,
    drop_invalid: bool = False,
    bin_pose: Any = None,
    carrier: Klt = KLT_4147,
    roi: Any = None,
    color: PathLike | bytes | None = None,
) -> Observation:
    """An Observation from a cloud file/bytes or a depth PNG file/bytes (exactly one).

    ``roi``: crop (see :func:`twin.perception.container.crop_roi`); ``color``: a colour PNG
    aligned with the depth image (depth input only).
    """
    given = [x is not None for x in (cloud, depth, cloud_bytes, depth_bytes)]
    if sum(given) != 1:
        raise PerceptionError(
            "give exactly one input: a point cloud (--cloud FILE) or a depth image "
            "(--depth PNG --depth-scale S --intrinsics fx,fy,cx,cy)"
        )
    ext = np.eye(4) if extrinsics is None else _matrix4(extrinsics, "extrinsics")
    prior = None if bin_pose is None else BinPrior(carrier, _matrix4(bin_pose, "bin pose"))
    if cloud is not None or cloud_bytes is not None:
        points = load_cloud(
            cloud if cloud is not None else cloud_bytes,
            filename=filename,
            units=units,
            drop_invalid=drop_invalid,
        )
        intr = Intrinsics.parse(intrinsics) if intrinsics is not None else None
        if color is not None:
            raise PerceptionError("--color needs a depth image (--depth) it is aligned with")
        if roi is not None:
            points = points[crop_roi(points, roi, intr)]
        check_cloud_range(points, units)
        check_camera_frame(points)
        return Observation(points, intrinsics=intr, extrinsics=ext, bin=prior)
    if depth_scale is None or intrinsics is None:
        raise PerceptionError("a depth image needs --depth-scale S and --intrinsics fx,fy,cx,cy")
    image, intr = load_depth(
        depth if depth is not None else depth_bytes,
        depth_scale=depth_scale,
        intrinsics=intrinsics,
        filename=filename,
    )
    points, pixels = depth_to_cloud(image, intr)
    if roi is not None:
        keep = crop_roi(points, roi, intr)
        points, pixels = points[keep], pixels[keep]
        if len(points) == 0:
            raise PerceptionError(f"--roi {roi} keeps no point of the depth image")
    return Observation(
        points,
        intrinsics=intr,
        image_size=(image.shape[1], image.shape[0]),
        extrinsics=ext,
        bin=prior,
        color=None if color is None else load_color(color, image.shape),
        pixels=pixels,
    )


def snapshot_from_files(
    *,
    cloud: PathLike | None = None,
    depth: PathLike | None = None,
    depth_scale: float | None = None,
    intrinsics: Any = None,
    models: Mapping[str, Any] | None = None,
    extrinsics: Any = None,
    units: str = "m",
    cloud_bytes: bytes | None = None,
    depth_bytes: bytes | None = None,
    filename: str | None = None,
    drop_invalid: bool = False,
    bin_pose: Any = None,
    carrier: Klt = KLT_4147,
    settle_time: float = 0.3,
    estimator=None,
    roi: Any = None,
    color: PathLike | bytes | None = None,
) -> Snapshot:
    """Perceive a real scan and rebuild it as a physics twin; a snapshot of that twin.

    ``models``: {name: mesh path | (path, units) | built-in name | None (built-in by name)};
    default: the three built-in parts. ``extrinsics``: camera → world (4×4). ``bin_pose``:
    the bin frame in that world if known; otherwise the bin floor is found in the cloud.
    """
    from twin.perception.rebuild import twin_from_estimates

    observation = load_observation(
        cloud=cloud,
        depth=depth,
        depth_scale=depth_scale,
        intrinsics=intrinsics,
        extrinsics=extrinsics,
        units=units,
        cloud_bytes=cloud_bytes,
        depth_bytes=depth_bytes,
        filename=filename,
        drop_invalid=drop_invalid,
        bin_pose=bin_pose,
        carrier=carrier,
        roi=roi,
        color=color,
    )
    part_models = resolve_models(models, default=("shifting_rod", "flange_disc", "l_bracket"))
    result = perceive(observation, part_models, estimator)
    by_name = {m.name: m for m in part_models}
    if not result.estimates:
        raise PerceptionError(
            f"no known part found in {len(observation.points)} points "
            f"(models: {', '.join(by_name)}): check units, frame and models"
        )
    # the twin's world is the bin frame
    if observation.bin is not None:
        bin_to_camera = np.linalg.inv(observation.extrinsics) @ observation.bin.pose
    else:
        bottoms, centres = [], []
        for est in result.estimates:
            model = by_name[est.name]
            pts = model.points @ est.pose[:3, :3].T + est.pose[:3, 3]
            bottoms.append(pts)
            centres.append(est.pose[:3, :3] @ model.centre + est.pose[:3, 3])
        bin_to_camera = estimate_bin_pose(
            observation.points, np.concatenate(bottoms), np.array(centres)
        )
    world_from_camera = np.linalg.inv(bin_to_camera)
    parts = [(by_name[e.name], world_from_camera @ e.pose) for e in result.estimates]
    env, report = twin_from_estimates(parts, carrier=carrier, settle_time=settle_time)
    snapshot = Snapshot.from_env(env)
    _attach(snapshot, "files", observation, result, by_name, world_from_camera=world_from_camera)
    snapshot.meta["perception"]["settle"] = report.to_dict()
    snapshot.meta["perception"]["models"] = {
        m.name: (m.source[0] if m.source else "builtin") for m in part_models
    }
    return snapshot


def _attach(
    snapshot: Snapshot,
    source: str,
    observation: Observation,
    result: PerceptionResult,
    models: dict[str, PartModel],
    *,
    world_from_camera: np.ndarray,
) -> None:
    estimates, poses = [], []
    for est in result.estimates:
        model = models[est.name]
        world = world_from_camera @ est.pose
        pts = model.points @ world[:3, :3].T + world[:3, 3]
        poses.append(world)
        estimates.append(
            {
                **est.to_dict(),
                "pose": np.round(world, 6).tolist(),
                "localization": {
                    "centre": np.round(world[:3, :3] @ model.centre + world[:3, 3], 5).tolist(),
                    "bbox_min": np.round(pts.min(axis=0), 5).tolist(),
                    "bbox_max": np.round(pts.max(axis=0), 5).tolist(),
                },
                "n_points": est.n_points,
            }
        )
    cloud = observation.points @ world_from_camera[:3, :3].T + world_from_camera[:3, 3]
    intr = observation.intrinsics
    snapshot.arrays["cloud"] = cloud.astype(np.float32)
    snapshot.arrays["estimate_poses"] = np.array(poses, dtype=np.float64).reshape(-1, 4, 4)
    snapshot.meta["perception"] = {
        "source": source,
        "frame": "twin world = bin frame (origin at the centre of the inner floor, z up)",
        "camera": {
            "intrinsics": list(intr.as_tuple()) if intr else None,
            "image_size": list(observation.image_size) if observation.image_size else None,
            "extrinsics": np.round(world_from_camera, 6).tolist(),
        },
        "estimator": result.estimator,
        "estimates": estimates,
        "timings_s": {k: round(v, 4) for k, v in result.timings.items()},
        "n_points": len(observation.points),
        "n_part_points": int(result.n_part_points),
    }


def store_snapshot(store, snapshot: Snapshot, scene_id: str | None = None) -> str:
    """Store a perception snapshot through ``demos_store.DemoStore.put_scene``; its id."""
    perception = snapshot.meta.get("perception", {})
    estimates = perception.get("estimates", [])
    confidences = [e["confidence"] for e in estimates]
    meta = {
        "kind": "av_scene",
        "source": perception.get("source", "twin"),
        "part_classes": sorted(
            {e["class"] for e in estimates} | set(snapshot.config["scene"]["parts"])
        ),
        "parts": list(snapshot.config["scene"]["parts"]),
        "n_points": len(snapshot.arrays.get("cloud", ())),
        "n_estimates": len(estimates),
        "mean_confidence": round(float(np.mean(confidences)), 4) if confidences else 0.0,
        "estimator": perception.get("estimator"),
    }
    if "settle" in perception:
        meta["mean_settle_displacement_m"] = perception["settle"]["mean_displacement_m"]
    return store.put_scene(snapshot.to_bytes(), meta, scene_id)


def _matrix4(value: Any, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.size == 16:
        arr = arr.reshape(4, 4)
    if arr.shape != (4, 4) or not np.isfinite(arr).all():
        raise PerceptionError(f"{what} must be a 4×4 matrix (16 numbers), got shape {arr.shape}")
    rot = arr[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) < 0:
        raise PerceptionError(f"{what} must be a rigid transform (orthonormal rotation, det +1)")
    return arr
