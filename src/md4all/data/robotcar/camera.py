"""Camera side of RobotCar: GBRG demosaic, LUT undistortion, projection, crop (A.11-A.12).

The maths follows the SDK (``image.load_image``, ``CameraModel.undistort/project``) and md4all
(``map_pointcloud_to_image``: round, keep the nearest point per pixel, Q16), written anew with
numpy and OpenCV.
"""

from __future__ import annotations

import cv2
import numpy as np

from md4all.data.robotcar.formats import CameraModel

BONNET_FRACTION = 0.2  # the bottom 20 % of the image shows the ego bonnet (spec §3.5)

_KERNEL_G = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]], dtype=np.float64) / 4.0
_KERNEL_RB = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], dtype=np.float64) / 4.0


def bayer_masks(shape: tuple[int, int], pattern: str = "gbrg") -> dict[str, np.ndarray]:
    """Boolean ``[H,W]`` masks of the R, G and B sites of a 2x2 Bayer ``pattern``.

    The pattern letters give the tile at (0,0), (0,1), (1,0), (1,1): ``gbrg`` is row 0 = G B,
    row 1 = R G.
    """
    pattern = pattern.lower()
    if sorted(pattern) != ["b", "g", "g", "r"]:
        raise ValueError(f"Bayer pattern must be a permutation of 'rggb', got {pattern!r}")
    rows = np.arange(shape[0])[:, None] % 2
    cols = np.arange(shape[1])[None, :] % 2
    masks = {c: np.zeros(shape, dtype=bool) for c in "rgb"}
    for index, channel in enumerate(pattern):
        masks[channel] |= (rows == index // 2) & (cols == index % 2)
    return masks


def demosaic(raw: np.ndarray, pattern: str = "gbrg") -> np.ndarray:
    """Bilinear demosaic of a Bayer mosaic (colour_demosaicing's bilinear maths).

    Args:
        raw: ``[H,W]`` mosaic (any numeric dtype, e.g. uint8 0-255).

    Returns:
        ``[H,W,3]`` float64 RGB in the input's scale; borders use 'reflect' (d c b a | a b c d).
    """
    if raw.ndim != 2:
        raise ValueError(f"expected an [H,W] Bayer mosaic, got shape {raw.shape}")
    cfa = raw.astype(np.float64)
    masks = bayer_masks(cfa.shape, pattern)
    planes = []
    for channel in "rgb":
        kernel = _KERNEL_G if channel == "g" else _KERNEL_RB
        planes.append(cv2.filter2D(cfa * masks[channel], -1, kernel,
                                   borderType=cv2.BORDER_REFLECT))
    return np.stack(planes, axis=-1)


def undistort(image: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Resample ``image`` at the LUT positions, bilinearly (SDK ``CameraModel.undistort``).

    Output pixel ``n = row * W + col`` takes the source value at ``lut[n] = (u, v)`` (0-based
    column, row). Positions outside ``[0, W-1] x [0, H-1]`` give 0, as ``map_coordinates`` with
    ``order=1, mode='constant'`` does.

    Args:
        image: ``[H,W,C]`` array; lut: ``[H*W,2]``.

    Returns:
        ``[H,W,C]`` with the input's dtype (a float -> int cast truncates, as the SDK's does).
    """
    if image.ndim != 3:
        raise ValueError(f"expected an [H,W,C] image, got shape {image.shape}")
    height, width = image.shape[:2]
    if lut.shape != (height * width, 2):
        raise ValueError(
            f"distortion LUT has {lut.shape[0]} entries, the image {width}x{height} needs "
            f"{height * width} (is the camera model for this image size?)"
        )
    u, v = lut[:, 0], lut[:, 1]
    inside = (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    u0 = np.clip(np.floor(u), 0, max(width - 2, 0)).astype(np.int64)
    v0 = np.clip(np.floor(v), 0, max(height - 2, 0)).astype(np.int64)
    du = np.clip(u - u0, 0.0, 1.0)[:, None]
    dv = np.clip(v - v0, 0.0, 1.0)[:, None]
    u1 = np.minimum(u0 + 1, width - 1)
    v1 = np.minimum(v0 + 1, height - 1)
    src = image.astype(np.float64)
    value = ((1 - dv) * ((1 - du) * src[v0, u0] + du * src[v0, u1])
             + dv * ((1 - du) * src[v1, u0] + du * src[v1, u1]))
    value[~inside] = 0.0
    return value.reshape(image.shape).astype(image.dtype)


def load_rgb(raw: np.ndarray, model: CameraModel) -> np.ndarray:
    """Raw GBRG mosaic ``[H,W]`` -> demosaiced, undistorted ``[H,W,3]`` uint8 RGB (A.12).

    The float result is truncated to uint8 (``astype``), as the SDK's ``load_image`` does.
    """
    rgb = demosaic(raw, "gbrg")
    if model.lut is not None:
        rgb = undistort(rgb, model.lut)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def crop_height(height: int) -> int:
    """Rows kept by the bonnet crop: 960 -> 768 (the top 80 %)."""
    return int(round(height * (1.0 - BONNET_FRACTION)))


def project(points: np.ndarray, model: CameraModel, image_size: tuple[int, int]
            ) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points (x forward, y right, z down) into the image (A.11.4).

    md4all calls the SDK with ``image_size = (H-1, W-1)``: kept are points with image
    z >= 0 (z = 0 gives inf and is dropped) and ``0.5 <= u <= W-1``, ``0.5 <= v <= H-1``.

    Args:
        points: ``[3,N]`` or ``[4,N]`` (homogeneous) in the camera x-forward frame.
        image_size: ``(H, W)`` of the full image.

    Returns:
        ``uv`` ``[2,M]`` float64 and ``depth`` ``[M]`` (distance along the optical axis).
    """
    height, width = image_size
    xyz = np.asarray(points, dtype=np.float64)[:3]
    homogeneous = np.vstack([xyz, np.ones((1, xyz.shape[1]))])
    image = np.linalg.solve(model.G_camera_image, homogeneous)[:3]
    x, y, z = image
    front = z > 0
    x, y, z = x[front], y[front], z[front]
    u = model.fx * x / z + model.cx
    v = model.fy * y / z + model.cy
    keep = (u >= 0.5) & (u <= width - 1) & (v >= 0.5) & (v <= height - 1)
    return np.stack([u[keep], v[keep]]), z[keep]


def depth_image(uv: np.ndarray, depth: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Rasterise projected points: round to the nearest pixel, nearest depth wins (Q16).

    Returns:
        ``[1,H,W]`` float32 depth in metres, 0 where no point falls.
    """
    height, width = image_size
    cols = np.round(uv[0]).astype(np.int64)
    rows = np.round(uv[1]).astype(np.int64)
    buffer = np.full((height, width), np.inf)
    np.minimum.at(buffer, (rows, cols), depth)
    return np.where(np.isfinite(buffer), buffer, 0.0).astype(np.float32)[None]
