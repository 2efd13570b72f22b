"""Velocity supervision: match the length of the predicted translation to the GT (spec §8.4)."""

from __future__ import annotations

import torch
from torch import Tensor


def velocity_loss(pred_poses: dict[int, Tensor], gt_poses: dict[int, Tensor]) -> Tensor:
    """Mean over frame ids and batch of ``| ||t_pred||_2 - ||t_gt||_2 |``.

    Only the lengths of the translation columns ``T[:, :3, 3]`` are compared, which gives the
    self-supervised model its metric scale (PackNet-SfM's velocity loss).

    Args:
        pred_poses: frame id -> ``[B,4,4]`` predicted pose (key -> frame).
        gt_poses: frame id -> ``[B,4,4]`` ground-truth pose; must hold every id of ``pred_poses``.

    Returns:
        scalar tensor.
    """
    if not pred_poses:
        raise ValueError("velocity_loss needs at least one predicted pose")
    missing = sorted(set(pred_poses) - set(gt_poses))
    if missing:
        raise ValueError(
            f"velocity_loss: gt_poses lacks frame ids {missing} (has {sorted(gt_poses)})"
        )
    per_frame = []
    for fid, pred in pred_poses.items():
        gt = gt_poses[fid]
        if pred.shape != gt.shape or pred.dim() != 3 or pred.shape[1:] != (4, 4):
            raise ValueError(
                f"poses for frame {fid} must both be [B,4,4], got "
                f"{list(pred.shape)} and {list(gt.shape)}"
            )
        pred_speed = torch.linalg.vector_norm(pred[:, :3, 3], dim=1)
        gt_speed = torch.linalg.vector_norm(gt[:, :3, 3].to(pred.dtype), dim=1)
        per_frame.append((pred_speed - gt_speed).abs().mean())
    return torch.stack(per_frame).mean()
