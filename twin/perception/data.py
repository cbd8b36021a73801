"""The perception package's data: what goes in (:class:`Observation`), what comes out.

Apart from the estimator and the pipeline so that both (and any learned estimator) import
them without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.klt import Klt
from twin.perception.errors import PerceptionError
from twin.perception.io import Intrinsics
from twin.perception.linalg import transform


@dataclass(frozen=True)
class BinPrior:
    """A known bin: the carrier's dimensions and its pose (bin frame → world)."""

    carrier: Klt
    pose: np.ndarray  # 4×4; the bin frame has its origin at the centre of the inner floor


# No depth camera sees closer than this; a cloud with many such points is in another frame.
MIN_DEPTH_M = 0.02


@dataclass
class Observation:
    """One view of the bin.

    ``points``: (N, 3) metres in the camera frame (OpenCV axes, camera at the origin).
    ``intrinsics`` and ``image_size`` (width, height): of the depth image the points came
    from, if any (scoring then uses the sensor's own pixel grid). ``extrinsics``: camera →
    world (identity: world = camera). ``bin``: the bin's dimensions and pose in the world, or
    None when the pipeline must find and remove bin floor and walls itself. ``color`` and
    ``pixels``: the colour image aligned with the depth image and each point's pixel.
    """

    points: np.ndarray
    intrinsics: Intrinsics | None = None
    image_size: tuple[int, int] | None = None
    extrinsics: np.ndarray = field(default_factory=lambda: np.eye(4))
    bin: BinPrior | None = None
    color: np.ndarray | None = None  # (H, W, 3) uint8 aligned with the depth image
    pixels: np.ndarray | None = None  # (N,) flat pixel index of each point in that image

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise PerceptionError(f"points must be an (N, 3) array, got shape {pts.shape}")
        if len(pts) == 0:
            raise PerceptionError("the cloud is empty: nothing to perceive")
        if not np.isfinite(pts).all():
            raise PerceptionError("the cloud has NaN/inf points: drop them before perceiving")
        if (pts[:, 2] <= 0).mean() > 0.5:
            raise PerceptionError(
                "most points are behind the camera (z <= 0): points must be in the camera frame "
                "(z forward); give extrinsics to bring a world-frame cloud into it"
            )
        too_near = float((pts[:, 2] < MIN_DEPTH_M).mean())
        if too_near > 0.01:
            raise PerceptionError(
                f"{too_near:.0%} of the points are closer than {MIN_DEPTH_M * 100:.0f} cm to the "
                f"camera (z < {MIN_DEPTH_M} m), nearer than any depth camera sees: points must be "
                "in the camera frame (z forward, metres); is this a world-frame cloud? transform "
                "it into the camera frame first (in Python: Observation.from_world(points, "
                "camera_to_world))"
            )
        ext = np.asarray(self.extrinsics, dtype=float)
        if ext.shape != (4, 4) or not np.allclose(ext[:3, :3] @ ext[:3, :3].T, np.eye(3), 1e-5):
            raise PerceptionError("extrinsics must be a 4×4 rigid transform (camera → world)")
        self.points, self.extrinsics = pts, ext

    @classmethod
    def from_world(cls, points_world: np.ndarray, extrinsics: np.ndarray, **kwargs) -> Observation:
        """From a world-frame cloud and the camera → world transform that saw it."""
        ext = np.asarray(extrinsics, dtype=float)
        inv = np.linalg.inv(ext)
        pts = transform(np.asarray(points_world, float), inv[:3, :3], inv[:3, 3])
        return cls(pts, extrinsics=ext, **kwargs)

    def world_points(self) -> np.ndarray:
        return transform(self.points, self.extrinsics[:3, :3], self.extrinsics[:3, 3])


@dataclass
class Estimate:
    """One detected part: class, confidence in [0, 1], pose model → camera (4×4)."""

    name: str
    confidence: float
    pose: np.ndarray
    n_points: int = 0  # instance points it explains (after downsampling)
    score: float = 0.0  # the hypothesis score it won with (cells)

    @property
    def rotation(self) -> np.ndarray:
        return self.pose[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        return self.pose[:3, 3]

    def pose_in(self, extrinsics: np.ndarray) -> np.ndarray:
        """The pose model → world, given camera → world."""
        return np.asarray(extrinsics, float) @ self.pose

    def to_dict(self, extrinsics: np.ndarray | None = None) -> dict[str, Any]:
        out = {
            "class": self.name,
            "confidence": round(float(self.confidence), 4),
            "rotation": np.round(self.rotation, 6).tolist(),
            "translation": np.round(self.translation, 6).tolist(),
            "frame": "model -> camera",
        }
        if extrinsics is not None:
            world = self.pose_in(extrinsics)
            out["world_rotation"] = np.round(world[:3, :3], 6).tolist()
            out["world_translation"] = np.round(world[:3, 3], 6).tolist()
        return out


@dataclass
class PerceptionResult:
    estimates: list[Estimate]
    timings: dict[str, float]  # seconds per stage
    n_points: int  # input points
    n_part_points: int  # after region of interest and bin removal
    n_instances: int  # clusters found
    estimator: str = "classical"

    @property
    def total_time(self) -> float:
        return float(sum(self.timings.values()))
