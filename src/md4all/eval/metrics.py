"""Depth metrics (spec §10): per-image errors, median scaling, flip fusion, per-condition means.

All per-image maths runs in float64. Aggregation is the per-image mean (sum of per-image metrics
divided by the number of images), not pixel pooling, as in the authors' evaluator.

:class:`DepthMetrics` is what training logs (raw and median-scaled at one cap);
:class:`ProtocolMetrics` is the full evaluation protocol of ``md4all.evaluate``: several depth
caps in one pass and the four modes ``raw``, ``pp`` (flip post-processed), ``med`` (per-image
median scaling) and ``pp_med`` (both), keyed ``{mode}/{cap}m/{group}/{metric}``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor
from torchmetrics import Metric

from md4all.data.conditions import EVAL_GROUPS

METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
# Table headers of the metrics; δ1..δ3 are fractions in the metric dicts, percentages in tables.
METRIC_LABELS = {"abs_rel": "AbsRel", "sq_rel": "SqRel", "rmse": "RMSE", "rmse_log": "RMSElog",
                 "a1": "δ1", "a2": "δ2", "a3": "δ3"}
PERCENT_METRICS = frozenset({"a1", "a2", "a3"})
MEDIAN_SUFFIX = "_med"
# The evaluation modes and the authors' CSV suffixes they correspond to (spec §10).
MODES = ("raw", "pp", "med", "pp_med")
AUTHORS_SUFFIX = {"raw": "", "pp": "_pp", "med": "_gt", "pp_med": "_pp_gt"}
_MEDIAN_MODE = {"raw": "med", "pp": "pp_med"}


def _check_same_shape(pred: Tensor, gt: Tensor) -> None:
    if pred.shape != gt.shape:
        raise ValueError(
            f"pred and gt must have the same shape, got pred {tuple(pred.shape)} "
            f"and gt {tuple(gt.shape)}"
        )


def table_units(name: str, value: float) -> float:
    """``value`` of metric ``name`` as tables print it: δ1..δ3 in percent, the errors as they are.

    Example:
        >>> table_units("a1", 0.5), table_units("rmse", 0.5)
        (50.0, 0.5)
    """
    return 100.0 * value if name in PERCENT_METRICS else value


def valid_mask(gt: Tensor, min_depth: float = 0.1, max_depth: float = 80.0) -> Tensor:
    """Pixels with usable ground truth: ``(gt > min_depth) & (gt < max_depth)``, same shape."""
    return (gt > min_depth) & (gt < max_depth)


def compute_depth_metrics(
    pred: Tensor, gt: Tensor, min_depth: float = 0.1, max_depth: float = 80.0
) -> dict[str, float]:
    """The seven standard depth metrics of one image over its valid GT pixels.

    Args:
        pred: predicted depth in metres, ``[H,W]``.
        gt: ground-truth depth, ``[H,W]``; pixels outside ``(min_depth, max_depth)`` are ignored
            (0 marks "no LiDAR point").
        min_depth, max_depth: valid GT range; the prediction is clamped to it.

    Returns:
        ``{name: value}`` for :data:`METRIC_NAMES`; a1..a3 are fractions in [0, 1].

    Raises:
        ValueError: shapes differ or the image has no valid GT pixel.

    Example:
        >>> gt = torch.tensor([[2.0, 4.0]])
        >>> compute_depth_metrics(2 * gt, gt)["abs_rel"]
        1.0
    """
    _check_same_shape(pred, gt)
    mask = valid_mask(gt, min_depth, max_depth)
    if not bool(mask.any()):
        raise ValueError(f"no valid ground-truth pixel in ({min_depth}, {max_depth})")
    g = gt[mask].to(torch.float64)
    p = pred[mask].to(torch.float64).clamp(min_depth, max_depth)
    return dict(zip(METRIC_NAMES, pixel_metrics(g, p).tolist(), strict=True))


def pixel_metrics(g: Tensor, p: Tensor) -> Tensor:
    """The :data:`METRIC_NAMES` of one image from its valid pixels, as a ``[7]`` vector.

    Args:
        g: ground truth of the valid pixels, ``[N]`` (N > 0, all > 0).
        p: prediction at the same pixels, ``[N]``, already clamped to the valid range.

    Returns:
        ``[abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3]`` in the dtype of ``g`` (a1..a3 are
        fractions).
    """
    diff = g - p
    ratio = torch.maximum(g / p, p / g)
    sq = diff**2
    return torch.stack([
        (diff.abs() / g).mean(),
        (sq / g).mean(),
        sq.mean().sqrt(),
        ((g.log() - p.log()) ** 2).mean().sqrt(),
        (ratio < 1.25).to(g.dtype).mean(),
        (ratio < 1.25**2).to(g.dtype).mean(),
        (ratio < 1.25**3).to(g.dtype).mean(),
    ])


def median_scale(
    pred: Tensor, gt: Tensor, min_depth: float = 0.1, max_depth: float = 80.0
) -> tuple[Tensor, float]:
    """Scale ``pred`` by ``median(gt_valid) / median(pred_valid)`` (per image, spec §10).

    The medians are taken over the valid GT pixels only, with ``torch.median`` semantics (the
    lower of the two middle values for an even count, as in the authors' PackNet-derived code).
    Clamping is left to :func:`compute_depth_metrics` (scale first, then clamp).

    Args:
        pred: predicted depth, ``[H,W]``.
        gt: ground-truth depth, ``[H,W]``.

    Returns:
        The scaled prediction (``[H,W]``, dtype of ``pred``) and the ratio.

    Raises:
        ValueError: shapes differ, no valid GT pixel, or a non-positive prediction median.
    """
    _check_same_shape(pred, gt)
    mask = valid_mask(gt, min_depth, max_depth)
    if not bool(mask.any()):
        raise ValueError(f"no valid ground-truth pixel in ({min_depth}, {max_depth})")
    pred_median = pred[mask].to(torch.float64).median()
    if not bool(pred_median > 0):
        raise ValueError(f"median of the predicted depth must be > 0, got {float(pred_median)}")
    ratio = float(gt[mask].to(torch.float64).median() / pred_median)
    return (pred.to(torch.float64) * ratio).to(pred.dtype), ratio


def flip_post_process(disp: Tensor, disp_flipped_back: Tensor) -> Tensor:
    """Fuse a disparity with the one predicted on the flipped image (Monodepth/PackNet ramp).

    With ``xs = linspace(0, 1, W)``, ``m = 1 - clamp(20 (xs - 0.05), 0, 1)`` and
    ``m̂ = flip(m)``, returns ``m̂·d + m·d_f + (1 - m - m̂)·(d + d_f)/2``: the left border comes
    from ``d_f``, the right border from ``d`` and the centre is the mean.

    Args:
        disp: disparity of the original image, ``[B,1,H,W]``.
        disp_flipped_back: disparity of the flipped image, flipped back to the original
            orientation, ``[B,1,H,W]``.

    Returns:
        The fused disparity, ``[B,1,H,W]``.
    """
    _check_same_shape(disp, disp_flipped_back)
    if disp.ndim != 4:
        raise ValueError(f"expected disparities of shape [B,1,H,W], got {tuple(disp.shape)}")
    width = disp.shape[-1]
    xs = torch.linspace(0.0, 1.0, width, dtype=disp.dtype, device=disp.device)
    left = 1.0 - torch.clamp(20.0 * (xs - 0.05), 0.0, 1.0)
    right = left.flip(0)
    mean = 0.5 * (disp + disp_flipped_back)
    return right * disp + left * disp_flipped_back + (1.0 - left - right) * mean


class DepthMetrics(Metric):
    """Per-condition-group means of the depth metrics, raw and (optionally) median-scaled.

    A frame counts in every group whose substring occurs in its condition label (the rule of
    :func:`md4all.data.conditions.groups_of`), e.g. ``night-rain`` counts in ``night``,
    ``night-rain`` and ``all``. Images without a valid GT pixel are skipped (neither counted nor
    summed) and tallied in ``skipped``.

    States are per-image sums ``[G, M]`` and image counts ``[G]`` with ``dist_reduce_fx="sum"``,
    so the metric reduces correctly across processes (DDP) and ``merge_state`` combines
    instances; :meth:`compute` divides once at the end.

    Example:
        >>> m = DepthMetrics()
        >>> gt = torch.full((1, 1, 4, 4), 10.0)
        >>> m.update(torch.full((1, 1, 2, 2), 20.0), gt, ["night-rain"])
        >>> m.compute()["night/abs_rel"]
        1.0
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    def __init__(
        self,
        min_depth: float = 0.1,
        max_depth: float = 80.0,
        groups: Mapping[str, str] = EVAL_GROUPS,
        median_scaling: bool = True,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if not 0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        if not groups:
            raise ValueError("groups must name at least one evaluation group")
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self.groups = dict(groups)
        self.group_names = tuple(self.groups)
        self.median_scaling = median_scaling
        shape = (len(self.group_names), len(METRIC_NAMES))
        self.add_state("sums", torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")
        if median_scaling:
            self.add_state(
                "sums_med", torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum"
            )
        self.add_state(
            "counts", torch.zeros(len(self.group_names), dtype=torch.long), dist_reduce_fx="sum"
        )
        self.add_state("skipped", torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")

    def _group_mask(self, condition: str) -> Tensor:
        member = [sub in condition for sub in self.groups.values()]
        return torch.tensor(member, dtype=torch.bool, device=self.counts.device)

    def _metric_vector(self, pred: Tensor, gt: Tensor) -> Tensor:
        values = compute_depth_metrics(pred, gt, self.min_depth, self.max_depth)
        return torch.tensor(
            [values[name] for name in METRIC_NAMES], dtype=torch.float64, device=self.sums.device
        )

    def update(self, pred_depth: Tensor, gt: Tensor, conditions: Sequence[str]) -> None:
        """Add a batch.

        Args:
            pred_depth: predicted depth (not disparity), ``[B,1,h,w]``; bilinearly upsampled
                (``align_corners=True``, in float64) to the GT size when the sizes differ.
            gt: ground-truth depth, ``[B,1,Hg,Wg]`` (0 = no measurement).
            conditions: one condition label per image, e.g. ``"night-rain"``.
        """
        if pred_depth.ndim != 4 or pred_depth.shape[1] != 1:
            raise ValueError(f"pred_depth must be [B,1,h,w], got {tuple(pred_depth.shape)}")
        if gt.ndim != 4 or gt.shape[1] != 1 or gt.shape[0] != pred_depth.shape[0]:
            raise ValueError(
                f"gt must be [B,1,Hg,Wg] with B={pred_depth.shape[0]}, got {tuple(gt.shape)}"
            )
        if len(conditions) != gt.shape[0]:
            raise ValueError(f"got {len(conditions)} conditions for a batch of {gt.shape[0]}")
        if pred_depth.shape[-2:] != gt.shape[-2:]:
            pred_depth = F.interpolate(
                pred_depth.to(torch.float64),
                size=gt.shape[-2:],
                mode="bilinear",
                align_corners=True,
            )
        for pred_i, gt_i, condition in zip(pred_depth[:, 0], gt[:, 0], conditions, strict=True):
            if not bool(valid_mask(gt_i, self.min_depth, self.max_depth).any()):
                self.skipped += 1
                continue
            rows = self._group_mask(condition)
            self.counts += rows.long()
            self.sums[rows] += self._metric_vector(pred_i, gt_i)
            if self.median_scaling:
                scaled, _ = median_scale(pred_i, gt_i, self.min_depth, self.max_depth)
                self.sums_med[rows] += self._metric_vector(scaled, gt_i)

    def compute(self) -> dict[str, float]:
        """Flat means: ``{group}/{metric}``, ``{group}/{metric}_med``, ``{group}/count``,
        ``skipped``. Groups without images are omitted."""
        out: dict[str, float] = {}
        for g, group in enumerate(self.group_names):
            count = int(self.counts[g])
            if count == 0:
                continue
            out[f"{group}/count"] = float(count)
            for m, name in enumerate(METRIC_NAMES):
                out[f"{group}/{name}"] = float(self.sums[g, m] / count)
                if self.median_scaling:
                    out[f"{group}/{name}{MEDIAN_SUFFIX}"] = float(self.sums_med[g, m] / count)
        out["skipped"] = float(self.skipped)
        return out


def cap_name(cap: float) -> str:
    """The key segment of a depth cap: ``80.0 -> "80m"``, ``52.5 -> "52.5m"``."""
    cap = float(cap)
    return f"{int(cap)}m" if cap.is_integer() else f"{cap:g}m"


def protocol_key(mode: str, cap: float, group: str, name: str) -> str:
    """The ``metrics.json`` key of one number: ``{mode}/{cap}m/{group}/{name}``.

    ``name`` is a metric of :data:`METRIC_NAMES` or ``count``; the skipped-image tally of a
    (mode, cap) block is ``{mode}/{cap}m/skipped`` (pass ``group=""``, ``name="skipped"``).
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    prefix = f"{mode}/{cap_name(cap)}"
    return f"{prefix}/{name}" if not group else f"{prefix}/{group}/{name}"


class ProtocolMetrics(Metric):
    """The evaluation protocol of spec §10: every (mode, cap, group) per-image mean in one pass.

    For each image and each cap ``c`` the valid pixels are ``min_depth < gt < c``; an image with
    none is skipped for that cap (tallied in ``{mode}/{c}m/skipped``) and counted nowhere. Modes:

    - ``raw``: the predicted depth, clamped to ``[min_depth, c]``;
    - ``pp``: the flip post-processed depth (``depth_pp``), clamped;
    - ``med`` / ``pp_med``: the same scaled per image by ``median(gt) / median(pred)`` over
      that cap's valid pixels, then clamped.

    A frame counts in every group whose substring occurs in its condition label (as
    :class:`DepthMetrics`). States are per-image sums with ``dist_reduce_fx="sum"``, so the
    metric reduces across processes; :meth:`compute` divides once.

    Args:
        caps: GT depth caps in metres (``max_depth`` of each evaluation), e.g. ``(40, 50, 60, 80)``.
        min_depth: lower GT bound (authors: 0.1 m).
        groups: evaluation group name -> condition substring.
        flip: whether ``pp`` / ``pp_med`` are computed (``update`` then needs ``depth_pp``).

    Example:
        >>> m = ProtocolMetrics(caps=(40, 80), flip=False)
        >>> gt = torch.tensor([[[[10.0, 60.0]]]])
        >>> m.update(torch.tensor([[[[20.0, 60.0]]]]), gt, ["day-clear"])
        >>> out = m.compute()
        >>> out["raw/40m/all/abs_rel"], out["raw/80m/all/abs_rel"]
        (1.0, 0.5)
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    def __init__(
        self,
        caps: Sequence[float] = (80.0,),
        min_depth: float = 0.1,
        groups: Mapping[str, str] = EVAL_GROUPS,
        flip: bool = True,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        caps = sorted({float(c) for c in caps})
        if not caps:
            raise ValueError("caps must name at least one maximum GT depth")
        if not 0 <= min_depth < caps[0]:
            raise ValueError(f"need 0 <= min_depth < every cap, got {min_depth} and caps {caps}")
        if not groups:
            raise ValueError("groups must name at least one evaluation group")
        self.caps = tuple(caps)
        self.min_depth = float(min_depth)
        self.groups = dict(groups)
        self.group_names = tuple(self.groups)
        self.flip = flip
        self.modes = MODES if flip else ("raw", "med")
        shape = (len(self.caps), len(self.modes), len(self.group_names), len(METRIC_NAMES))
        self.add_state("sums", torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state(
            "counts",
            torch.zeros((len(self.caps), len(self.group_names)), dtype=torch.long),
            dist_reduce_fx="sum",
        )
        self.add_state(
            "skipped", torch.zeros(len(self.caps), dtype=torch.long), dist_reduce_fx="sum"
        )

    def _group_mask(self, condition: str) -> Tensor:
        member = [sub in condition for sub in self.groups.values()]
        return torch.tensor(member, dtype=torch.bool, device=self.counts.device)

    def _to_gt_size(self, depth: Tensor, gt: Tensor, name: str) -> Tensor:
        if depth.ndim != 4 or depth.shape[1] != 1 or depth.shape[0] != gt.shape[0]:
            raise ValueError(
                f"{name} must be [B,1,h,w] with B={gt.shape[0]}, got {tuple(depth.shape)}"
            )
        depth = depth.to(torch.float64)
        if depth.shape[-2:] != gt.shape[-2:]:
            depth = F.interpolate(depth, size=gt.shape[-2:], mode="bilinear", align_corners=True)
        return depth

    def update(
        self,
        depth: Tensor,
        gt: Tensor,
        conditions: Sequence[str],
        depth_pp: Tensor | None = None,
    ) -> None:
        """Add a batch.

        Args:
            depth: predicted depth in metres, ``[B,1,h,w]``; bilinearly upsampled
                (``align_corners=True``, float64) to the GT size when the sizes differ.
            gt: ground-truth depth, ``[B,1,Hg,Wg]`` (0 = no measurement).
            conditions: one condition label per image.
            depth_pp: flip post-processed depth, ``[B,1,h,w]``; required when ``flip``.
        """
        if gt.ndim != 4 or gt.shape[1] != 1:
            raise ValueError(f"gt must be [B,1,Hg,Wg], got {tuple(gt.shape)}")
        if len(conditions) != gt.shape[0]:
            raise ValueError(f"got {len(conditions)} conditions for a batch of {gt.shape[0]}")
        if self.flip and depth_pp is None:
            raise ValueError("flip=True needs depth_pp (the flip post-processed depth)")
        preds = [self._to_gt_size(depth, gt, "depth")]
        if self.flip:
            preds.append(self._to_gt_size(depth_pp, gt, "depth_pp"))
        widest = valid_mask(gt[:, 0], self.min_depth, self.caps[-1])
        for i, condition in enumerate(conditions):
            mask = widest[i]
            g_all = gt[i, 0][mask].to(torch.float64)
            p_all = [pred[i, 0][mask] for pred in preds]
            rows = self._group_mask(condition)
            for c, cap in enumerate(self.caps):
                keep = g_all < cap
                if not bool(keep.any()):
                    self.skipped[c] += 1
                    continue
                self.counts[c, rows] += 1
                g = g_all[keep]
                g_median = g.median()
                for base, p in zip(("raw", "pp"), p_all, strict=False):
                    p = p[keep]
                    p_median = p.median()
                    if not bool(p_median > 0):
                        raise ValueError(
                            f"median of the predicted depth must be > 0, got {float(p_median)}"
                        )
                    scaled = p * (g_median / p_median)
                    for mode, values in ((base, p), (_MEDIAN_MODE[base], scaled)):
                        v = self.modes.index(mode)
                        self.sums[c, v, rows] += pixel_metrics(g, values.clamp(self.min_depth, cap))

    def compute(self) -> dict[str, float]:
        """Flat means keyed by :func:`protocol_key`; groups without images are omitted."""
        out: dict[str, float] = {}
        for c, cap in enumerate(self.caps):
            for v, mode in enumerate(self.modes):
                for g, group in enumerate(self.group_names):
                    count = int(self.counts[c, g])
                    if count == 0:
                        continue
                    out[protocol_key(mode, cap, group, "count")] = float(count)
                    for m, name in enumerate(METRIC_NAMES):
                        out[protocol_key(mode, cap, group, name)] = float(self.sums[c, v, g, m] / count)
                out[protocol_key(mode, cap, "", "skipped")] = float(self.skipped[c])
        return out
