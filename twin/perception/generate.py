"""Scene snapshots for the AV scene: from the twin's virtual sensor or from real files."""

from __future__ import annotations

import numpy as np

from twin.perception.io import Intrinsics
from twin.perception.pipeline import Observation
from twin.perception.segment import BinPrior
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
