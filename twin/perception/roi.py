"""Which points may be parts: the known bin's interior, the container found, or the old
large-plane path (shared by every estimator)."""

from __future__ import annotations

import numpy as np

from twin.perception.container import ContainerModel, find_container
from twin.perception.data import BinPrior, Observation
from twin.perception.errors import PerceptionError
from twin.perception.models import PartModel
from twin.perception.segment import crop_to_bin, remove_support_planes


def _part_points(
    observation: Observation,
    models: list[PartModel],
    mode: str = "planes",
    container: ContainerModel | None = None,
) -> np.ndarray:
    return observation.points[part_mask(observation, models, mode, container)]


def part_mask(
    observation: Observation,
    models: list[PartModel],
    mode: str = "planes",
    container: ContainerModel | None = None,
) -> np.ndarray:
    """Which points may be parts: the known bin's interior, or the container found.

    ``mode``: ``planes`` removes every planar patch larger than the largest part (the old
    unknown-bin path: it also removes the level tops of packed parts), ``auto`` finds the
    container from its walls (:mod:`twin.perception.container`; with no walls in view it
    falls back to ``planes``), ``none`` keeps everything.
    """
    points = observation.points
    if observation.bin is not None:
        # the bin in the camera frame: one transform of the cloud instead of two
        in_camera = np.linalg.inv(observation.extrinsics) @ observation.bin.pose
        return crop_to_bin(points, BinPrior(observation.bin.carrier, in_camera))
    if container is not None:
        pose = container.register(points, find_container(points))
        return container.content(points, pose)
    if mode == "auto":
        try:
            return find_container(points).content(points)
        except PerceptionError:
            pass  # no container walls in view (a cropped scan): the plane path below
    if mode == "none":
        return np.ones(len(points), bool)
    largest = max(m.diameter for m in models)
    return remove_support_planes(points, 1.2 * largest)
