"""Rigid transforms from the pose network's 6-vector (spec §6.2)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

ROTATION_MODES = ("euler", "axisangle")


def _skew(v: Tensor) -> Tensor:
    """``[B,3] -> [B,3,3]`` cross-product matrix ``[v]_x``."""
    x, y, z = v.unbind(dim=1)
    zero = torch.zeros_like(x)
    rows = [zero, -z, y, z, zero, -x, -y, x, zero]
    return torch.stack(rows, dim=1).view(-1, 3, 3)


def euler_to_matrix(angles: Tensor) -> Tensor:
    """``[B,3]`` angles (x, y, z) in radians -> ``R = Rx @ Ry @ Rz`` ``[B,3,3]`` (authors' rule).

    Each factor is the right-handed rotation about its axis, e.g.
    ``Rz = [[cos z, -sin z, 0], [sin z, cos z, 0], [0, 0, 1]]``.
    """
    (cx, cy, cz), (sx, sy, sz) = torch.cos(angles).unbind(1), torch.sin(angles).unbind(1)
    one, zero = torch.ones_like(cx), torch.zeros_like(cx)
    rx = torch.stack([one, zero, zero, zero, cx, -sx, zero, sx, cx], dim=1).view(-1, 3, 3)
    ry = torch.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], dim=1).view(-1, 3, 3)
    rz = torch.stack([cz, -sz, zero, sz, cz, zero, zero, zero, one], dim=1).view(-1, 3, 3)
    return rx @ ry @ rz


def axisangle_to_matrix(axisangle: Tensor) -> Tensor:
    """``[B,3]`` axis * angle -> ``[B,3,3]`` by Rodrigues' formula (Monodepth2's maths).

    Written as ``I + sin(t)/t K + (1 - cos t)/t^2 K^2`` with ``K = [v]_x``, ``t = |v|``, using
    ``sinc`` so that it is exact and differentiable at ``v = 0``.
    """
    theta = torch.linalg.vector_norm(axisangle, dim=1)[:, None, None]
    k = _skew(axisangle)
    a = torch.sinc(theta / math.pi)
    b = 0.5 * torch.sinc(theta / (2 * math.pi)) ** 2
    eye = torch.eye(3, dtype=axisangle.dtype, device=axisangle.device).expand_as(k)
    return eye + a * k + b * (k @ k)


def pose_vec_to_matrix(
    rotation: Tensor, translation: Tensor, rotation_mode: str = "euler"
) -> Tensor:
    """Rotation ``[B,3]`` and translation ``[B,3]`` -> ``T = [R | t]`` ``[B,4,4]``.

    ``T @ [X, 1]`` rotates first, then translates. ``rotation_mode`` "euler" reads the rotation as
    angles (x, y, z) with ``R = Rx Ry Rz`` (the authors' code); "axisangle" as Monodepth2's
    axis-angle vector.
    """
    if rotation.dim() != 2 or rotation.shape[1] != 3 or translation.shape != rotation.shape:
        raise ValueError(
            f"need rotation and translation [B,3], got {list(rotation.shape)} and "
            f"{list(translation.shape)}"
        )
    if rotation_mode == "euler":
        rot = euler_to_matrix(rotation)
    elif rotation_mode == "axisangle":
        rot = axisangle_to_matrix(rotation)
    else:
        raise ValueError(f"rotation_mode must be one of {ROTATION_MODES}, got {rotation_mode!r}")
    bottom = rot.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(rot.shape[0], 1, 4)
    top = torch.cat([rot, translation[:, :, None]], dim=2)
    return torch.cat([top, bottom], dim=1)


def invert_pose(transform: Tensor) -> Tensor:
    """Inverse of rigid transforms ``[B,4,4]``: ``[R^T | -R^T t]``."""
    if transform.dim() != 3 or transform.shape[1:] != (4, 4):
        raise ValueError(f"need transforms [B,4,4], got {list(transform.shape)}")
    rot_t = transform[:, :3, :3].transpose(1, 2)
    trans = -rot_t @ transform[:, :3, 3:]
    top = torch.cat([rot_t, trans], dim=2)
    return torch.cat([top, transform[:, 3:, :]], dim=1)
