"""Disparity/depth conversion and view synthesis by inverse warping.

Two implementations compute the warp (``kernels``, see :data:`md4all.ops.KERNELS`): the fast
path, the default, with :mod:`md4all.geometry.camera`'s batched matrix products
(:func:`sampling_grid`), and the reference, a composition of ``kornia.geometry``
(:func:`sampling_grid_reference`: ``depth_to_3d_v2``, ``transform_points``, Monodepth2's guarded
divide, ``normalize_pixel_coordinates``; then ``remap``). The float64 parity tests pin the fast
path to the reference.
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from kornia.geometry.conversions import normalize_pixel_coordinates
from kornia.geometry.depth import depth_to_3d_v2
from kornia.geometry.linalg import transform_points
from kornia.geometry.transform import remap
from torch import Tensor

from md4all.geometry.camera import backproject, pixel_grid, project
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


def splat_depth(depth: Tensor, T: Tensor, K: Tensor, inv_K: Tensor, eps: float = 1e-3) -> Tensor:
    """Forward-warp (splat) a source view's depth into a target view.

    Every source pixel with depth > 0 is back-projected, moved by ``T`` and projected with
    ``K``; it lands on the nearest target pixel, where the nearest surface wins (z-buffer:
    ``scatter_reduce(..., "amin")``, so the result does not depend on the order of the points).
    Points behind the camera (``z <= eps``) or outside the image are dropped.

    Args:
        depth: ``[B,1,H,W]`` source depth (z), metres; 0 = no depth.
        T: ``[B,4,4]`` pose source camera -> target camera.
        K, inv_K: ``[B,4,4]`` intrinsics of both views and their inverse.
        eps: smallest target depth kept.

    Returns:
        ``[B,1,H,W]`` target-camera depth of the splatted points, 0 where none landed (holes:
        disocclusions, the image border, magnified surfaces).

    Example:
        >>> K = torch.tensor([[[2.0, 0, 1.5, 0], [0, 2.0, 1.0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]])
        >>> moved = torch.eye(4)[None].clone(); moved[0, 2, 3] = 1.0  # 1 m further away
        >>> splat_depth(torch.full((1, 1, 3, 4), 2.0), moved, K, torch.linalg.inv(K))[0, 0, 1, 1]
        tensor(3.)
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must be [B,1,H,W], got {list(depth.shape)}")
    batch, _, height, width = depth.shape
    count = height * width
    camera_points = (K @ T)[:, :3, :] @ backproject(depth, inv_K)  # [B,3,N]
    z = camera_points[:, 2]
    safe_z = z.clamp_min(eps)
    col = torch.round(camera_points[:, 0] / safe_z)
    row = torch.round(camera_points[:, 1] / safe_z)
    keep = ((z > eps) & (depth.reshape(batch, count) > 0) & (col >= 0) & (col <= width - 1)
            & (row >= 0) & (row <= height - 1))
    # Dropped points go to an extra bin past the image, cut off below.
    index = torch.where(keep, row * width + col, torch.full_like(col, count)).long()
    target = torch.full((batch, count + 1), float("inf"), dtype=depth.dtype, device=depth.device)
    target.scatter_reduce_(1, index, torch.where(keep, z, torch.full_like(z, float("inf"))),
                           reduce="amin")
    target = target[:, :count]
    target = torch.where(torch.isinf(target), torch.zeros_like(target), target)
    return target.reshape(batch, 1, height, width)


def resample_depth(depth_ref: Tensor, depth_key: Tensor, T: Tensor, K: Tensor,
                   inv_K: Tensor) -> tuple[Tensor, Tensor]:
    """A reference view's depth seen from the key view, dense (inverse warping).

    Each key pixel is back-projected with ``depth_key``, moved into the reference camera by
    ``T`` and projected; ``depth_ref`` is sampled there (bilinear), the reference point on that
    ray is moved back into the key camera and its z returned. Where ``depth_key`` and
    ``depth_ref`` describe the same static surface, the result equals ``depth_key``; occlusions,
    moving objects and disagreeing estimates show as differences.

    Args:
        depth_ref: ``[B,1,H,W]`` reference-view depth (e.g. the previous frame's), metres.
        depth_key: ``[B,1,H,W]`` key-view depth that finds the correspondences.
        T: ``[B,4,4]`` pose key camera -> reference camera.
        K, inv_K: ``[B,4,4]`` intrinsics and inverse.

    Returns:
        ``(depth [B,1,H,W], valid [B,1,H,W] bool)``: the key-camera depth of the reference
        estimate and where it exists (inside the reference image, in front of both cameras).
    """
    depth, valid, _ = resample_view(depth_ref, None, depth_key, T, K, inv_K)
    return depth, valid


@functools.lru_cache(maxsize=16)
def _view_grid(height: int, width: int, device: torch.device, dtype: torch.dtype
               ) -> tuple[Tensor, Tensor, Tensor]:
    """The key pixels ``[1,3,H*W]`` (:func:`pixel_grid`), ``G [1,3,3]`` that maps homogeneous
    pixels to ``grid_sample``'s ``align_corners=True`` coordinates, and ``G^-1`` (read-only)."""
    su, sv = 2.0 / max(width - 1, 1), 2.0 / max(height - 1, 1)
    G = torch.tensor([[su, 0.0, -1.0], [0.0, sv, -1.0], [0.0, 0.0, 1.0]], device=device,
                     dtype=dtype)[None]
    inv_G = torch.tensor([[1 / su, 0.0, 1 / su], [0.0, 1 / sv, 1 / sv], [0.0, 0.0, 1.0]],
                         device=device, dtype=dtype)[None]
    return pixel_grid(height, width, device=device, dtype=dtype), G, inv_G


def resample_view(depth_ref: Tensor, image_ref: Tensor | None, depth_key: Tensor, T: Tensor,
                  K: Tensor, inv_K: Tensor, inv_T: Tensor | None = None
                  ) -> tuple[Tensor, Tensor, Tensor | None]:
    """:func:`resample_depth` and the reference image on the same grid, in one sampling.

    Args:
        image_ref: ``[B,C,H,W]`` the reference image, or None.
        inv_T: ``[B,4,4]`` the inverse of ``T`` where the caller has it (else computed).
        (the others as :func:`resample_depth`)

    Returns:
        ``(depth, valid, image)``: as :func:`resample_depth`, and ``image_ref`` resampled onto
        the key view (bilinear, border padding: :func:`warp_image`'s values where valid), or
        None.
    """
    if depth_ref.shape != depth_key.shape or depth_key.dim() != 4 or depth_key.shape[1] != 1:
        raise ValueError(f"depth_ref and depth_key must both be [B,1,H,W], got "
                         f"{list(depth_ref.shape)} and {list(depth_key.shape)}")
    if image_ref is not None and (image_ref.dim() != 4 or image_ref.shape[0] != depth_key.shape[0]
                                  or image_ref.shape[-2:] != depth_key.shape[-2:]):
        raise ValueError(f"image_ref must be [B,C,H,W] with the depth's B, H, W "
                         f"{[depth_key.shape[0], *depth_key.shape[-2:]]}, got "
                         f"{list(image_ref.shape)}")
    batch, _, height, width = depth_key.shape
    pixels_key, G, inv_G = _view_grid(height, width, depth_key.device, depth_key.dtype)
    # the key pixels in the reference camera, in grid units times z: z_key * M [u, v, 1] + t
    GKT = G @ (K @ T)[:, :3]  # [B,3,4]
    rays = (GKT[:, :, :3] @ inv_K[:, :3, :3]) @ pixels_key  # [B,3,N]
    in_ref = torch.addcmul(GKT[:, :, 3:], depth_key.reshape(batch, 1, height * width), rays)
    z_ref = in_ref[:, 2:3]
    grid = in_ref[:, :2] / z_ref.clamp_min(1e-6)  # [B,2,N] grid_sample's [-1, 1], corners
    inside = (grid.abs() <= 1 + 1e-4).all(dim=1, keepdim=True)
    source = depth_ref if image_ref is None else torch.cat([depth_ref, image_ref], dim=1)
    sampled_all = F.grid_sample(source, grid.transpose(1, 2).reshape(batch, height, width, 2),
                                mode="bilinear", padding_mode="border", align_corners=True)
    sampled = sampled_all[:, :1].reshape(batch, 1, height * width)
    # the reference point back in the key camera: z_key = sampled * (c . [g_u, g_v, 1]) + d,
    # with (c, d) the key-z row of T^-1 applied to the reference ray K^-1 G^-1 [g_u, g_v, 1]
    back = (torch.linalg.inv(T) if inv_T is None else inv_T)[:, 2:3, :]  # [B,1,4]
    c = back[:, :, :3] @ inv_K[:, :3, :3] @ inv_G  # [B,1,3]
    in_key = torch.addcmul(back[:, :, 3:], sampled, torch.baddbmm(c[:, :, 2:], c[:, :, :2], grid))
    valid = inside & (z_ref > 1e-6) & (sampled > 0) & (in_key > 1e-6)
    depth = torch.where(valid, in_key, 0.0)
    image = None if image_ref is None else sampled_all[:, 1:]
    return depth.reshape(batch, 1, height, width), valid.reshape(batch, 1, height, width), image
