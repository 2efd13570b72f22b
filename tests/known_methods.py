"""Depth methods whose depth is a known function of the image (importable as ``known_methods``).

:class:`KnownDepth` is a complete :class:`~md4all.methods.base.DepthMethod` (no network): the
evaluation, flip post-processing and sample-picture tests use it to check values by hand.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch
from torch import Tensor, nn

from md4all.data import keys
from md4all.methods.base import DepthMethod


def position_depth(image: Tensor) -> Tensor:
    """Disparity 1 + column index whatever the image: not flip-equivariant, so pp != raw."""
    batch, _, height, width = image.shape
    disp = 1.0 + torch.arange(width, dtype=image.dtype).expand(batch, 1, height, width)
    return 1.0 / disp


def content_depth(image: Tensor) -> Tensor:
    """Depth = 1 + 10 * red channel: flip-equivariant, so pp == raw."""
    return 1.0 + 10.0 * image[:, :1]


class KnownDepth(DepthMethod):
    """``predict_depth(batch) = depth_of(batch[IMAGE][0])``; ``shared``: :class:`DepthMethod`'s."""

    def __init__(self, depth_of: Callable[[Tensor], Tensor] = position_depth,
                 pp_fusion: str = "ramp", **shared: Any) -> None:
        super().__init__(**{"optimizer": torch.optim.SGD, **shared})
        self.depth_of = depth_of
        self.pp_fusion = pp_fusion
        self.depth_net = nn.Identity()

    def predict_depth(self, batch: Mapping[str, Any]) -> Tensor:
        return self.depth_of(batch[keys.IMAGE][0])

    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        raise NotImplementedError("KnownDepth is not trained")

    def networks(self) -> dict[str, nn.Module]:
        return {}
