"""Adapter from the twin's virtual sensor to the perception core.

The only perception module besides the snapshot and rebuild adapters that knows the twin's
scene and sensor: it turns a :class:`~twin.sensor.DepthFrame` into an :class:`Observation`
and a scene's part specs into :class:`PartModel` s.
"""

from __future__ import annotations

import numpy as np

from twin.perception.data import BinPrior, Observation
from twin.perception.io import Intrinsics
from twin.perception.models import PartModel, get_model
from twin.sensor import DepthFrame, slc_region


def observation_from_frame(frame: DepthFrame, scene, *, known_bin: bool = True) -> Observation:
    """The pipeline's input from a sensor frame: the SLC-area cloud in the camera frame."""
    cam = frame.camera
    points = frame.points("camera", region=slc_region(scene)).astype(np.float64)
    prior = BinPrior(scene.config.carrier, np.eye(4)) if known_bin else None
    return Observation(
        points,
        intrinsics=Intrinsics(*cam.intrinsics),
        image_size=(cam.width, cam.height),
        extrinsics=cam.pose,
        bin=prior,
    )


def scene_models(scene) -> list[PartModel]:
    """The perception models of the part types in a twin scene (each type once)."""
    out, seen = [], set()
    for slot, spec in zip(scene.config.parts, scene.specs, strict=True):
        if spec.name in seen:
            continue
        seen.add(spec.name)
        out.append(get_model(slot if isinstance(slot, str) else spec))
    return out
