"""Reference predictors that tell whether a model learned anything."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import Tensor


def best_constant_depth(gts: Iterable[Tensor], min_depth: float = 0.1,
                        max_depth: float = 80.0) -> tuple[float, float]:
    """The single constant depth ``c`` that minimises the per-image-mean abs_rel, and that abs_rel.

    abs_rel(c) = mean_i mean_{p in i} |g_p - c| / g_p is a weighted L1 cost in ``c`` with
    weights ``1 / (g_p n_i)``, so its minimiser is the weighted median of the GT depths.

    Args:
        gts: depth maps ``[..., H, W]`` (0 = no measurement); images without valid pixels are
            skipped.
        min_depth, max_depth: the GT validity range of the metrics.
    """
    values, weights = [], []
    for gt in gts:
        g = gt[(gt > min_depth) & (gt < max_depth)].double()
        if g.numel():
            values.append(g)
            weights.append(1.0 / (g * g.numel()))
    if not values:
        raise ValueError("no valid ground-truth pixel in any image")
    v, w = torch.cat(values), torch.cat(weights)
    order = torch.argsort(v)
    cumulative = torch.cumsum(w[order], 0)
    c = v[order][torch.searchsorted(cumulative, cumulative[-1] / 2)].item()
    abs_rel = torch.stack([((g - c).abs() / g).mean() for g in values]).mean().item()
    return c, abs_rel
