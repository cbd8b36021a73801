"""The nearest model sample of every cell of a voxel grid around a part (ICP's correspondences).

A k-d tree query costs about a microsecond a point; ICP asks for tens of thousands of
correspondences per instance. The table answers with an index gather instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class NearestLookup:
    """The nearest model sample of every cell of a voxel grid around the part.

    Its answer is the sample nearest to the cell's centre (at most half a cell diagonal from
    the true nearest), and the distance returned is the exact one to that sample.
    ``columns`` holds the samples as (6, M) rows so that gathers stay contiguous.
    """

    origin: np.ndarray  # (3,) corner of cell (0, 0, 0)
    cell: float
    shape: tuple[int, int, int]
    index: np.ndarray  # flat (X*Y*Z,) int32 sample index
    samples: np.ndarray  # (M, 6) the model's sample points and normals, side by side
    columns: np.ndarray  # (6, M) the same, contiguous rows

    @classmethod
    def build(
        cls,
        points: np.ndarray,
        normals: np.ndarray,
        tree: cKDTree,
        *,
        cell: float = 0.0015,
        margin: float = 0.018,  # > the largest ICP distance plus a cell
    ) -> NearestLookup:
        lo = points.min(axis=0) - margin
        shape = tuple(int(np.ceil(e / cell)) + 1 for e in points.max(axis=0) + margin - lo)
        axes = [lo[k] + cell * (np.arange(shape[k]) + 0.5) for k in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        _, index = tree.query(centres, k=1)
        samples = np.hstack([points, normals])
        return cls(
            lo, cell, shape, index.astype(np.int32), samples, np.ascontiguousarray(samples.T)
        )

    def query(
        self, points: np.ndarray, samples: np.ndarray, max_distance: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(distance, sample index) per point; distance inf beyond ``max_distance``/the grid."""
        ijk = np.floor((points - self.origin) / self.cell).astype(np.int64)
        sx, sy, sz = self.shape
        inside = np.all((ijk >= 0) & (ijk < (sx, sy, sz)), axis=-1)
        flat = np.where(inside, (ijk[..., 0] * sy + ijk[..., 1]) * sz + ijk[..., 2], 0)
        idx = self.index[flat]
        dist = np.linalg.norm(points - samples[idx], axis=-1)
        dist = np.where(inside & (dist <= max_distance), dist, np.inf)
        return dist, idx
