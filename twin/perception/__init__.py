"""Perception for the AV scene: depth/cloud input, segmentation and 6DoF pose estimation.

The pipeline turns a depth image or point cloud of the bin into per-part estimates (class,
confidence, pose model → camera) with no trained weights; the estimator sits behind the
:class:`~twin.perception.estimator.PoseEstimator` interface so a learned detector can replace
it. See ``docs/perception.md``. Modules (each imported on demand; open3d loads lazily):

- ``io``: point-cloud, depth-image and intrinsics loaders
- ``models``: part models with cached surface samples, symmetries and features
- ``segment``: region of interest, bin/floor removal, instance segmentation
- ``register``: hypotheses, normal-compatible ICP, visibility-aware scoring
- ``estimator``: the ``PoseEstimator`` interface, the classical estimator, the FPFH baseline
- ``metrics``: ADD, ADD-S and symmetry-aware pose errors
- ``pipeline``: ``Observation`` → ``PerceptionResult`` (``perceive``)
- ``generate``: scene snapshots from the twin's sensor or from files, stored in demos_store
- ``rebuild``: a physics twin with the parts at their estimated poses
- ``thumbnail``: a top-view PNG of a snapshot
- ``cli``: ``avstudio perceive``
"""

from twin.perception.errors import PerceptionError

__all__ = ["PerceptionError"]
