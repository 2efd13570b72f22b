"""Temporal consistency of video depth: TCE, its floor and flicker, per condition group.

For a consecutive pair (t-1, t) the previous prediction is forward-warped into frame t with the
ground-truth pose (:func:`md4all.geometry.warping.splat_depth`). The **temporal consistency
error** (TCE) is the mean relative difference ``|w - depth| / depth`` between the warped previous
prediction ``w`` and the current one, over the pixels where the warp landed (and, with ground
truth, that are co-visible and static). The **TCE floor** is the same error computed on the
ground truth itself: what the warp costs even for a perfect predictor (nearest-pixel rounding of
the splat on slanted surfaces, holes); a TCE near the floor is as consistent as can be measured.
**Flicker** compares same-pixel frame-to-frame change with reality: the sum of
``|depth - depth_prev| / depth`` over the sum of ``|gt - gt_prev| / gt`` (1.0 = the prediction
changes as much as the scene does, > 1 = it flickers).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor
from torchmetrics import Metric

from md4all.data.conditions import EVAL_GROUPS
from md4all.geometry.warping import splat_depth


@dataclass(frozen=True)
class PairErrors:
    """Per-pair results of :func:`pair_errors` (float64; ``B`` pairs).

    Attributes:
        mask: ``[B,1,H,W]`` bool, the pixels M the errors are taken over.
        tce: ``[B]`` mean of ``|w - depth| / depth`` over M (NaN where M is empty).
        tce_floor: ``[B]`` mean of ``|warped_gt - gt| / gt`` over M, or None without GT.
        flicker_num: ``[B]`` sum of ``|depth - depth_prev| / depth`` over M with a valid
            ``gt_prev``, or None without GT.
        flicker_den: ``[B]`` sum of ``|gt - gt_prev| / gt`` over the same pixels, or None.
    """

    mask: Tensor
    tce: Tensor
    tce_floor: Tensor | None = None
    flicker_num: Tensor | None = None
    flicker_den: Tensor | None = None

    @property
    def pixels(self) -> Tensor:
        """``[B]`` number of pixels in M (long)."""
        return self.mask.flatten(1).sum(dim=1)


def _check_depth(name: str, value: Tensor, like: Tensor | None = None) -> None:
    if value.ndim != 4 or value.shape[1] != 1:
        raise ValueError(f"{name} must be [B,1,H,W], got {tuple(value.shape)}")
    if like is not None and value.shape != like.shape:
        raise ValueError(
            f"{name} must have the shape of depth_prev {tuple(like.shape)}, "
            f"got {tuple(value.shape)}"
        )


def _check_matrix(name: str, value: Tensor, batch: int) -> None:
    if value.shape != (batch, 4, 4):
        raise ValueError(f"{name} must be [B,4,4] with B={batch}, got {tuple(value.shape)}")


def _masked_mean(values: Tensor, mask: Tensor) -> Tensor:
    """``[B]`` mean of ``values [B,1,H,W]`` over ``mask``; NaN where the mask is empty."""
    total = torch.where(mask, values, torch.zeros_like(values)).flatten(1).sum(dim=1)
    return total / mask.flatten(1).sum(dim=1).to(values.dtype)


def pair_errors(
    depth_prev: Tensor,
    depth: Tensor,
    T: Tensor,
    K: Tensor,
    inv_K: Tensor,
    gt_prev: Tensor | None = None,
    gt: Tensor | None = None,
    min_depth: float = 0.1,
    max_depth: float = 80.0,
    covisible_tolerance: float = 0.05,
) -> PairErrors:
    """TCE (and, with GT, its floor and the flicker sums) of ``B`` consecutive pairs, in float64.

    Args:
        depth_prev, depth: predicted depth (metres, > 0) of frames t-1 and t, ``[B,1,H,W]``.
        T: ``[B,4,4]`` ground-truth pose camera(t-1) -> camera(t).
        K, inv_K: ``[B,4,4]`` intrinsics at this resolution and their inverse.
        gt_prev, gt: optional dense GT depth of both frames, ``[B,1,H,W]`` (0 = none); give both
            or neither.
        min_depth, max_depth: valid GT range.
        covisible_tolerance: largest ``|warped_gt - gt| / gt`` of a co-visible static pixel.

    Returns:
        :class:`PairErrors`. M is ``w > 0`` (and ``depth > 0``); with GT also
        ``warped_gt > 0``, ``min_depth < gt < max_depth`` and the co-visibility test.
    """
    _check_depth("depth_prev", depth_prev)
    _check_depth("depth", depth, depth_prev)
    batch = depth_prev.shape[0]
    for name, matrix in (("T", T), ("K", K), ("inv_K", inv_K)):
        _check_matrix(name, matrix, batch)
    if (gt_prev is None) != (gt is None):
        raise ValueError("gt_prev and gt must be given together (or both left out)")
    f64 = torch.float64
    depth_prev, depth = depth_prev.to(f64), depth.to(f64)
    T, K, inv_K = T.to(f64), K.to(f64), inv_K.to(f64)
    warped = splat_depth(depth_prev, T, K, inv_K)
    mask = (warped > 0) & (depth > 0)
    if gt_prev is None or gt is None:
        return PairErrors(mask=mask, tce=_masked_mean((warped - depth).abs() / depth, mask))
    _check_depth("gt_prev", gt_prev, depth_prev)
    _check_depth("gt", gt, depth_prev)
    gt_prev, gt = gt_prev.to(f64), gt.to(f64)
    warped_gt = splat_depth(gt_prev, T, K, inv_K)
    gt_valid = (gt > min_depth) & (gt < max_depth)
    safe_gt = torch.where(gt_valid, gt, torch.ones_like(gt))
    gt_change = (warped_gt - gt).abs() / safe_gt
    mask &= (warped_gt > 0) & gt_valid & (gt_change < covisible_tolerance)
    tce = _masked_mean((warped - depth).abs() / depth, mask)
    floor = _masked_mean(gt_change, mask)
    same_pixel = mask & (gt_prev > min_depth) & (gt_prev < max_depth)
    zeros = torch.zeros_like(depth)
    num = torch.where(same_pixel, (depth - depth_prev).abs() / depth, zeros).flatten(1).sum(1)
    den = torch.where(same_pixel, (gt - gt_prev).abs() / safe_gt, zeros).flatten(1).sum(1)
    return PairErrors(mask=mask, tce=tce, tce_floor=floor, flicker_num=num, flicker_den=den)


class TemporalMetrics(Metric):
    """Per-condition-group temporal consistency of consecutive depth predictions.

    A pair counts in every group whose substring occurs in its condition label (the current
    frame's; e.g. ``night-rain`` counts in ``night``, ``night-rain`` and ``all``). TCE and its
    floor are means over pairs; flicker is a ratio of sums over all pixels of all GT pairs of the
    group (NaN when the GT never changed). Pairs with an empty mask are tallied in ``skipped``.

    States are per-group sums with ``dist_reduce_fx="sum"`` (float64 sums, long counts), so the
    metric reduces across processes and ``merge_state`` combines instances.

    Example:
        >>> K = torch.tensor([[[2.0, 0, 1.5, 0], [0, 2.0, 1.0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]])
        >>> m = TemporalMetrics()
        >>> d = torch.full((1, 1, 3, 4), 5.0)
        >>> m.update(1.1 * d, d, torch.eye(4)[None], K, torch.linalg.inv(K), ["night-rain"])
        >>> round(m.compute()["night/tce"], 6)
        0.1
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(
        self,
        min_depth: float = 0.1,
        max_depth: float = 80.0,
        covisible_tolerance: float = 0.05,
        groups: Mapping[str, str] = EVAL_GROUPS,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if not 0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        if not covisible_tolerance > 0:
            raise ValueError(f"covisible_tolerance must be > 0, got {covisible_tolerance}")
        if not groups:
            raise ValueError("groups must name at least one evaluation group")
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self.covisible_tolerance = float(covisible_tolerance)
        self.groups = dict(groups)
        self.group_names = tuple(self.groups)
        size = len(self.group_names)
        for name in ("tce_sum", "floor_sum", "flicker_num", "flicker_den"):
            self.add_state(name, torch.zeros(size, dtype=torch.float64), dist_reduce_fx="sum")
        for name in ("pairs", "gt_pairs"):
            self.add_state(name, torch.zeros(size, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("skipped", torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")

    def _membership(self, conditions: Sequence[str]) -> Tensor:
        """``[B,G]`` bool: pair b counts in group g."""
        member = [[sub in c for sub in self.groups.values()] for c in conditions]
        return torch.tensor(member, dtype=torch.bool, device=self.pairs.device).reshape(
            len(conditions), len(self.group_names)
        )

    def update(
        self,
        depth_prev: Tensor,
        depth: Tensor,
        T: Tensor,
        K: Tensor,
        inv_K: Tensor,
        conditions: Sequence[str],
        gt_prev: Tensor | None = None,
        gt: Tensor | None = None,
    ) -> None:
        """Add ``B`` consecutive pairs.

        Args:
            depth_prev, depth: predicted depth (metres, > 0) of frames t-1 and t, ``[B,1,H,W]``.
            T: ``[B,4,4]`` ground-truth pose camera(t-1) -> camera(t).
            K, inv_K: ``[B,4,4]`` intrinsics and their inverse.
            conditions: one condition label per pair (the current frame's), e.g. ``"night-rain"``.
            gt_prev, gt: optional dense GT depth ``[B,1,H,W]`` of both frames (0 = none), the
                size of the predictions.
        """
        if isinstance(conditions, str) or len(conditions) != depth_prev.shape[0]:
            count = "a string" if isinstance(conditions, str) else len(conditions)
            raise ValueError(
                f"conditions must hold one label per pair ({depth_prev.shape[0]}), got {count}"
            )
        errors = pair_errors(
            depth_prev, depth, T, K, inv_K, gt_prev, gt,
            self.min_depth, self.max_depth, self.covisible_tolerance,
        )
        device = self.tce_sum.device
        kept = (errors.pixels > 0).to(device)
        rows = self._membership(conditions) & kept[:, None]  # [B,G]
        weights = rows.to(torch.float64)

        def group_sum(values: Tensor) -> Tensor:
            values = torch.where(kept, values.to(device), torch.zeros_like(values, device=device))
            return values @ weights

        self.skipped += (~kept).sum()
        self.pairs += rows.sum(dim=0)
        self.tce_sum += group_sum(errors.tce)
        if errors.tce_floor is not None:
            self.gt_pairs += rows.sum(dim=0)
            self.floor_sum += group_sum(errors.tce_floor)
            self.flicker_num += group_sum(errors.flicker_num)
            self.flicker_den += group_sum(errors.flicker_den)

    def compute(self) -> dict[str, float]:
        """Flat values: ``{group}/tce``, ``{group}/pairs``, ``{group}/gt_pairs`` and, for groups
        with GT pairs, ``{group}/tce_floor`` and ``{group}/flicker`` (NaN when the GT did not
        change); plus ``skipped``. Groups without pairs are omitted."""
        out: dict[str, float] = {}
        for g, group in enumerate(self.group_names):
            pairs = int(self.pairs[g])
            if pairs == 0:
                continue
            gt_pairs = int(self.gt_pairs[g])
            out[f"{group}/pairs"] = float(pairs)
            out[f"{group}/gt_pairs"] = float(gt_pairs)
            out[f"{group}/tce"] = float(self.tce_sum[g] / pairs)
            if gt_pairs > 0:
                out[f"{group}/tce_floor"] = float(self.floor_sum[g] / gt_pairs)
                den = float(self.flicker_den[g])
                flicker = float(self.flicker_num[g]) / den if den > 0 else float("nan")
                out[f"{group}/flicker"] = flicker
        out["skipped"] = float(self.skipped)
        return out
