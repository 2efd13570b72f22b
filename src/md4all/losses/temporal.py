"""Temporal consistency between the depths of two frames of a sequence (a training option).

The reference frame's depth is carried into the key view with the predicted pose
(:func:`md4all.geometry.warping.resample_depth`) and compared with the key depth, per pixel
``|d_carried - d_key| / (d_carried + d_key)`` (symmetric, bounded by 1), averaged over the
pixels the reference view sees.
"""

from __future__ import annotations

from torch import Tensor

from md4all.geometry.warping import resample_depth


def temporal_consistency_loss(depth_key: Tensor, depth_ref: Tensor, T: Tensor, K: Tensor,
                              inv_K: Tensor) -> Tensor:
    """Mean symmetric relative difference of the key depth and the carried reference depth.

    Args:
        depth_key: ``[B,1,H,W]`` key-frame depth, metres.
        depth_ref: ``[B,1,H,W]`` reference-frame depth.
        T: ``[B,4,4]`` pose key camera -> reference camera.
        K, inv_K: ``[B,4,4]`` intrinsics at ``H x W`` and inverse.

    Returns:
        A scalar; 0 where the two depths describe the same static scene under ``T``.

    Example:
        >>> import torch
        >>> K = torch.tensor([[[20.0, 0, 11.5, 0], [0, 20.0, 7.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]])
        >>> d = torch.full((1, 1, 16, 24), 5.0)
        >>> round(float(temporal_consistency_loss(d, 1.5 * d, torch.eye(4)[None], K,
        ...                                       torch.linalg.inv(K))), 4)
        0.2
    """
    carried, valid = resample_depth(depth_ref, depth_key, T, K, inv_K)
    difference = (carried - depth_key).abs() / (carried + depth_key).clamp_min(1e-6)
    mask = valid.to(difference.dtype)
    return (difference * mask).sum() / mask.sum().clamp_min(1.0)
