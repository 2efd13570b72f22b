"""Supervised depth losses of AdaBins (spec A.5) on sparse LiDAR GT: SILog and bin-centre Chamfer.

Only valid GT pixels (``min_depth < gt``, and ``gt <= max_depth`` when a cap is set) take part:
invalid pixels are removed by boolean indexing *before* any log, so their gradient is exactly 0
and a non-positive prediction there cannot produce NaN.
"""

from __future__ import annotations

import logging

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from md4all.ops import bin_centers

log = logging.getLogger(__name__)

_SQRT_FLOOR = 1e-12  # SILog's sqrt argument floor (only a perfect fit reaches it)


def valid_depth_mask(gt: Tensor, min_depth: float = 1e-3, max_depth: float | None = None) -> Tensor:
    """``gt > min_depth`` (and ``gt <= max_depth`` if given), same shape; 0 = no LiDAR point."""
    mask = gt > min_depth
    if max_depth is not None:
        mask = mask & (gt <= max_depth)
    return mask


def upsample_to(pred: Tensor, gt: Tensor) -> Tensor:
    """Bilinearly resize ``pred [B,1,h,w]`` to the size of ``gt [B,1,H,W]`` (corners aligned)."""
    if pred.shape[-2:] == gt.shape[-2:]:
        return pred
    return F.interpolate(pred, size=gt.shape[-2:], mode="bilinear", align_corners=True)


def silog_loss(pred: Tensor, gt: Tensor, mask: Tensor, variance_focus: float = 0.85,
               scale: float = 10.0) -> Tensor:
    """Scale-invariant log loss over all valid pixels of the batch (AdaBins' ``SILogLoss``).

    With ``g = ln pred - ln gt`` on the valid pixels, ``scale * sqrt(Var(g) + (1 - λ) mean(g)^2)``
    where ``Var`` is the unbiased variance (biased for a single pixel), i.e. the paper's
    ``α sqrt(mean(g²) - λ mean(g)²)`` up to the ``N/(N-1)`` factor; λ = ``variance_focus``.

    Args:
        pred: predicted depth ``[B,1,h,w]`` (> 0 at valid pixels); upsampled to the GT size.
        gt: GT depth ``[B,1,H,W]``.
        mask: bool ``[B,1,H,W]``, the valid GT pixels.

    Returns:
        A scalar; 0 (still connected to ``pred``) when no pixel is valid.
    """
    pred = upsample_to(pred, gt)
    if mask.shape != gt.shape:
        raise ValueError(f"mask {tuple(mask.shape)} and gt {tuple(gt.shape)} differ in shape")
    count = int(mask.sum())
    if count == 0:
        log.warning("SILog: no valid GT pixel in the batch; the loss is 0")
        return pred.sum() * 0.0
    g = torch.log(pred[mask]) - torch.log(gt[mask])
    variance = torch.var(g, correction=1 if count > 1 else 0)
    d = variance + (1.0 - variance_focus) * g.mean() ** 2
    return scale * torch.sqrt(d.clamp_min(_SQRT_FLOOR))


def _nearest_sq_distance(queries: Tensor, sorted_refs: Tensor) -> Tensor:
    """For each query, the squared distance to the nearest of the sorted 1-D ``sorted_refs``."""
    index = torch.searchsorted(sorted_refs.detach().contiguous(), queries.detach().contiguous())
    upper = index.clamp(max=sorted_refs.numel() - 1)
    lower = (index - 1).clamp(min=0)
    return torch.minimum((queries - sorted_refs[upper]) ** 2, (queries - sorted_refs[lower]) ** 2)


def chamfer_1d(points_a: Tensor, points_b: Tensor) -> Tensor:
    """Symmetric squared Chamfer distance of two 1-D point sets (pytorch3d's defaults).

    ``mean_a min_b (a-b)^2 + mean_b min_a (a-b)^2``, exact by sorting and binary search, so no
    ``|A| x |B|`` matrix is built. Gradients flow to both sets.
    """
    if points_a.numel() == 0 or points_b.numel() == 0:
        raise ValueError("chamfer_1d needs two non-empty point sets")
    a_sorted, _ = torch.sort(points_a)
    b_sorted, _ = torch.sort(points_b)
    return (_nearest_sq_distance(points_a, b_sorted).mean()
            + _nearest_sq_distance(points_b, a_sorted).mean())


def bin_chamfer_loss(bin_edges: Tensor, gt: Tensor, mask: Tensor) -> Tensor:
    """AdaBins' ``BinsChamferLoss``: bin centres vs the image's valid GT depths, batch mean.

    Args:
        bin_edges: ``[B,n_bins+1]`` predicted edges.
        gt: GT depth ``[B,1,H,W]`` (full resolution).
        mask: bool ``[B,1,H,W]``, the valid GT pixels.

    Returns:
        The mean over images with at least one valid pixel (0, still connected, if none has).
    """
    centers = bin_centers(bin_edges)
    terms = [chamfer_1d(centers[b], gt[b][mask[b]]) for b in range(gt.shape[0]) if mask[b].any()]
    if not terms:
        return bin_edges.sum() * 0.0
    return torch.stack(terms).mean()


class SupervisedLoss(nn.Module):
    """AdaBins' training loss ``SILog + chamfer_weight * Chamfer`` on the valid LiDAR pixels.

    Args:
        variance_focus: SILog's λ (0.85).
        scale: SILog's α (10).
        chamfer_weight: weight of the bin-centre Chamfer term (0.1; 0 skips it).
        min_depth: GT values at or below are invalid (AdaBins: 1e-3).
        max_depth: GT values above are invalid (``None``: no cap, as AdaBins trains).
    """

    def __init__(self, variance_focus: float = 0.85, scale: float = 10.0,
                 chamfer_weight: float = 0.1, min_depth: float = 1e-3,
                 max_depth: float | None = None) -> None:
        super().__init__()
        if not 0.0 <= variance_focus <= 1.0:
            raise ValueError(f"variance_focus must lie in [0, 1], got {variance_focus}")
        if chamfer_weight < 0:
            raise ValueError(f"chamfer_weight must be >= 0, got {chamfer_weight}")
        self.variance_focus = variance_focus
        self.scale = scale
        self.chamfer_weight = chamfer_weight
        self.min_depth = min_depth
        self.max_depth = max_depth

    def forward(self, bin_edges: Tensor, depth: Tensor, gt: Tensor) -> dict[str, Tensor]:
        """``bin_edges [B,n+1]``, ``depth [B,1,h,w]``, ``gt [B,1,H,W]`` ->
        ``{"loss", "silog", "chamfer"}`` (``chamfer`` only with a positive weight)."""
        if gt.dim() != 4 or gt.shape[1] != 1 or gt.shape[0] != depth.shape[0]:
            raise ValueError(f"gt must be [B,1,H,W] with B={depth.shape[0]}, got "
                             f"{tuple(gt.shape)}")
        mask = valid_depth_mask(gt, self.min_depth, self.max_depth)
        silog = silog_loss(depth, gt, mask, self.variance_focus, self.scale)
        out = {"silog": silog}
        total = silog
        if self.chamfer_weight > 0:
            chamfer = bin_chamfer_loss(bin_edges, gt, mask)
            out["chamfer"] = chamfer
            total = total + self.chamfer_weight * chamfer
        return {"loss": total, **out}
