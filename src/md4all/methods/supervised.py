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
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.optim.lr_scheduler import OneCycleLR
from typing_extensions import override

from md4all.data import keys
from md4all.losses.supervised import SupervisedLoss
from md4all.methods.base import PP_FUSIONS, DepthMethod, flip_horizontally
from md4all.models.adabins import AdaBins

log = logging.getLogger(__name__)

MODEL_HINT = ("method=supervised needs an AdaBins depth net: add model=adabins (tiny on "
              "dataset=synthetic), or use ablation=sup_all / sup_day / sup_ad_dTr / sup_ad_dnTr")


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
) -> OneCycleLR:
    """AdaBins' OneCycle schedule (spec A.6), stepped every iteration.

    Args:
        optimizer: the AdamW optimiser (its first beta is cycled as the momentum).
        max_lr: one peak lr for every group (AdaBins' code, which overrides the groups' lr) or one
            per parameter group.
        total_steps: optimiser steps of the whole run.
        pct_start, div_factor, final_div_factor, base_momentum, max_momentum, anneal_strategy:
            ``OneCycleLR``'s (AdaBins: 0.3, 25, 100, 0.85, 0.95, cosine).
    """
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


def adabins_depth(net: AdaBins, image: Tensor, conditions: Sequence[str], min_depth: float,
                  max_depth: float) -> Tensor:
    """AdaBins' test-time depth (spec A.8) of ``image [B,3,H,W]`` -> ``[B,1,H,W]``, metres.

    The prediction is clipped to ``[min_depth, max_depth]`` and upsampled bilinearly (corners
    aligned) to the input size; NaN -> ``min_depth``. AdaBins' flip average of it is
    :meth:`~md4all.methods.base.DepthMethod.flip_post_processed_depth` with ``fusion="mean"``.
    """
    depth = net(image, conditions)[1].clamp(min_depth, max_depth)
    depth = F.interpolate(depth, size=image.shape[-2:], mode="bilinear", align_corners=True)
    return torch.nan_to_num(depth, nan=min_depth, posinf=max_depth, neginf=min_depth)


class Supervised(DepthMethod):
    """AdaBins trained on sparse LiDAR GT (SILog + bin Chamfer), md4all-AD through its inputs.

    Training input: ``IMAGE_INPUT`` (easy or translated, colour-jittered), each sample mirrored
    with ``flip_probability`` together with its GT (AdaBins flips per item); target ``DEPTH_GT``
    (the dataset's train split must load it: ``trains_on_depth_gt`` makes ``md4all.train`` set
    ``data.train.load_depth``). Evaluation: :func:`adabins_depth` of the clean key frame, flip-averaged
    where ``val_flip_average`` / ``test_flip_average`` say, scored per condition like every md4all
    method.

    Args:
        depth_net: the :class:`AdaBins` net that is trained and deployed.
        loss: SILog + Chamfer.
        lr: peak lr of the decoder / mini-ViT / ``conv_out`` (AdaBins: 3.57e-4).
        encoder_lr_factor: the encoder's lr relative to ``lr`` (AdaBins: 1/10).
        scalar_max_lr: reproduce AdaBins' OneCycle quirk (``profile=official``): a scalar
            ``max_lr`` resets both groups, so the encoder trains at the full lr.
        gradient_clip_norm: global L2 norm clipping every step (AdaBins: 0.1; ``None``: off).
            ``trainer.gradient_clip_val``, when set, takes precedence.
        val_flip_average, test_flip_average: flip averaging in validation (AdaBins: no) and
            test (AdaBins' evaluate.py: yes).
        pp_fusion: how the evaluation protocol's ``pp`` modes fuse the depth of the image and of
            its mirror: ``mean`` (AdaBins' own test-time flip, A.8) or ``ramp`` (md4all's
            Monodepth ramp in disparity space, spec §10; ``profile=official``).
        pose_net: must be ``None``; a model config with a pose net (``model=resnet18``) means the
            AdaBins model was not selected (the error says how).
        **shared: the arguments of every method (:class:`~md4all.methods.base.DepthMethod`):
            ``optimizer`` ``f(param_groups) -> Optimizer`` (AdamW, weight decay 0.1),
            ``scheduler`` ``f(optimizer, max_lr=, total_steps=)`` (:func:`one_cycle`) or
            ``None``, ``flip_probability`` (per sample, input and GT together), ``eval_*`` (also
            the prediction clip), ...; here ``scheduler_interval`` defaults to ``step``
            (OneCycle) and ``monitor`` to ``val/all/abs_rel``.
    """

    trains_on_depth_gt: ClassVar[bool] = True

    def __init__(
        self,
        depth_net: AdaBins,
        loss: SupervisedLoss,
        lr: float = 3.57e-4,
        encoder_lr_factor: float = 0.1,
        scalar_max_lr: bool = False,
        gradient_clip_norm: float | None = 0.1,
        val_flip_average: bool = False,
        test_flip_average: bool = True,
        pp_fusion: str = "mean",
        pose_net: nn.Module | None = None,
        **shared: Any,
    ) -> None:
        shared.setdefault("scheduler_interval", "step")
        shared.setdefault("monitor", "val/all/abs_rel")
        super().__init__(**shared)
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

    @override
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

    @override
    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """``{"loss", "silog", "chamfer"}`` of one batch; ``"loss"`` is optimised."""
        if keys.DEPTH_GT not in batch:
            raise KeyError(
                "the training batch has no LiDAR GT (depth_gt): the dataset's train split must "
                "load it (data.train.load_depth=true, which md4all.train sets for this method)"
            )
        image, gt = batch[keys.IMAGE_INPUT], batch[keys.DEPTH_GT]
        if self.training and self.flip_probability > 0:
            image, gt = self.flip_batch(image, gt)
        bin_edges, depth = self.depth_net(image, list(batch[keys.INPUT_CONDITION]))
        return self.loss(bin_edges, depth, gt)

    @override
    def predict_depth(self, batch: Mapping[str, Any]) -> Tensor:
        """:func:`adabins_depth` ``[B,1,H,W]`` of the clean key frames (test-time normaliser),
        clipped to ``[eval_min_depth, eval_max_depth]``."""
        with self.evaluation_normalizer():
            return adabins_depth(self.depth_net, batch[keys.IMAGE][0], list(batch[keys.CONDITION]),
                                 self.eval_min_depth, self.eval_max_depth)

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
