"""Qualitative comparison grids as in the paper's figures: per condition, a row per sample with
the input, the LiDAR GT and one column per model, written as PNG
(``python -m md4all.report figures ...``).

Colours (plasma, near = bright): ``colour="image"`` normalises each prediction's disparity by
its 95th percentile, as the authors' pictures do (spec §10), so scale-ambiguous models
(Monodepth2) show their structure; ``colour="shared"`` puts every prediction and the GT on one
inverse-depth scale over ``[1 m, max_depth]``, so metric scale compares column against column.
Panels narrower than their column label are enlarged (nearest neighbour) so labels stay legible.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.data import Dataset

from md4all.data import keys
from md4all.data.conditions import FRAME_CONDITIONS
from md4all.eval.evaluator import image_batch
from md4all.viz.colormap import colorize_depth, colorize_disparity, colorize_sparse_depth
from md4all.viz.figures import FONT, FONT_SCALE, FONT_THICKNESS, LABEL_PAD, save_depth_grid

COLOURS = ("image", "shared")
CMAP = "plasma"


def downsample_sparse_depth(depth: Tensor, size: tuple[int, int]) -> Tensor:
    """Sparse depth ``[H,W]`` (0 = no point) -> ``[h,w]`` keeping the nearest point per cell.

    Bilinear or area resizing would blend points with the empty pixels; each output cell takes
    the minimum non-zero depth of the input pixels it covers (0 when it covers none).
    """
    if depth.ndim != 2:
        raise ValueError(f"depth must be [H,W], got {tuple(depth.shape)}")
    if tuple(depth.shape) == tuple(size):
        return depth.clone()
    inverted = torch.where(depth > 0, -depth.to(torch.float64), -torch.inf)
    nearest = -F.adaptive_max_pool2d(inverted[None, None], size)[0, 0]
    return torch.where(torch.isfinite(nearest), nearest, 0.0).to(depth.dtype)


def pick_samples(dataset: Dataset, per_condition: int,
                 conditions: Sequence[str] | None = None) -> list[tuple[str, int]]:
    """``per_condition`` evenly spaced item indices per condition -> ``[(condition, index)]``.

    Uses the reader's ``conditions_of_items()`` when it has one (no image is read), else reads
    every item's condition. Conditions come in :data:`FRAME_CONDITIONS` order (then others).

    Raises:
        ValueError: a requested condition has no item.
    """
    if per_condition < 1:
        raise ValueError(f"per_condition must be >= 1, got {per_condition}")
    lister = getattr(dataset, "conditions_of_items", None)
    labels = lister() if callable(lister) else [item[keys.CONDITION] for item in dataset]
    by_condition: dict[str, list[int]] = {}
    for index, label in enumerate(labels):
        by_condition.setdefault(label, []).append(index)
    order = [c for c in FRAME_CONDITIONS if c in by_condition]
    order += sorted(set(by_condition) - set(order))
    wanted = list(conditions) if conditions else order
    missing = [c for c in wanted if c not in by_condition]
    if missing:
        raise ValueError(f"no item of condition(s) {missing}; present: {order}")
    picks = []
    for condition in wanted:
        indices = by_condition[condition]
        count = min(per_condition, len(indices))
        spots = np.linspace(0, len(indices) - 1, count + 2)[1:-1] if count < len(indices) \
            else np.arange(len(indices))
        picks += [(condition, indices[int(round(s))]) for s in spots]
    return picks


@torch.no_grad()
def comparison_rows(
    dataset: Dataset,
    samples: Sequence[tuple[str, int]],
    models: Mapping[str, nn.Module],
    max_depth: float,
    device: str | torch.device = "cpu",
    colour: str = "image",
) -> list[list[np.ndarray]]:
    """One row of RGB panels per sample: input, GT (over the dimmed input), each model's depth.

    Args:
        dataset: evaluation items (``IMAGE[0]`` ``[3,H,W]``, ``DEPTH_GT`` ``[1,Hg,Wg]``).
        samples: ``(condition, index)`` pairs, e.g. from :func:`pick_samples`.
        models: column name -> trained method (a :class:`~md4all.eval.evaluator.DepthPredictor`,
            drawn by its ``predict_depth``).
        max_depth: far end of the GT (and ``shared``) colour scale, metres.
        colour: ``image`` (per-prediction normalisation) or ``shared`` (see the module doc).
    """
    if colour not in COLOURS:
        raise ValueError(f"colour must be one of {COLOURS}, got {colour!r}")
    rows = []
    for _, index in samples:
        item = dataset[index]
        image = item[keys.IMAGE][0]
        condition = item[keys.CONDITION]
        rgb = (image.permute(1, 2, 0).clamp(0, 1) * 255).round().byte().numpy()
        rgb = np.ascontiguousarray(rgb)  # OpenCV draws only on contiguous arrays
        size = tuple(image.shape[-2:])
        gt = downsample_sparse_depth(item[keys.DEPTH_GT][0].float(), size)
        row = [rgb, colorize_sparse_depth(gt.numpy(), max_depth, background=rgb, cmap=CMAP)]
        for model in models.values():
            depth = model.predict_depth(image_batch(image[None].to(device), [condition]))
            depth = F.interpolate(depth.float(), size=size, mode="bilinear", align_corners=True)
            depth = depth[0, 0].cpu().numpy()
            row.append(colorize_disparity(1.0 / depth, cmap=CMAP) if colour == "image"
                       else colorize_depth(depth, max_depth, cmap=CMAP))
        rows.append(row)
    return rows


def enlarge_for_labels(rows: Sequence[Sequence[np.ndarray]], labels: Sequence[str]
                       ) -> list[list[np.ndarray]]:
    """Scale every panel up by the smallest integer factor (nearest neighbour) that makes the
    narrowest panel as wide as the widest column label."""
    widest = max(cv2.getTextSize(t, FONT, FONT_SCALE, FONT_THICKNESS)[0][0] for t in labels)
    narrowest = min(panel.shape[1] for row in rows for panel in row)
    factor = -(-(widest + 2 * LABEL_PAD) // narrowest)
    if factor <= 1:
        return [list(row) for row in rows]
    return [[cv2.resize(p, (p.shape[1] * factor, p.shape[0] * factor),
                        interpolation=cv2.INTER_NEAREST) for p in row] for row in rows]


def save_comparison_figure(
    path: Path,
    dataset: Dataset,
    models: Mapping[str, nn.Module],
    per_condition: int = 2,
    conditions: Sequence[str] | None = None,
    max_depth: float = 80.0,
    device: str | torch.device = "cpu",
    overwrite: bool = False,
    colour: str = "image",
) -> Path:
    """Write the comparison grid (rows labelled by condition) as a PNG at ``path``."""
    if not models:
        raise ValueError("name at least one model (NAME=CHECKPOINT)")
    for model in models.values():
        model.eval().to(device)
    samples = pick_samples(dataset, per_condition, conditions)
    labels = ["input", "LiDAR GT", *models]
    rows = enlarge_for_labels(comparison_rows(dataset, samples, models, max_depth, device,
                                              colour), labels)
    return save_depth_grid(Path(path), rows, row_labels=[c for c, _ in samples],
                           col_labels=labels, overwrite=overwrite)
