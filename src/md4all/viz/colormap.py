"""Colour maps for disparity, dense depth and sparse LiDAR depth (all outputs RGB uint8)."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
from torch import Tensor

COLORMAPS = {
    "magma": cv2.COLORMAP_MAGMA,
    "plasma": cv2.COLORMAP_PLASMA,
    "turbo": cv2.COLORMAP_TURBO,
    "viridis": cv2.COLORMAP_VIRIDIS,
}


def _as_2d_array(values: np.ndarray | Tensor, name: str) -> np.ndarray:
    if isinstance(values, Tensor):
        values = values.detach().cpu().numpy()
    array = np.asarray(values, dtype=np.float64)
    while array.ndim > 2 and array.shape[0] == 1:
        array = array[0]
    if array.ndim != 2:
        raise ValueError(f"{name} must be [H,W] (or [1,H,W]), got shape {np.shape(values)}")
    return array


def _limit(given: float | None, good: np.ndarray, reduce: Callable[[np.ndarray], float]) -> float:
    if given is not None:
        return float(given)
    return float(reduce(good)) if good.size else 0.0


def colorize(
    values: np.ndarray | Tensor,
    vmin: float | None = None,
    vmax: float | None = None,
    cmap: str = "magma",
    invalid: np.ndarray | None = None,
) -> np.ndarray:
    """Map ``values [H,W]`` linearly from ``[vmin, vmax]`` to a colour map.

    Args:
        values: scalar image ``[H,W]`` (``[1,H,W]`` is squeezed).
        vmin, vmax: range mapped to the two ends of the map (values outside are clipped);
            default: min / max of the valid finite values.
        cmap: one of :data:`COLORMAPS` (magma, plasma, turbo, viridis).
        invalid: bool mask ``[H,W]``; these pixels, and non-finite values, are black.

    Returns:
        RGB ``uint8 [H,W,3]``.
    """
    if cmap not in COLORMAPS:
        raise ValueError(f"unknown colour map {cmap!r}; expected one of {sorted(COLORMAPS)}")
    array = _as_2d_array(values, "values")
    bad = ~np.isfinite(array)
    if invalid is not None:
        invalid = np.asarray(invalid, dtype=bool)
        if invalid.shape != array.shape:
            raise ValueError(f"invalid mask shape {invalid.shape} != values shape {array.shape}")
        bad |= invalid
    good = array[~bad]
    lo = _limit(vmin, good, np.min)
    span = _limit(vmax, good, np.max) - lo
    unit = np.clip((array - lo) / span, 0.0, 1.0) if span > 0 else np.zeros_like(array)
    levels = np.round(np.where(bad, 0.0, unit) * 255.0).astype(np.uint8)
    rgb = cv2.applyColorMap(levels, COLORMAPS[cmap])[..., ::-1].copy()
    rgb[bad] = 0
    return rgb


def colorize_disparity(disp: np.ndarray | Tensor, cmap: str = "plasma") -> np.ndarray:
    """Disparity ``[H,W]`` over ``[0, p95]`` (95th percentile, clipped), as the authors' test
    images (spec §11.2). Returns RGB ``uint8 [H,W,3]``."""
    array = _as_2d_array(disp, "disp")
    finite = array[np.isfinite(array)]
    vmax = float(np.percentile(finite, 95)) if finite.size else 0.0
    return colorize(array, vmin=0.0, vmax=vmax, cmap=cmap)


def _inverse_depth(depth: np.ndarray, min_depth: float, max_depth: float) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return 1.0 / np.clip(depth, min_depth, max_depth)


def colorize_depth(
    depth: np.ndarray | Tensor, max_depth: float, min_depth: float = 1.0, cmap: str = "magma"
) -> np.ndarray:
    """Dense depth ``[H,W]`` coloured by inverse depth on the fixed range
    ``[1/max_depth, 1/min_depth]``, so near is bright and images share one scale.
    Depth ≤ 0 or non-finite is black. Returns RGB ``uint8 [H,W,3]``."""
    if not 0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
    array = _as_2d_array(depth, "depth")
    invalid = ~(np.isfinite(array) & (array > 0))
    inv = _inverse_depth(np.where(invalid, max_depth, array), min_depth, max_depth)
    return colorize(inv, 1.0 / max_depth, 1.0 / min_depth, cmap=cmap, invalid=invalid)


def colorize_sparse_depth(
    depth_gt: np.ndarray | Tensor,
    max_depth: float,
    background: np.ndarray | None = None,
    radius: int = 1,
    min_depth: float = 1.0,
    cmap: str = "magma",
) -> np.ndarray:
    """Sparse GT depth ``[H,W]`` (0 = no point) drawn as dots over a dimmed image.

    Points with ``min_depth <= z <= max_depth`` (spec §10: 1..max) get the colour of
    :func:`colorize_depth`; far points are drawn first so near ones stay on top.

    Args:
        background: RGB ``uint8 [H,W,3]`` shown at 40 % brightness, or ``None`` for black.
        radius: dot radius in pixels (0 = single pixels).

    Returns:
        RGB ``uint8 [H,W,3]``.
    """
    if radius < 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    array = _as_2d_array(depth_gt, "depth_gt")
    height, width = array.shape
    if background is None:
        canvas = np.zeros((height, width, 3), dtype=np.uint8)
    else:
        background = np.asarray(background)
        if background.shape != (height, width, 3):
            raise ValueError(
                f"background must be [H,W,3] = {(height, width, 3)}, got {background.shape}"
            )
        canvas = (background.astype(np.float64) * 0.4).round().astype(np.uint8)
    finite = np.where(np.isfinite(array), array, 0.0)
    ys, xs = np.nonzero((finite >= min_depth) & (finite <= max_depth))
    if ys.size == 0:
        return canvas
    colours = colorize_depth(finite[ys, xs][None, :], max_depth, min_depth, cmap)[0]
    if radius == 0:
        canvas[ys, xs] = colours
        return canvas
    for i in np.argsort(-finite[ys, xs], kind="stable"):
        colour = tuple(int(c) for c in colours[i])
        cv2.circle(canvas, (int(xs[i]), int(ys[i])), radius, colour, thickness=-1)
    return canvas
