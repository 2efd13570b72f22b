"""Fully-supervised depth (AdaBins on the LiDAR GT) and supervised md4all-AD (spec A.0, A.5-A.8).

The same module trains every row of the paper's fully-supervised table; the rows differ only in
their data: AdaBins on all conditions (``ablation=sup_all``) or day-clear (``sup_day``), and
md4all-AD, where half of the day-clear inputs are swapped for their rain translations while the
GT stays the *source* frame's LiDAR (``sup_ad_dTr``; ``sup_ad_dnTr`` adds the real night frames).
The swap happens in the shared DataModule (``mixing=rain``): ``IMAGE_INPUT`` is the translation
and ``DEPTH_GT`` the key frame's own LiDAR, so nothing here depends on the mixing.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.optim.lr_scheduler import OneCycleLR
from typing_extensions import override

from md4all.data import keys
from md4all.eval.metrics import DepthMetrics
from md4all.losses.supervised import SupervisedLoss
from md4all.methods.self_supervised import (
    DepthMethod,
    OptimizerFactory,
    SchedulerFactory,
    flip_horizontally,
)
from md4all.models.adabins import AdaBins

log = logging.getLogger(__name__)

MODEL_HINT = ("method=supervised needs an AdaBins depth net: add model=adabins (real data) or "
              "model=adabins_tiny (dataset=synthetic), or use ablation=sup_all / sup_day / "
              "sup_ad_dTr / sup_ad_dnTr, which pick the size for the dataset")


def one_cycle(
    optimizer: torch.optim.Optimizer,
    max_lr: float | Sequence[float],
    total_steps: int,
    pct_start: float = 0.3,
    div_factor: float = 25.0,
    final_div_factor: float = 100.0,
    base_momentum: float = 0.85,
    max_momentum: float = 0.95,
    anneal_strategy: str = "cos",
    step_size: int | None = None,
) -> OneCycleLR:
    """AdaBins' OneCycle schedule (spec A.6), stepped every iteration.

    Args:
        optimizer: the AdamW optimiser (its first beta is cycled as the momentum).
        max_lr: one peak lr for every group (AdaBins' code, which overrides the groups' lr) or one
            per parameter group.
        total_steps: optimiser steps of the whole run.
        pct_start, div_factor, final_div_factor, base_momentum, max_momentum, anneal_strategy:
            ``OneCycleLR``'s (AdaBins: 0.3, 25, 100, 0.85, 0.95, cosine).
        step_size: not used. ``dataset=synthetic`` sets ``method.scheduler.step_size`` for the
            self-supervised methods' StepLR; it is accepted so the preset composes.
    """
    if step_size is not None:
        log.info("OneCycle ignores method.scheduler.step_size=%s (a StepLR key of the dataset "
                 "preset)", step_size)
    return OneCycleLR(
        optimizer,
        max_lr=list(max_lr) if isinstance(max_lr, Sequence) else max_lr,
        total_steps=total_steps,
        pct_start=pct_start,
        anneal_strategy=anneal_strategy,
        cycle_momentum=True,
        base_momentum=base_momentum,
        max_momentum=max_momentum,
        div_factor=div_factor,
        final_div_factor=final_div_factor,
    )


def parameter_groups(net: AdaBins, lr: float, encoder_lr_factor: float) -> list[dict[str, Any]]:
    """AdaBins' two groups: the encoder at ``lr * encoder_lr_factor``, the rest at ``lr``."""
    return [
        {"params": net.encoder_parameters(), "lr": lr * encoder_lr_factor, "name": "encoder"},
        {"params": net.head_parameters(), "lr": lr, "name": "head"},
    ]


def group_max_lr(lr: float, encoder_lr_factor: float, scalar_max_lr: bool) -> float | list[float]:
    """OneCycle's ``max_lr``: per group (encoder really at ``lr * factor``), or the scalar ``lr``
    of AdaBins' code (spec A.6 quirk: both groups then follow the same schedule)."""
    return lr if scalar_max_lr else [lr * encoder_lr_factor, lr]


def flip_average_depth(net: AdaBins, image: Tensor, conditions: Sequence[str], min_depth: float,
                       max_depth: float, flip_average: bool = True) -> Tensor:
    """AdaBins' test-time prediction (spec A.8) at the input size ``[B,1,H,W]``.

    Predict on the image and on its mirror, clip both to ``[min_depth, max_depth]``, flip the
    second back and average; upsample bilinearly (corners aligned) to the input size; inf ->
    ``max_depth``, NaN -> ``min_depth``. ``flip_average=False``: the single prediction.
    """
    depth = net(image, conditions)[1].clamp(min_depth, max_depth)
    if flip_average:
        mirrored = net(flip_horizontally(image), conditions)[1].clamp(min_depth, max_depth)
        depth = 0.5 * (depth + flip_horizontally(mirrored))
    depth = F.interpolate(depth, size=image.shape[-2:], mode="bilinear", align_corners=True)
    return torch.nan_to_num(depth, nan=min_depth, posinf=max_depth, neginf=min_depth)


#: The ``pp`` fusions of :class:`Supervised` (see its ``pp_fusion``).
PP_FUSIONS = ("mean", "ramp")


class Supervised(DepthMethod):
    """AdaBins trained on sparse LiDAR GT (SILog + bin Chamfer), md4all-AD through its inputs.

    Training input: ``IMAGE_INPUT`` (easy or translated, colour-jittered), each sample mirrored
    with ``flip_probability`` together with its GT (AdaBins flips per item); target ``DEPTH_GT``
    (the dataset's train split must load it: ``dataset.train_depth_gt``, set by
    ``method=supervised``). Evaluation: :func:`flip_average_depth` of the clean key frame, scored
    by :class:`DepthMetrics` per condition like every md4all method.

    Args:
        depth_net: the :class:`AdaBins` net that is trained and deployed.
        loss: SILog + Chamfer.
        optimizer: ``f(param_groups) -> Optimizer`` (Hydra ``_partial_``; AdamW, weight decay 0.1).
        scheduler: ``f(optimizer, max_lr=, total_steps=) -> LRScheduler`` (:func:`one_cycle`) or
            ``None`` (constant lr).
        scheduler_interval: ``step`` (OneCycle) or ``epoch``.
        lr: peak lr of the decoder / mini-ViT / ``conv_out`` (AdaBins: 3.57e-4).
        encoder_lr_factor: the encoder's lr relative to ``lr`` (AdaBins: 1/10).
        scalar_max_lr: reproduce AdaBins' OneCycle quirk (``profile=official``): a scalar
            ``max_lr`` resets both groups, so the encoder trains at the full lr.
        gradient_clip_norm: global L2 norm clipping every step (AdaBins: 0.1; ``None``: off).
            ``trainer.gradient_clip_val``, when set, takes precedence.
        flip_probability: per-sample horizontal flip of input and GT in training.
        eval_min_depth, eval_max_depth: GT validity range of the metrics and the prediction clip.
        eval_normalization: test-time normaliser instead of the net's own (``None``: its own).
        val_flip_average, test_flip_average: flip averaging in validation (AdaBins: no) and
            test (AdaBins' evaluate.py: yes).
        monitor: the metric the best checkpoint is chosen by (kept for the record).
        pp_fusion: how the evaluation protocol's ``pp`` modes fuse the depth of the image and of
            its mirror: ``mean`` (AdaBins' own test-time flip, A.8) or ``ramp`` (md4all's
            Monodepth ramp in disparity space, spec §10; ``profile=official``).
        sample_images_per_condition: pictures per condition written after each evaluation.
        pose_net: must be ``None``; a model config with a pose net (``model=small``) means the
            AdaBins model was not selected (the error says how).
        pose_temporal_ordering: not used (no pose net); accepted because ``dataset=synthetic``
            sets it for the self-supervised methods.
        build_config: the model/method config as JSON (``md4all.methods.build.load_module``).
    """

    def __init__(
        self,
        depth_net: AdaBins,
        loss: SupervisedLoss,
        optimizer: OptimizerFactory,
        scheduler: SchedulerFactory | None = None,
        scheduler_interval: str = "step",
        lr: float = 3.57e-4,
        encoder_lr_factor: float = 0.1,
        scalar_max_lr: bool = False,
        gradient_clip_norm: float | None = 0.1,
        flip_probability: float = 0.5,
        eval_min_depth: float = 0.1,
        eval_max_depth: float = 80.0,
        eval_normalization: Mapping[str, Any] | None = None,
        val_flip_average: bool = False,
        test_flip_average: bool = True,
        monitor: str = "val/all/abs_rel",
        pp_fusion: str = "mean",
        sample_images_per_condition: int = 2,
        pose_net: nn.Module | None = None,
        pose_temporal_ordering: bool = False,
        build_config: str | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(depth_net, AdaBins):
            raise ValueError(f"{MODEL_HINT} (got a {type(depth_net).__name__} depth net)")
        if pose_net is not None:
            raise ValueError(f"{MODEL_HINT} (the model config also defines a pose_net)")
        if lr <= 0 or encoder_lr_factor <= 0:
            raise ValueError(f"lr and encoder_lr_factor must be > 0, got {lr}, {encoder_lr_factor}")
        if pp_fusion not in PP_FUSIONS:
            raise ValueError(f"pp_fusion must be one of {PP_FUSIONS}, got {pp_fusion!r}")
        if gradient_clip_norm is not None and gradient_clip_norm <= 0:
            raise ValueError(f"gradient_clip_norm must be > 0 or null, got {gradient_clip_norm}")
        self.save_hyperparameters(ignore=["depth_net", "pose_net", "loss", "optimizer",
                                          "scheduler"])
        self.depth_net = depth_net
        self.loss = loss
        self.lr = lr
        self.encoder_lr_factor = encoder_lr_factor
        self.scalar_max_lr = scalar_max_lr
        self.gradient_clip_norm = gradient_clip_norm
        self.val_flip_average = val_flip_average
        self.test_flip_average = test_flip_average
        self.pp_fusion = pp_fusion
        self.init_training(optimizer, scheduler, scheduler_interval, flip_probability)
        self.eval_min_depth = eval_min_depth
        self.init_evaluation(eval_min_depth, eval_max_depth, sample_images_per_condition,
                             eval_normalization)

    def networks(self) -> dict[str, nn.Module]:
        """The networks a checkpoint holds, by attribute name."""
        return {"depth_net": self.depth_net}

    def flip_batch(self, image: Tensor, gt: Tensor) -> tuple[Tensor, Tensor]:
        """Mirror each sample (input ``[B,3,H,W]`` and GT ``[B,1,Hg,Wg]``) with the flip chance."""
        flip = torch.rand(image.shape[0], device=image.device) < self.flip_probability
        if not bool(flip.any()):
            return image, gt
        pick = flip.view(-1, 1, 1, 1)
        return (torch.where(pick, flip_horizontally(image), image),
                torch.where(pick, flip_horizontally(gt), gt))

    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """``{"loss", "silog", "chamfer"}`` of one batch; ``"loss"`` is optimised."""
        if keys.DEPTH_GT not in batch:
            raise KeyError(
                "the training batch has no LiDAR GT (depth_gt): the dataset's train split must "
                "load it (dataset.train_depth_gt=true, set by method=supervised; or "
                "dataset.datamodule.train.load_depth=true)"
            )
        image, gt = batch[keys.IMAGE_INPUT], batch[keys.DEPTH_GT]
        if self.training and self.flip_probability > 0:
            image, gt = self.flip_batch(image, gt)
        bin_edges, depth = self.depth_net(image, list(batch[keys.INPUT_CONDITION]))
        return self.loss(bin_edges, depth, gt)

    def evaluation_depth(self, image: Tensor, conditions: Sequence[str],
                         flip_average: bool | None = None) -> Tensor:
        """Depth ``[B,1,H,W]`` of clean frames as evaluated (``None``: the test setting)."""
        flip = self.test_flip_average if flip_average is None else flip_average
        with self.evaluation_normalizer():
            return flip_average_depth(self.depth_net, image, conditions,
                                      self.eval_min_depth, self.eval_max_depth, flip)

    @override
    def evaluate_batch(self, batch: Mapping[str, Any], metrics: DepthMetrics,
                       metrics_pp: DepthMetrics | None = None) -> Tensor:
        """Update ``metrics`` with the depth of the clean key frames and ``metrics_pp`` with
        AdaBins' flip average of it (the mean of two depths, A.8) -> depth ``[B,1,H,W]``."""
        image = batch[keys.IMAGE][0]
        conditions = list(batch[keys.CONDITION])
        flip = self.test_flip_average if metrics is self.test_metrics else self.val_flip_average
        depth = self.evaluation_depth(image, conditions, flip)
        metrics.update(depth, batch[keys.DEPTH_GT], conditions)
        if metrics_pp is not None:
            metrics_pp.update(self.evaluation_depth(image, conditions, True),
                              batch[keys.DEPTH_GT], conditions)
        self._collect_samples(image, 1.0 / depth, batch[keys.DEPTH_GT], conditions)
        return depth

    @override
    def configure_optimizers(self) -> Any:
        """AdamW over AdaBins' two groups; OneCycle over the run's optimiser steps."""
        optimizer = self.optimizer_factory(
            parameter_groups(self.depth_net, self.lr, self.encoder_lr_factor)
        )
        if self.scheduler_factory is None:
            return optimizer
        total = self.trainer.estimated_stepping_batches
        if not math.isfinite(total) or total < 1:
            raise ValueError("the OneCycle schedule needs a finite run: set trainer.max_steps or "
                             f"trainer.max_epochs (estimated steps: {total})")
        scheduler = self.scheduler_factory(
            optimizer,
            max_lr=group_max_lr(self.lr, self.encoder_lr_factor, self.scalar_max_lr),
            total_steps=int(total),
        )
        return {"optimizer": optimizer,
                "lr_scheduler": {"scheduler": scheduler, "interval": self.scheduler_interval}}

    @override
    def configure_gradient_clipping(self, optimizer: torch.optim.Optimizer,
                                    gradient_clip_val: float | None = None,
                                    gradient_clip_algorithm: str | None = None) -> None:
        if gradient_clip_val is None and self.gradient_clip_norm is not None:
            gradient_clip_val, gradient_clip_algorithm = self.gradient_clip_norm, "norm"
        self.clip_gradients(optimizer, gradient_clip_val=gradient_clip_val,
                            gradient_clip_algorithm=gradient_clip_algorithm)
