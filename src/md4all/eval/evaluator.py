"""The evaluation pass of ``md4all.evaluate``: predictions of a trained method fed to
:class:`~md4all.eval.metrics.ProtocolMetrics` (every mode and cap of spec §10 at once).

The method itself is left untouched: :class:`ProtocolEvaluator` wraps it in a LightningModule
whose ``test_step`` predicts depth for the clean key frame and, for flip post-processing, for
the mirrored frame, then fuses both in disparity space.

A method exposes its single (un-flipped) evaluation depth in one of three ways, tried in this
order by :func:`predict_depth`:

1. ``predict_depth(image [B,3,H,W], conditions) -> depth [B,1,h,w]`` (metres);
2. ``evaluation_depth(image, conditions, flip_average=False)`` (the supervised AdaBins method,
   whose own test-time flip averaging is switched off: the protocol's ``pp`` mode flips);
3. the :class:`~md4all.methods.self_supervised.DepthMethod` layout: a
   :class:`~md4all.models.depth_net.DepthNet` ``depth_net`` returning disparities per scale,
   run inside ``evaluation_normalizer()`` (the test-time normaliser).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import nullcontext
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn
from typing_extensions import override

from md4all.data import keys
from md4all.data.conditions import EVAL_GROUPS
from md4all.eval.metrics import ProtocolMetrics, flip_post_process
from md4all.models.depth_net import DepthNet


def predict_depth(method: nn.Module, image: Tensor, conditions: Sequence[str]) -> Tensor:
    """Single evaluation depth of ``method`` for ``image [B,3,H,W]`` -> ``[B,1,h,w]``, metres.

    See the module docstring for the three hooks tried (``predict_depth``,
    ``evaluation_depth(..., flip_average=False)``, a ``DepthNet`` ``depth_net``: scale 0 of its
    disparity inverted, inside ``method.evaluation_normalizer()`` when present, the test-time
    normalisation of ablation A15).

    Raises:
        TypeError: the method offers none of them.
    """
    conditions = list(conditions)
    own = getattr(method, "predict_depth", None)
    if callable(own):
        return own(image, conditions)
    evaluation_depth = getattr(method, "evaluation_depth", None)
    if callable(evaluation_depth):
        return evaluation_depth(image, conditions, flip_average=False)
    depth_net = getattr(method, "depth_net", None)
    if not isinstance(depth_net, DepthNet):
        raise TypeError(
            f"{type(method).__name__} cannot be evaluated: define predict_depth(image, "
            "conditions) -> [B,1,h,w] depth, or hold a DepthNet depth_net (disparities per scale)"
        )
    context = getattr(method, "evaluation_normalizer", None)
    with context() if callable(context) else nullcontext():
        disp = depth_net(image, conditions)[0]
    return 1.0 / disp


def flip_post_processed_depth(
    method: nn.Module, image: Tensor, conditions: Sequence[str], depth: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Raw and flip post-processed depth of ``image [B,3,H,W]`` -> two ``[B,1,h,w]``.

    The mirrored image is predicted, its output mirrored back and fused with the raw one by
    :func:`~md4all.eval.metrics.flip_post_process` in disparity space (spec §10), or, for a
    method whose ``pp_fusion`` is ``"mean"`` (AdaBins, A.8), as the mean of the two depths;
    ``depth`` (the raw prediction) is computed when not given.
    """
    if depth is None:
        depth = predict_depth(method, image, conditions)
    depth_flipped = predict_depth(method, torch.flip(image, dims=[-1]), conditions)
    if getattr(method, "pp_fusion", "ramp") == "mean":
        return depth, 0.5 * (depth + torch.flip(depth_flipped, dims=[-1]))
    disp_pp = flip_post_process(1.0 / depth, torch.flip(1.0 / depth_flipped, dims=[-1]))
    return depth, 1.0 / disp_pp


class ProtocolEvaluator(L.LightningModule):
    """Run ``Trainer.test`` of a trained method under the full evaluation protocol.

    Args:
        method: the trained LightningModule (kept as a submodule, so it follows the device).
        caps: GT depth caps evaluated in the same pass, metres.
        min_depth: lower GT bound.
        flip: also the flip post-processed modes (a second forward pass per batch).
        groups: evaluation groups (name -> condition substring).

    After ``trainer.test(evaluator, loader)``, :attr:`results` holds
    :meth:`ProtocolMetrics.compute`.
    """

    def __init__(self, method: nn.Module, caps: Sequence[float], min_depth: float = 0.1,
                 flip: bool = True, groups: Mapping[str, str] = EVAL_GROUPS) -> None:
        super().__init__()
        self.method = method
        self.metrics = ProtocolMetrics(caps=caps, min_depth=min_depth, groups=groups, flip=flip)
        self.flip = flip
        self.results: dict[str, float] = {}

    @override
    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        image = batch[keys.IMAGE][0]
        conditions = list(batch[keys.CONDITION])
        depth = predict_depth(self.method, image, conditions)
        depth_pp = None
        if self.flip:
            depth, depth_pp = flip_post_processed_depth(self.method, image, conditions, depth)
        self.metrics.update(depth, batch[keys.DEPTH_GT], conditions, depth_pp=depth_pp)

    @override
    def on_test_epoch_end(self) -> None:
        self.results = self.metrics.compute()
        self.metrics.reset()
