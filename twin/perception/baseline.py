"""The plain open3d baseline the benchmark compares against (STACK.md): DBSCAN clusters,
FPFH + RANSAC per model, point-to-plane ICP, best fitness."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from twin.perception.data import Estimate, Observation, PerceptionResult
from twin.perception.estimator import PoseEstimator
from twin.perception.models import PartModel
from twin.perception.roi import _part_points


@dataclass
class FpfhRansacEstimator(PoseEstimator):
    """The plain open3d baseline: DBSCAN clusters, FPFH + RANSAC per model, ICP, best fitness."""

    voxel: float = 0.003
    min_points: int = 30
    min_fitness: float = 0.3
    name: str = "fpfh_ransac_icp"

    def estimate(self, observation: Observation, models: list[PartModel]) -> PerceptionResult:
        import open3d as o3d

        reg = o3d.pipelines.registration
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)  # RANSAC chatter
        timings: dict[str, float] = {}
        t = time.perf_counter()
        part_pts = _part_points(observation, models)
        timings["roi"] = time.perf_counter() - t
        t = time.perf_counter()
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(part_pts)).voxel_down_sample(
            self.voxel
        )
        pcd.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * self.voxel, max_nn=30)
        )
        pcd.orient_normals_towards_camera_location(np.zeros(3))
        timings["downsample"] = time.perf_counter() - t
        t = time.perf_counter()
        labels = np.asarray(pcd.cluster_dbscan(eps=2 * self.voxel, min_points=8))
        clusters = [
            np.flatnonzero(labels == lab)
            for lab in range(labels.max() + 1)
            if (labels == lab).sum() >= self.min_points
        ]
        timings["segment"] = time.perf_counter() - t
        t = time.perf_counter()
        estimates = []
        radius = 5 * self.voxel
        for idx in clusters:
            seg = pcd.select_by_index(idx.tolist())
            feat = reg.compute_fpfh_feature(
                seg, o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=100)
            )
            best = None
            for model in models:
                ransac = reg.registration_ransac_based_on_feature_matching(
                    model.o3d_cloud,
                    seg,
                    model.fpfh,
                    feat,
                    True,
                    1.5 * self.voxel,
                    reg.TransformationEstimationPointToPoint(False),
                    3,
                    [reg.CorrespondenceCheckerBasedOnDistance(1.5 * self.voxel)],
                    reg.RANSACConvergenceCriteria(20000, 0.99),
                )
                fine = reg.registration_icp(
                    model.o3d_cloud,
                    seg,
                    2 * self.voxel,
                    ransac.transformation,
                    reg.TransformationEstimationPointToPlane(),
                )
                # fitness here = fraction of the *instance* explained by the model
                back = reg.evaluate_registration(
                    seg, model.o3d_cloud, 2 * self.voxel, np.linalg.inv(fine.transformation)
                )
                if best is None or back.fitness > best[0]:
                    best = (back.fitness, model, np.asarray(fine.transformation))
            if best is not None and best[0] >= self.min_fitness:
                estimates.append(Estimate(best[1].name, float(best[0]), best[2], len(idx), best[0]))
        timings["register"] = time.perf_counter() - t
        timings["select"] = 0.0
        return PerceptionResult(
            estimates, timings, len(observation.points), len(part_pts), len(clusters), self.name
        )
