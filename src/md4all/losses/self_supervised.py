"""The self-supervised objective: photometric + smoothness + velocity (spec §8.1-§8.4).

``L = w_p * L_photo + w_s * L_smooth + w_v * L_vel``; a term whose weight is 0 is not computed.
All decoder scales are upsampled to the input size and warped with the full-resolution
intrinsics and images (spec §7), as in the authors' code.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from md4all.geometry.warping import warp_image
from md4all.losses.photometric import (
    KeyStatistics,
    key_statistics,
    min_reprojection,
    photometric_error,
)
from md4all.losses.smoothness import edge_aware_smoothness
from md4all.losses.velocity import velocity_loss
from md4all.ops import check_kernels
from md4all.ops import compiled as compiled_kernel

_UPSAMPLE_MODES = ("nearest", "nearest-exact", "bilinear", "bicubic", "area")
_PADDING_MODES = ("zeros", "border", "reflection")
_IDENTITY_NOISE = 1e-5
_MIN_DISP = 1e-6


def upsample_to(disp: Tensor, height: int, width: int, mode: str = "nearest") -> Tensor:
    """Resize a ``[B,1,h,w]`` disparity to ``[B,1,H,W]`` (no-op when already that size)."""
    if disp.shape[-2:] == (height, width):
        return disp
    align_corners = False if mode in ("bilinear", "bicubic") else None
    return F.interpolate(disp, size=(height, width), mode=mode, align_corners=align_corners)


class SelfSupervisedLoss(nn.Module):
    """Monodepth2-style multi-view loss with md4all's velocity term.

    Args:
        photometric_weight: weight ``w_p`` of the photometric term.
        smoothness_weight: weight ``w_s`` of the edge-aware smoothness term.
        velocity_weight: weight ``w_v`` of the velocity term (needs ``pose_gt``).
        ssim_weight: ``alpha`` of the SSIM part of the photometric error.
        automask: include the unwarped (identity) errors in the per-pixel minimum.
        identity_tiebreak: add Monodepth2's ``1e-5 * randn`` to the identity errors (the
            authors' code does not, spec Q10).
        smoothness_scale_weighting: weight scale ``s`` of the smoothness by ``1/2^s`` (the
            authors' code does, although every scale is at full resolution, spec Q11).
        upsample_mode: ``F.interpolate`` mode that brings every scale to the input size.
        padding_mode: ``grid_sample`` padding of the warp.
        compiled: run the photometric error's element-wise stages, the warps' sampling grids
            and the smoothness as ``torch.compile``-d kernels (set by ``run.compile=true``).
            Same values up to float rounding. With ``kernels="reference"`` only the smoothness
            is compiled.
        kernels: ``"fast"`` (the hand-fused SSIM and warp kernels, the default: measured
            faster, README "Benchmark") or ``"reference"`` (their kornia composition, plain
            autograd); same values up to float rounding (:data:`md4all.ops.KERNELS`).
    """

    def __init__(
        self,
        photometric_weight: float = 1.0,
        smoothness_weight: float = 1e-3,
        velocity_weight: float = 0.02,
        ssim_weight: float = 0.85,
        automask: bool = True,
        identity_tiebreak: bool = False,
        smoothness_scale_weighting: bool = True,
        upsample_mode: str = "nearest",
        padding_mode: str = "zeros",
        compiled: bool = False,
        kernels: str = "fast",
    ) -> None:
        super().__init__()
        weights = {
            "photometric_weight": photometric_weight,
            "smoothness_weight": smoothness_weight,
            "velocity_weight": velocity_weight,
        }
        for name, value in weights.items():
            if value < 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        if not any(value > 0 for value in weights.values()):
            raise ValueError("SelfSupervisedLoss needs at least one positive weight")
        if not 0 <= ssim_weight <= 1:
            raise ValueError(f"ssim_weight must lie in [0, 1], got {ssim_weight}")
        if upsample_mode not in _UPSAMPLE_MODES:
            raise ValueError(
                f"upsample_mode must be one of {_UPSAMPLE_MODES}, got {upsample_mode!r}"
            )
        if padding_mode not in _PADDING_MODES:
            raise ValueError(f"padding_mode must be one of {_PADDING_MODES}, got {padding_mode!r}")
        check_kernels(kernels)
        self.photometric_weight = photometric_weight
        self.smoothness_weight = smoothness_weight
        self.velocity_weight = velocity_weight
        self.ssim_weight = ssim_weight
        self.automask = automask
        self.identity_tiebreak = identity_tiebreak
        self.smoothness_scale_weighting = smoothness_scale_weighting
        self.upsample_mode = upsample_mode
        self.padding_mode = padding_mode
        self.compiled = compiled
        self.kernels = kernels

    def forward(
        self,
        images: dict[int, Tensor],
        disps: list[Tensor],
        poses: dict[int, Tensor],
        K: Tensor,
        inv_K: Tensor,
        pose_gt: dict[int, Tensor] | None = None,
    ) -> dict[str, Tensor]:
        """Compute the weighted loss and its terms.

        Args:
            images: frame id -> ``[B,3,H,W]`` clean image in ``[0, 1]``; ``0`` is the key frame,
                the other ids (e.g. -1, +1) are the reference frames.
            disps: per decoder scale ``s`` a ``[B,1,H/2^s,W/2^s]`` scaled disparity (1/m).
            poses: reference id -> ``[B,4,4]`` predicted pose key -> reference.
            K: ``[B,4,4]`` intrinsics at ``H x W``.
            inv_K: ``[B,4,4]`` inverse intrinsics.
            pose_gt: reference id -> ``[B,4,4]`` GT pose, needed when ``velocity_weight > 0``.

        Returns:
            Scalars ``"loss"`` (weighted total) and, for each positive weight, ``"photometric"``,
            ``"smoothness"``, ``"velocity"`` (unweighted). With the photometric term also
            ``"automask_fraction"`` (detached): the share of scale-0 pixels whose minimum was
            an identity error (0 without ``automask``).
        """
        key = self._key_image(images)
        refs = sorted(fid for fid in images if fid != 0)
        terms: dict[str, Tensor] = {}
        total = key.new_zeros(())
        needs_disps = self.photometric_weight > 0 or self.smoothness_weight > 0
        full_disps = self._upsampled(disps, key) if needs_disps else []
        if self.photometric_weight > 0:
            if not refs:
                raise ValueError(
                    "images holds only the key frame 0; the photometric term needs reference frames"
                )
            missing = [fid for fid in refs if fid not in poses]
            if missing:
                raise ValueError(f"poses lacks reference frames {missing} (has {sorted(poses)})")
            photometric, fraction = self._photometric(images, refs, full_disps, poses, K, inv_K)
            terms["photometric"] = photometric
            terms["automask_fraction"] = fraction
            total = total + self.photometric_weight * photometric
        if self.smoothness_weight > 0:
            terms["smoothness"] = self._smoothness(full_disps, key)
            total = total + self.smoothness_weight * terms["smoothness"]
        if self.velocity_weight > 0:
            if pose_gt is None:
                raise ValueError("velocity_weight > 0 needs pose_gt (GT poses key -> frame)")
            terms["velocity"] = velocity_loss(poses, pose_gt)
            total = total + self.velocity_weight * terms["velocity"]
        return {"loss": total, **terms}

    @staticmethod
    def _key_image(images: dict[int, Tensor]) -> Tensor:
        """Return ``images[0]`` after checking it is ``[B,3,H,W]``."""
        if 0 not in images:
            raise ValueError(f"images must hold the key frame 0, has {sorted(images)}")
        key = images[0]
        if key.dim() != 4:
            raise ValueError(f"images[0] must be [B,3,H,W], got {list(key.shape)}")
        return key

    def _upsampled(self, disps: list[Tensor], key: Tensor) -> list[Tensor]:
        """Every scale's disparity at the key image's size, ``[B,1,H,W]`` each."""
        if not disps:
            raise ValueError("disps must hold at least one scale")
        height, width = key.shape[-2:]
        out = []
        for scale, disp in enumerate(disps):
            if disp.dim() != 4 or disp.shape[:2] != (key.shape[0], 1):
                raise ValueError(
                    f"disps[{scale}] must be [B,1,h,w] with B={key.shape[0]}, "
                    f"got {list(disp.shape)}"
                )
            out.append(upsample_to(disp, height, width, self.upsample_mode))
        return out

    def _identity_errors(self, images: dict[int, Tensor], refs: list[int],
                         key: KeyStatistics | Tensor) -> list[Tensor]:
        """Errors of the unwarped references, shared by all scales, ``[B,1,H,W]`` each."""
        return [photometric_error(images[fid], key, self.ssim_weight, self.compiled,
                                  self.kernels) for fid in refs]

    def _photometric(
        self,
        images: dict[int, Tensor],
        refs: list[int],
        full_disps: list[Tensor],
        poses: dict[int, Tensor],
        K: Tensor,
        inv_K: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """Mean over scales of the per-pixel min-reprojection error; plus the automask share."""
        key = images[0]
        # The key gets no gradient; on the fast kernels its SSIM statistics serve every
        # comparison below (2 x scales warps + identity).
        key_stats = key_statistics(key.detach()) if self.kernels == "fast" else key.detach()
        identity = self._identity_errors(images, refs, key_stats) if self.automask else []
        per_scale = []
        fraction = key.new_zeros(())
        for scale, disp in enumerate(full_disps):
            depth = 1.0 / disp.clamp(min=_MIN_DISP)
            errors = []
            for i, fid in enumerate(refs):
                warped = warp_image(images[fid], depth, poses[fid], K, inv_K, self.padding_mode,
                                    self.compiled, self.kernels)
                errors.append(photometric_error(warped, key_stats, self.ssim_weight,
                                                self.compiled, self.kernels))
                if self.automask:
                    noisy = identity[i]
                    if self.identity_tiebreak:
                        noisy = noisy + _IDENTITY_NOISE * torch.randn_like(noisy)
                    errors.append(noisy)
            minimum, index = min_reprojection(errors)
            per_scale.append(minimum.mean())
            if scale == 0 and self.automask:
                fraction = (index % 2 == 1).to(key.dtype).mean().detach()
        return torch.stack(per_scale).mean(), fraction

    def _smoothness(self, full_disps: list[Tensor], key: Tensor) -> Tensor:
        """Mean over scales of the edge-aware term, scale ``s`` weighted ``1/2^s`` if enabled."""
        smoothness = (compiled_kernel(edge_aware_smoothness) if self.compiled
                      else edge_aware_smoothness)
        per_scale = []
        for scale, disp in enumerate(full_disps):
            weight = 1.0 / 2**scale if self.smoothness_scale_weighting else 1.0
            per_scale.append(weight * smoothness(disp, key))
        return torch.stack(per_scale).mean()
