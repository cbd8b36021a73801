"""From a raw cloud to part instances: region of interest, bin removal, clustering.

With a known bin (the twin's, or a calibrated cell) the bin frame gives the region of interest
directly: points inside the inner footprint, a few millimetres off the floor and the walls,
are parts; everything else is bin, floor or background. With an unknown bin,
:func:`remove_support_planes` finds the large planes (floor, ground, walls, rims) by RANSAC
and drops every planar patch larger than any known part; what remains is parts (plus small
leftovers, which the scoring rejects).

Instances are connected components of the voxel-downsampled part points (neighbours closer
than ``link`` m): the sensor's dropouts at depth edges and grazing angles separate most
touching parts; parts that stay merged are split later by explaining one part at a time.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from twin.perception.data import BinPrior
from twin.perception.errors import PerceptionError
from twin.perception.linalg import transform


def crop_to_bin(
    points_world: np.ndarray,
    prior: BinPrior,
    *,
    wall_margin: float = 0.004,
    floor_margin: float = 0.0028,
    above_rim: float = 0.15,
) -> np.ndarray:
    """Mask of points inside the bin, off its floor and walls (bin pose known)."""
    inv = np.linalg.inv(prior.pose)
    local = transform(points_world, inv[:3, :3], inv[:3, 3])
    hx, hy = prior.carrier.half_inner
    return (
        (np.abs(local[:, 0]) < hx - wall_margin)
        & (np.abs(local[:, 1]) < hy - wall_margin)
        & (local[:, 2] > floor_margin)
        & (local[:, 2] < prior.carrier.inner_height + above_rim)
    )


def remove_support_planes(
    points: np.ndarray,
    max_part_size: float,
    *,
    threshold: float = 0.003,
    max_planes: int = 10,
    voxel: float = 0.005,
    seed: int = 0,
) -> np.ndarray:
    """Mask of points that are *not* on a planar patch larger than ``max_part_size`` m.

    The unknown-bin path: floor, ground, inner and outer walls and rims are large planes; a
    part's flat face is smaller than the part. Points on the far side of the dominant plane
    (below the floor) are dropped too.
    """
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    down = pcd.voxel_down_sample(voxel)
    dpts = np.asarray(down.points)
    remaining = np.arange(len(dpts))
    background = np.zeros(len(dpts), bool)
    o3d.utility.random.seed(seed)
    dominant = None
    min_inliers = max(int((max_part_size / voxel) ** 2 * 0.5), 50)
    for _ in range(max_planes):
        if len(remaining) < min_inliers:
            break
        sub = down.select_by_index(remaining.tolist())
        plane, inliers = sub.segment_plane(threshold, 3, 300)
        if len(inliers) < min_inliers:
            break
        idx = remaining[np.asarray(inliers)]
        if dominant is None:
            dominant = np.asarray(plane, float)
        labels = _components(dpts[idx], 2.5 * voxel)
        big = np.zeros(len(idx), bool)
        for lab in np.unique(labels):
            members = labels == lab
            if _extent(dpts[idx[members]]) > max_part_size:
                big |= members
        background[idx[big]] = True
        remaining = np.setdiff1d(remaining, idx)  # small patches are parts: keep, stop re-fitting
    if dominant is None:
        return np.ones(len(points), bool)
    # full-resolution points near a background voxel and its plane are background
    tree = cKDTree(dpts[background]) if background.any() else None
    keep = np.ones(len(points), bool)
    if tree is not None:
        dist, _ = tree.query(points, k=1, distance_upper_bound=0.8 * voxel + threshold)
        keep &= ~np.isfinite(dist)
    n, d = dominant[:3], dominant[3]
    scale = np.linalg.norm(n)
    height = (points @ n + d) / scale
    if np.median(-d / scale) > 0:  # orient "up" towards the camera at the origin
        height = -height
    keep &= height > threshold
    return keep


def estimate_bin_pose(
    points: np.ndarray, part_bottoms: np.ndarray, part_centres: np.ndarray, seed: int = 0
) -> np.ndarray:
    """Bin frame → camera (4×4) of an unknown bin, from its floor and the detected parts.

    z: the dominant plane's normal, towards the camera; the floor lies at the lowest point
    of the detected parts (``part_bottoms``, camera frame); x: the dominant plane's long
    direction; origin: below the mean of ``part_centres``.
    """
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(0.005)
    o3d.utility.random.seed(seed)
    plane, inliers = pcd.segment_plane(0.003, 3, 300)
    n = np.asarray(plane[:3], float)
    n /= np.linalg.norm(n)
    if n @ np.asarray(pcd.points)[inliers].mean(axis=0) > 0:
        n = -n  # the camera (origin) is on the side the normal points to
    floor = np.asarray(pcd.points)[inliers]
    centred = floor - floor.mean(axis=0)
    _, _, vt = np.linalg.svd(centred - np.outer(centred @ n, n), full_matrices=False)
    x = vt[0] - (vt[0] @ n) * n
    x /= np.linalg.norm(x)
    centre = part_centres.mean(axis=0)
    low = float(np.min(part_bottoms @ n))
    origin = centre - (centre @ n - low) * n
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(n, x), n])
    pose[:3, 3] = origin
    return pose


def _extent(points: np.ndarray) -> float:
    if len(points) < 3:
        return 0.0
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    return float(np.ptp(centred @ vt[0]))


def _components(
    points: np.ndarray,
    link: float,
    normals: np.ndarray | None = None,
    max_concave_deg: float = 35.0,
    max_convex_deg: float = 60.0,
    crease_links: int = 2,
) -> np.ndarray:
    """Connected-component labels; with normals, concave creases sharper than the limit cut.

    Two touching convex parts meet in a concave crease (their normals turn towards each
    other); a convex part's own surface never does. So a link between neighbours is cut when
    ``(n_i - n_j) · (p_i - p_j) < 0`` and the normals differ by more than ``max_concave_deg``,
    or when they differ by more than ``max_convex_deg`` (noisy normals make some crease links
    look convex; a part cut at a sharp edge is put together again by the registration).
    """
    pairs = cKDTree(points).query_pairs(link, output_type="ndarray")
    if normals is not None and len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        cos = np.einsum("ij,ij->i", normals[i], normals[j])
        concave = np.einsum("ij,ij->i", normals[i] - normals[j], points[i] - points[j]) < 0
        crease = concave & (cos < np.cos(np.deg2rad(max_concave_deg)))
        # points on a crease take no links at all: noisy normals there leak a few convex links
        on_crease = np.bincount(np.concatenate([i[crease], j[crease]]), minlength=len(points))
        bad = on_crease >= crease_links
        cut = crease | bad[i] | bad[j] | (cos < np.cos(np.deg2rad(max_convex_deg)))
        pairs = pairs[~cut]
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return labels


def downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Voxel-grid downsampling (the mean of each occupied voxel)."""
    import open3d as o3d

    if len(points) == 0:
        return points
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return np.asarray(pcd.voxel_down_sample(voxel).points)


def cluster(
    points: np.ndarray,
    link: float,
    min_points: int,
    normals: np.ndarray | None = None,
    *,
    max_concave_deg: float = 35.0,
    max_convex_deg: float = 60.0,
) -> list[np.ndarray]:
    """Index arrays of connected components with at least ``min_points`` points, largest first.

    With ``normals``, concave creases between touching parts separate them (see
    :func:`_components`; smaller angles cut more).
    """
    if len(points) == 0:
        return []
    labels = _components(points, link, normals, max_concave_deg, max_convex_deg)
    counts = np.bincount(labels)
    order = np.argsort(-counts)
    return [np.flatnonzero(labels == lab) for lab in order if counts[lab] >= min_points]


def split_evenly(points: np.ndarray, parts: int, iterations: int = 8) -> np.ndarray:
    """Labels of ``parts`` compact pieces (k-means seeded along the main axis).

    The last resort for an instance larger than any part that no crease separates (two
    flange discs side by side, rim to rim): each piece then holds most of one part, and the
    registration explains the parts one at a time.
    """
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    along = centred @ vt[0]
    seeds = np.quantile(along, (np.arange(parts) + 0.5) / parts)
    centres = points[[int(np.argmin(np.abs(along - s))) for s in seeds]]
    labels = np.zeros(len(points), int)
    for _ in range(iterations):
        d = ((points[:, None, :] - centres[None]) ** 2).sum(axis=2)
        labels = np.argmin(d, axis=1)
        centres = np.array(
            [
                points[labels == j].mean(axis=0) if (labels == j).any() else centres[j]
                for j in range(parts)
            ]
        )
    return labels


def surface_features(points: np.ndarray, k: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals facing the camera (at the origin) and the local concavity of each point.

    Concavity: how far the point's k nearest neighbours lie in front of its tangent plane
    (m, positive in a valley, negative on a ridge): the crease where two touching parts meet
    is a valley, the top of a part is a ridge or flat.
    """
    if len(points) < 3:
        raise PerceptionError("too few points to estimate normals")
    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx]  # (N, k, 3)
    mean = nb.mean(axis=1)
    centred = nb - mean[:, None]
    cov = np.einsum("nki,nkj->nij", centred, centred)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    flip = np.einsum("ij,ij->i", normals, points) > 0
    normals[flip] *= -1
    concavity = np.einsum("ij,ij->i", mean - points, normals)
    return normals, concavity


def normals_towards_camera(points: np.ndarray, k: int = 16) -> np.ndarray:
    """Unit normals (camera frame: the camera at the origin) from the k nearest neighbours."""
    return surface_features(points, k)[0]
