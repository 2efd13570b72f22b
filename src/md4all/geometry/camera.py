"""Pinhole camera maths: intrinsics scaling, pixel grid, back-projection, projection (spec §7).

Conventions (the authors' and Monodepth2's): pixel centres sit at integer coordinates,
``x = 0..W-1`` (columns) and ``y = 0..H-1`` (rows); intrinsics ``K`` and poses ``T`` are
``[B,4,4]`` homogeneous matrices; a pose maps key-camera coordinates to the coordinates of
another camera; projected pixels are normalised for ``grid_sample(..., align_corners=True)``.

Example:
    >>> import torch
    >>> K = torch.tensor([[[2.0, 0, 1.5, 0], [0, 2.0, 1.0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]])
    >>> points = backproject(torch.ones(1, 1, 3, 4), torch.linalg.inv(K))
    >>> grid = project(points, K, torch.eye(4)[None], 3, 4, eps=0.0)
    >>> grid[0, 0, 0].tolist(), grid[0, -1, -1].tolist()
    ([-1.0, -1.0], [1.0, 1.0])
"""

from __future__ import annotations

import numpy as np
import torch
from kornia.geometry.conversions import normalize_pixel_coordinates
from kornia.geometry.grid import create_meshgrid
from torch import Tensor


def scale_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Scale a ``[4,4]`` (or ``[3,3]``) intrinsic matrix: row 0 by ``sx``, row 1 by ``sy``.

    This is the authors' rule (spec §2.7, no half-pixel correction): with pixel centres at
    integer coordinates it is exact for a resize that maps the image borders onto each other
    only up to half a pixel, which is what every md4all checkpoint was trained with.
    """
    scaled = np.array(K, dtype=np.float64, copy=True)
    scaled[0, :3] *= sx
    scaled[1, :3] *= sy
    return scaled


def _check_matrices(name: str, matrix: Tensor, batch: int) -> None:
    """Raise a ValueError unless ``matrix`` is ``[batch,4,4]``."""
    if matrix.dim() != 3 or matrix.shape[1:] != (4, 4) or matrix.shape[0] != batch:
        raise ValueError(f"{name} must be [B,4,4] with B={batch}, got {list(matrix.shape)}")


def pixel_grid(
    height: int,
    width: int,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Homogeneous pixel coordinates ``[1,3,H*W]``, rows ``(x, y, 1)`` in row-major pixel order.

    ``x`` runs over ``0..W-1`` and ``y`` over ``0..H-1``; column ``i*W + j`` is pixel ``(j, i)``.
    """
    if height <= 0 or width <= 0:
        raise ValueError(f"pixel_grid needs a positive size, got height={height}, width={width}")
    dtype = dtype if dtype is not None else torch.get_default_dtype()
    xy = create_meshgrid(height, width, normalized_coordinates=False, device=device, dtype=dtype)
    xy = xy.reshape(1, height * width, 2).transpose(1, 2)  # [1,2,H*W]
    ones = torch.ones(1, 1, height * width, device=xy.device, dtype=dtype)
    return torch.cat([xy, ones], dim=1)


def backproject(depth: Tensor, inv_K: Tensor) -> Tensor:
    """Lift every pixel to a homogeneous camera-frame point, ``X = depth * K^-1 [u, v, 1]``.

    Args:
        depth: ``[B,1,H,W]`` depth along the optical axis (z), in metres.
        inv_K: ``[B,4,4]`` inverse intrinsics.

    Returns:
        ``[B,4,H*W]`` points ``(X, Y, Z, 1)`` in row-major pixel order.
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must be [B,1,H,W], got {list(depth.shape)}")
    batch, _, height, width = depth.shape
    _check_matrices("inv_K", inv_K, batch)
    pixels = pixel_grid(height, width, device=depth.device, dtype=depth.dtype)
    rays = inv_K[:, :3, :3] @ pixels  # [B,3,H*W]
    points = rays * depth.reshape(batch, 1, height * width)
    ones = torch.ones_like(points[:, :1])
    return torch.cat([points, ones], dim=1)


def project(
    points: Tensor,
    K: Tensor,
    T: Tensor,
    height: int,
    width: int,
    eps: float = 1e-7,
) -> Tensor:
    """Move points by ``T``, project them with ``K`` and normalise for ``grid_sample``.

    ``X' = T X``, ``p = K X'``, ``u = p_x / (p_z + eps)``, ``v = p_y / (p_z + eps)`` (Monodepth2's
    guard against a zero depth; ``eps=0`` is the authors' unguarded divide, spec Q10), then
    ``2u/(W-1) - 1`` and ``2v/(H-1) - 1``, the ``align_corners=True`` convention. Points are
    neither clamped nor masked: those behind the camera or outside the image give whatever
    coordinates the division yields.

    Args:
        points: ``[B,4,N]`` homogeneous points with ``N = H*W`` in row-major pixel order.
        K: ``[B,4,4]`` intrinsics of the target camera.
        T: ``[B,4,4]`` pose mapping the points' frame to the target camera's frame.
        height: target image height ``H``.
        width: target image width ``W``.
        eps: added to the projected depth before the division.

    Returns:
        ``[B,H,W,2]`` sampling grid, ``(x, y)`` in ``[-1, 1]`` inside the image.
    """
    if points.dim() != 3 or points.shape[1] != 4:
        raise ValueError(f"points must be [B,4,N], got {list(points.shape)}")
    batch, _, count = points.shape
    if count != height * width:
        raise ValueError(f"points hold N={count} points, expected H*W = {height}*{width}")
    _check_matrices("K", K, batch)
    _check_matrices("T", T, batch)
    camera_points = (K @ T)[:, :3, :] @ points  # [B,3,N]
    pixels = camera_points[:, :2] / (camera_points[:, 2:3] + eps)
    pixels = pixels.transpose(1, 2).reshape(batch, height, width, 2)
    return normalize_pixel_coordinates(pixels, height, width)
