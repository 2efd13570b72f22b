"""Disparity/depth conversion and view synthesis by inverse warping.

Two implementations compute the warp (``kernels``, see :data:`md4all.ops.KERNELS`): the fast
path, the default, with :mod:`md4all.geometry.camera`'s batched matrix products
(:func:`sampling_grid`), and the reference, a composition of ``kornia.geometry``
(:func:`sampling_grid_reference`: ``depth_to_3d_v2``, ``transform_points``, Monodepth2's guarded
divide, ``normalize_pixel_coordinates``; then ``remap``). The float64 parity tests pin the fast
path to the reference.
"""

from __future__ import annotations

import torch.nn.functional as F
from kornia.geometry.conversions import normalize_pixel_coordinates
from kornia.geometry.depth import depth_to_3d_v2
from kornia.geometry.linalg import transform_points
from kornia.geometry.transform import remap
from torch import Tensor

from md4all.geometry.camera import backproject, project
from md4all.ops import check_kernels
from md4all.ops import compiled as compiled_kernel

#: Added to the projected depth before the division (Monodepth2's guard, spec Q10).
PROJECTION_EPS = 1e-7


def disp_to_depth(disp: Tensor, min_depth: float, max_depth: float) -> tuple[Tensor, Tensor]:
    """Map a sigmoid output in [0, 1] to (scaled disparity, depth), Monodepth2's rule (spec §6.1).

    ``scaled = 1/max_depth + (1/min_depth - 1/max_depth) * disp`` and ``depth = 1 / scaled``,
    so ``disp = 0`` gives ``max_depth`` and ``disp = 1`` gives ``min_depth``.

    Args:
        disp: sigmoid output, any shape (typically ``[B,1,H,W]``).
        min_depth: smallest representable depth in metres (> 0).
        max_depth: largest representable depth in metres (> min_depth).
    """
    if not 0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth} and {max_depth}")
    min_disp = 1.0 / max_depth
    max_disp = 1.0 / min_depth
    scaled_disp = min_disp + (max_disp - min_disp) * disp
    return scaled_disp, 1.0 / scaled_disp


def sampling_grid(depth: Tensor, T: Tensor, K: Tensor, inv_K: Tensor) -> Tensor:
    """Where each key pixel lands in the reference view, ``[B,H,W,2]`` in ``grid_sample``'s
    [-1, 1] coordinates: ``depth [B,1,H,W]`` back-projected, moved by ``T``, projected by ``K``.
    """
    height, width = depth.shape[-2:]
    return project(backproject(depth, inv_K), K, T, height, width, eps=PROJECTION_EPS)


def sampling_grid_reference(depth: Tensor, T: Tensor, K: Tensor) -> Tensor:
    """:func:`sampling_grid` composed from ``kornia.geometry``, ``[B,H,W,2]``.

    ``depth [B,1,H,W]`` is lifted to camera points along kornia's pixel rays (integer pixel
    centres; the rays come from ``K`` ``[B,4,4]``, which must have no skew), moved by ``T``
    ``[B,4,4]`` and projected with ``K``; the division by the projected depth carries
    Monodepth2's ``+ eps`` (kornia's ``convert_points_from_homogeneous`` divides exactly), and
    the pixels are normalised for ``grid_sample(..., align_corners=True)``.
    """
    batch, _, height, width = depth.shape
    camera_matrix = K[:, :3, :3]
    points = depth_to_3d_v2(depth[:, 0], camera_matrix).reshape(batch, height * width, 3)
    moved = transform_points(T, points)  # [B,N,3] in the reference camera's frame
    projected = moved @ camera_matrix.transpose(1, 2)  # [B,N,3] rows (z u, z v, z)
    pixels = projected[..., :2] / (projected[..., 2:] + PROJECTION_EPS)
    return normalize_pixel_coordinates(pixels.reshape(batch, height, width, 2), height, width)


def warp_image(
    image: Tensor,
    depth: Tensor,
    T: Tensor,
    K: Tensor,
    inv_K: Tensor,
    padding_mode: str = "zeros",
    compiled: bool = False,
    kernels: str = "fast",
) -> Tensor:
    """Synthesise the key view from a reference image by inverse warping (spec §7).

    Every key pixel is back-projected with its depth, moved into the reference camera by ``T``
    (key-camera -> reference-camera coordinates), projected with ``K`` and the reference image
    is sampled there bilinearly with ``align_corners=True``.

    Args:
        image: ``[B,C,H,W]`` reference image.
        depth: ``[B,1,H,W]`` depth of the key view, in metres.
        T: ``[B,4,4]`` pose key -> reference.
        K: ``[B,4,4]`` intrinsics at this resolution (shared by both views).
        inv_K: ``[B,4,4]`` inverse of ``K``.
        padding_mode: ``grid_sample`` padding for pixels that leave the reference image
            (``"zeros"``, ``"border"`` or ``"reflection"``).
        compiled: compute the sampling grid with a ``torch.compile``-d kernel (same values up
            to float rounding; ``run.compile=true``). ``grid_sample`` stays eager. Fast
            kernels only.
        kernels: ``"fast"`` (:func:`sampling_grid` and ``grid_sample``) or ``"reference"``
            (:func:`sampling_grid_reference` and kornia's ``remap``; ``inv_K`` is unused and
            ``T``'s last row, constant for a rigid pose, gets a gradient the fast path leaves
            at zero).

    Returns:
        ``[B,C,H,W]`` the reference image resampled onto the key view.
    """
    if image.dim() != 4 or depth.dim() != 4 or image.shape[-2:] != depth.shape[-2:]:
        raise ValueError(
            f"image [B,C,H,W] and depth [B,1,H,W] must share H and W, "
            f"got {list(image.shape)} and {list(depth.shape)}"
        )
    if image.shape[0] != depth.shape[0]:
        raise ValueError(
            f"image and depth batch sizes differ: {image.shape[0]} vs {depth.shape[0]}"
        )
    check_kernels(kernels)
    if kernels == "reference":
        grid = sampling_grid_reference(depth, T, K)
        return remap(image, grid[..., 0], grid[..., 1], mode="bilinear",
                     padding_mode=padding_mode, align_corners=True, normalized_coordinates=True)
    grid = (compiled_kernel(sampling_grid) if compiled else sampling_grid)(depth, T, K, inv_K)
    return F.grid_sample(
        image, grid, mode="bilinear", padding_mode=padding_mode, align_corners=True
    )
