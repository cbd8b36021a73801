"""Perception for the AV scene: depth/cloud input, segmentation and 6DoF pose estimation.

The pipeline turns a depth image or point cloud of the bin into per-part estimates (class,
confidence, pose model → camera) with no trained weights; the estimator sits behind the
:class:`~twin.perception.estimator.PoseEstimator` interface so a learned detector can replace
it. See ``docs/perception.md``. Modules (each imported on demand; open3d loads lazily):

Core (no twin env, scene, sensor or MuJoCo import; a test holds it):

- ``data``: ``Observation``, ``Estimate``, ``PerceptionResult``, ``BinPrior``
- ``io`` / ``cloud_files``: point-cloud, depth-image and intrinsics loaders
- ``models``: part models (``PartModel`` owns its derived-value cache: ``memo``)
- ``lookup``, ``symmetry``, ``icp``: nearest-sample tables, symmetry groups, batched ICP
- ``sanity``: refuses depth scales, intrinsics and frames that cannot be right
- ``segment``: bin crop, large-plane removal, instance segmentation
- ``container``: the container found from its walls (``--bin auto``), a container mesh, ROIs
- ``roi``: which points may be parts (known bin, container, or the plane path)
- ``register``: hypotheses, visibility-aware scoring
- ``estimator``: the ``PoseEstimator`` interface and the classical estimator
- ``rgbd``: colour + depth segmentation and face-driven hypotheses (packed parts)
- ``baseline``: the FPFH + RANSAC baseline
- ``bop``, ``evaluate``: BOP-format datasets read/written and scored
- ``metrics``: ADD, ADD-S, MSSD and symmetry-aware pose errors
- ``pipeline``: ``perceive(observation, models)``

Adapters to the twin (they may import its env, sensor and snapshots):

- ``frames``: the virtual sensor's ``DepthFrame`` → ``Observation``
- ``generate``: scene snapshots from the twin's sensor or from files, stored in demos_store
- ``rebuild``: a physics twin with the parts at their estimated poses
- ``thumbnail``: a top-view PNG of a snapshot
- ``synthetic``, ``packed``, ``structured_light``: the twin's scenes as BOP sets (packed
  boxes in a foreign tote, a structured-light sensor with colour)
- ``cli``: ``avstudio perceive``; ``studio_client``: its ``--studio URL`` mode (stdlib HTTP to
  a running studio's ``POST /api/perceive``)
"""

from twin.perception.errors import PerceptionError

__all__ = ["PerceptionError"]
