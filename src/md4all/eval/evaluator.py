"""The evaluation pass of ``md4all.evaluate``: the depth of a trained method fed to
:class:`~md4all.eval.metrics.ProtocolMetrics` (every mode and cap of spec §10 at once).

The method (a :class:`md4all.methods.base.DepthMethod`) is left untouched:
:class:`ProtocolEvaluator` wraps it in a LightningModule whose ``test_step`` asks it for
``predict_depth(batch)`` (the single evaluation depth) and, for the flip post-processed modes,
``flip_post_processed_depth(batch, depth)`` (fused as the method's ``pp_fusion`` says).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import lightning as L
from torch import Tensor, nn
from typing_extensions import override

from md4all.data import keys
from md4all.data.conditions import EVAL_GROUPS
from md4all.eval.metrics import ProtocolMetrics


@runtime_checkable
class DepthPredictor(Protocol):
    """What the evaluation asks of a method (:class:`md4all.methods.base.DepthMethod`)."""

    def predict_depth(self, batch: Mapping[str, Any]) -> Tensor:
        """Metric depth ``[B,1,H,W]`` of the clean key frames ``batch[IMAGE][0]``."""
        ...

    def flip_post_processed_depth(self, batch: Mapping[str, Any],
                                  depth: Tensor | None = None) -> Tensor:
        """That depth fused with the depth of the mirrored key frames ``[B,1,H,W]``."""
        ...


def image_batch(image: Tensor, conditions: Sequence[str]) -> dict[str, Any]:
    """The batch that :meth:`DepthPredictor.predict_depth` reads for clean frames
    ``image [B,3,H,W]``: ``{IMAGE: {0: image}, CONDITION: conditions}``."""
    return {keys.IMAGE: {0: image}, keys.CONDITION: list(conditions)}


class ProtocolEvaluator(L.LightningModule):
    """Run ``Trainer.test`` of a trained method under the full evaluation protocol.

    Args:
        method: the trained method, a :class:`DepthPredictor` (kept as a submodule, so it
            follows the device).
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
        if not isinstance(method, DepthPredictor):
            raise TypeError(f"{type(method).__name__} cannot be evaluated: an md4all method "
                            "(md4all.methods.base.DepthMethod) defines predict_depth(batch) and "
                            "flip_post_processed_depth(batch, depth)")
        self.method = method
        self.metrics = ProtocolMetrics(caps=caps, min_depth=min_depth, groups=groups, flip=flip)
        self.flip = flip
        self.results: dict[str, float] = {}

    @override
    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        depth = self.method.predict_depth(batch)
        depth_pp = self.method.flip_post_processed_depth(batch, depth) if self.flip else None
        self.metrics.update(depth, batch[keys.DEPTH_GT], list(batch[keys.CONDITION]),
                            depth_pp=depth_pp)

    @override
    def on_test_epoch_end(self) -> None:
        self.results = self.metrics.compute()
        self.metrics.reset()
