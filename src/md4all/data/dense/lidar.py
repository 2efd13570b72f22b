"""DENSE single-scan LiDAR ground truth (spec §11) and the fog/snow clutter filter (§12).

Pipeline: official pre-filters (range > ``min_range``, LiDAR x > ``min_forward``), the clutter
filter (DROR or none), the LiDAR -> camera chain, projection with the rectified ``P``, and a
nearest-point depth image at the rectified image size.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from md4all.data.robotcar.camera import depth_image

CLUTTER_FILTERS = ("dror", "none")


def prefilter(points: np.ndarray, min_range: float = 1.5, min_forward: float = 2.5
              ) -> np.ndarray:
    """Keep points of ``[N,C]`` (x, y, z first) with 3D range > ``min_range`` and x >
    ``min_forward`` (the official Lidar2RGB filters, §4.2)."""
    xyz = points[:, :3].astype(np.float64)
    keep = (np.linalg.norm(xyz, axis=1) > min_range) & (xyz[:, 0] > min_forward)
    return points[keep]


def dror_mask(xyz: np.ndarray, radius_multiplier: float = 3.0, azimuth_deg: float = 0.16,
              min_radius: float = 0.04, min_neighbors: int = 3) -> np.ndarray:
    """Dynamic radius outlier removal (Charron et al. 2018): which points survive.

    A point survives when at least ``min_neighbors`` other points lie within
    ``r = max(min_radius, radius_multiplier * azimuth * rho)``, ``rho`` its horizontal range and
    ``azimuth`` the LiDAR's azimuth resolution in radians.

    Args:
        xyz: ``[N,3]`` points in the LiDAR frame (z up).

    Returns:
        ``[N]`` bool, True = keep.
    """
    if len(xyz) == 0:
        return np.zeros(0, dtype=bool)
    xyz = np.asarray(xyz, dtype=np.float64)
    rho = np.hypot(xyz[:, 0], xyz[:, 1])
    radius = np.maximum(min_radius, radius_multiplier * math.radians(azimuth_deg) * rho)
    counts = cKDTree(xyz).query_ball_point(xyz, r=radius, return_length=True)
    return counts - 1 >= min_neighbors  # the point itself is in its ball


def clutter_mask(xyz: np.ndarray, method: str, **dror: float) -> np.ndarray:
    """``[N]`` bool keep-mask of the clutter filter ``method`` (``dror`` or ``none``)."""
    if method == "none":
        return np.ones(len(xyz), dtype=bool)
    if method == "dror":
        return dror_mask(xyz, **dror)
    raise ValueError(f"clutter_filter must be one of {CLUTTER_FILTERS}, got {method!r}")


def project_to_image(xyz: np.ndarray, T_cam_lidar: np.ndarray, P: np.ndarray,
                     size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Project LiDAR points into the rectified image.

    Args:
        xyz: ``[N,3]`` LiDAR-frame points; ``T_cam_lidar``: ``[4,4]``; ``P``: ``[3,4]``;
        size: (H, W).

    Returns:
        ``uv`` ``[2,M]`` pixel coordinates and ``depth`` ``[M]`` camera z of the points with
        z > 0 whose rounded pixel lies inside the image.
    """
    homogeneous = np.concatenate([xyz.astype(np.float64), np.ones((len(xyz), 1))], axis=1)
    camera = (T_cam_lidar @ homogeneous.T)  # [4,N]
    projected = P @ camera  # [3,N]; P's last row (0, 0, 1, 0): projected[2] = camera z
    z = projected[2]
    front = z > 0
    uv = projected[:2, front] / z[front]
    height, width = size
    cols, rows = np.round(uv[0]), np.round(uv[1])
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    return uv[:, inside], z[front][inside]


def depth_map(points: np.ndarray, T_cam_lidar: np.ndarray, P: np.ndarray,
              size: tuple[int, int], clutter_filter: str = "dror", min_range: float = 1.5,
              min_forward: float = 2.5, **dror: float) -> np.ndarray:
    """``[1,H,W]`` float32 depth GT of one ``[N,5]`` scan (0 = no return; nearest point wins)."""
    kept = prefilter(points, min_range, min_forward)[:, :3]
    kept = kept[clutter_mask(kept, clutter_filter, **dror)]
    uv, depth = project_to_image(kept, T_cam_lidar, P, size)
    return depth_image(uv, depth, size)
