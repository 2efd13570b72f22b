"""What every md4all depth method shares: the base LightningModule :class:`DepthMethod`.

A method (``SelfSupervised``, ``DayDistillation``, ``Supervised``) implements three things:
:meth:`~DepthMethod.training_losses`, :meth:`~DepthMethod.networks` and
:meth:`~DepthMethod.predict_depth`, the metric depth ``[B,1,H,W]`` of the clean key frames that
it is evaluated on. The rest lives here: the constructor arguments they all take, the training
step (non-finite guard, channels_last, compile), optimisers, flip post-processing and flip
averaging, and the val/test metrics. The protocol evaluation (:mod:`md4all.eval.evaluator`),
the artifact evaluation and the sample pictures (:mod:`md4all.methods.samples`) use only
:meth:`~DepthMethod.predict_depth` and :meth:`~DepthMethod.flip_post_processed_depth`.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any, ClassVar

import lightning as L
import torch
from torch import Tensor, nn
from typing_extensions import override

from md4all.data import keys
from md4all.eval.metrics import DepthMetrics, flip_post_process
from md4all.losses.self_supervised import SelfSupervisedLoss
from md4all.models.normalization import InputNormalizer

log = logging.getLogger(__name__)

OptimizerFactory = Callable[..., torch.optim.Optimizer]
SchedulerFactory = Callable[..., torch.optim.lr_scheduler.LRScheduler]

#: How :func:`fuse_flipped` combines a depth with the depth of the mirrored image: ``ramp``,
#: md4all's Monodepth ramp in disparity space (spec §10), or ``mean``, the mean of the two depths
#: (AdaBins' test-time flip, A.8).
PP_FUSIONS = ("ramp", "mean")
STAGES = ("val", "test")


#: The checkpoint key of a run's resolved ``run.channels_last`` / ``run.compile``.
SPEED_CHECKPOINT_KEY = "md4all_speed"


def channels_last_batch(batch: Any) -> Any:
    """Every ``[B,C,H,W]`` float tensor of a (nested) batch in channels_last memory format."""
    if isinstance(batch, Tensor):
        if batch.dim() == 4 and batch.is_floating_point():
            return batch.contiguous(memory_format=torch.channels_last)
        return batch
    if isinstance(batch, Mapping):
        return type(batch)((k, channels_last_batch(v)) for k, v in batch.items())
    return batch


def flip_horizontally(x: Tensor) -> Tensor:
    """Mirror ``[B,C,H,W]`` left-right."""
    return torch.flip(x, dims=[-1])


def mirrored_batch(batch: Mapping[str, Any]) -> dict[str, Any]:
    """The batch with its clean key frames ``IMAGE[0]`` mirrored left-right, every other entry
    (other frames, conditions, GT) as it is."""
    frames = batch[keys.IMAGE]
    return {**batch, keys.IMAGE: {**frames, 0: flip_horizontally(frames[0])}}


def fuse_flipped(depth: Tensor, mirrored_back: Tensor, fusion: str) -> Tensor:
    """Fuse a depth ``[B,1,H,W]`` with the depth of the mirrored image, mirrored back.

    ``ramp``: :func:`~md4all.eval.metrics.flip_post_process` of the two disparities (the left
    border from the mirror, the right from the image, the mean in between); ``mean``: the mean
    of the two depths in every column.
    """
    if fusion == "mean":
        return 0.5 * (depth + mirrored_back)
    if fusion == "ramp":
        return 1.0 / flip_post_process(1.0 / depth, 1.0 / mirrored_back)
    raise ValueError(f"flip fusion must be one of {PP_FUSIONS}, got {fusion!r}")


class DepthMethod(L.LightningModule, ABC):
    """The base LightningModule of the md4all depth methods.

    A subclass sets ``depth_net`` and implements :meth:`training_losses`, :meth:`networks` and
    :meth:`predict_depth`; it takes its own arguments and passes the shared ones below on
    (``**shared``), then calls ``save_hyperparameters(ignore=[...its modules..., "optimizer",
    "scheduler"])``.

    Args:
        optimizer: ``f(params) -> Optimizer`` (Hydra ``_partial_``), one group per network of
            :meth:`networks` unless the method groups otherwise.
        scheduler: ``f(optimizer) -> LRScheduler`` or ``None`` (constant lr).
        scheduler_interval: ``epoch`` (the authors) or ``step``.
        flip_probability: chance that a training input is mirrored (spec §5.5; the batch or each
            sample, as the method does it).
        eval_min_depth, eval_max_depth: GT validity range of the metrics (``Supervised`` also
            clips its prediction to it).
        eval_normalization: :class:`InputNormalizer` arguments used instead of the depth net's own
            at evaluation (ablation A15: ``{mode: dataset}``); ``None``: the net's own.
        monitor: the metric the best checkpoint is chosen by (the checkpoint callback reads it
            from the config; kept here for the record).
        val_flip_post_process: validation also logs the flip post-processed metrics
            ``val/{group}/{metric}_pp`` (spec §10's ``pp`` mode, no median scaling; one more
            forward pass per batch).
        build_config: the model/method config as JSON, stored in the checkpoint's
            hyper-parameters so evaluation can rebuild the networks without the training
            command (:func:`md4all.methods.build.load_module`).
    """

    depth_net: nn.Module
    #: The default fusion of :meth:`flip_post_processed_depth` (``Supervised``: its ``pp_fusion``).
    pp_fusion: str = "ramp"
    #: Whether the val / test metrics score the flip average (the mean of the depth of the image
    #: and of its mirror, AdaBins' test-time flip) instead of the single prediction.
    val_flip_average: bool = False
    test_flip_average: bool = False

    #: Whether the train split must load the LiDAR GT (``md4all.runs.set_train_depth_gt`` sets
    #: ``data.train.load_depth`` from it).
    trains_on_depth_gt: ClassVar[bool] = False

    def __init__(
        self,
        optimizer: OptimizerFactory,
        scheduler: SchedulerFactory | None = None,
        scheduler_interval: str = "epoch",
        flip_probability: float = 0.5,
        eval_min_depth: float = 0.1,
        eval_max_depth: float = 80.0,
        eval_normalization: Mapping[str, Any] | None = None,
        monitor: str = "val/day-clear/abs_rel",
        val_flip_post_process: bool = False,
        build_config: str | None = None,
    ) -> None:
        super().__init__()
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(
                f"scheduler_interval must be 'epoch' or 'step', got {scheduler_interval!r}"
            )
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.scheduler_interval = scheduler_interval
        self.flip_probability = flip_probability
        self.monitor = monitor
        self.eval_min_depth = eval_min_depth
        self.eval_max_depth = eval_max_depth
        self.val_metrics = DepthMetrics(min_depth=eval_min_depth, max_depth=eval_max_depth)
        self.test_metrics = DepthMetrics(min_depth=eval_min_depth, max_depth=eval_max_depth)
        self.val_metrics_pp = (DepthMetrics(min_depth=eval_min_depth, max_depth=eval_max_depth,
                                            median_scaling=False)
                               if val_flip_post_process else None)
        self.test_results: dict[str, float] = {}
        self.eval_normalizer = (InputNormalizer(**eval_normalization) if eval_normalization
                                else None)

    @abstractmethod
    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """All loss terms of one batch; ``"loss"`` is the total that is optimised."""

    @abstractmethod
    def networks(self) -> dict[str, nn.Module]:
        """The trained networks, by attribute name (one optimiser group each)."""

    @abstractmethod
    def predict_depth(self, batch: Mapping[str, Any]) -> Tensor:
        """Metric depth ``[B,1,H,W]`` (metres) of the clean key frames ``batch[IMAGE][0]``
        ``[B,3,H,W]`` (conditions ``batch[CONDITION]``), as the method is evaluated: with the
        test-time normaliser, without flip post-processing or averaging."""

    # Evaluation: predict_depth, its flip post-processing, the val/test metrics.

    @contextmanager
    def evaluation_normalizer(self) -> Iterator[None]:
        """Within the block the depth net normalises with the test-time normaliser (if any)."""
        if self.eval_normalizer is None:
            yield
            return
        own = self.depth_net.normalizer
        self.depth_net.normalizer = self.eval_normalizer
        try:
            yield
        finally:
            self.depth_net.normalizer = own

    def flip_post_processed_depth(self, batch: Mapping[str, Any], depth: Tensor | None = None,
                                  fusion: str | None = None) -> Tensor:
        """The depth ``[B,1,H,W]`` fused with the depth of the mirrored key frames.

        Args:
            batch: as for :meth:`predict_depth`.
            depth: ``predict_depth(batch)`` when already computed.
            fusion: one of :data:`PP_FUSIONS` (:func:`fuse_flipped`); ``None``:
                :attr:`pp_fusion`, the evaluation protocol's ``pp`` mode for this method.
        """
        if depth is None:
            depth = self.predict_depth(batch)
        mirrored = flip_horizontally(self.predict_depth(mirrored_batch(batch)))
        return fuse_flipped(depth, mirrored, self.pp_fusion if fusion is None else fusion)

    def evaluation_depth(self, batch: Mapping[str, Any], stage: str = "test") -> Tensor:
        """The depth ``[B,1,H,W]`` the method's own ``stage`` metrics score: :meth:`predict_depth`,
        or its flip average (``mean`` fusion) where :attr:`val_flip_average` /
        :attr:`test_flip_average` ask for it."""
        if stage not in STAGES:
            raise ValueError(f"stage must be one of {STAGES}, got {stage!r}")
        flip_average = self.val_flip_average if stage == "val" else self.test_flip_average
        depth = self.predict_depth(batch)
        return self.flip_post_processed_depth(batch, depth, fusion="mean") if flip_average else depth

    def evaluate_batch(self, batch: Mapping[str, Any], stage: str) -> None:
        """Update the ``stage`` metrics with :meth:`evaluation_depth` and, in validation with
        ``val_flip_post_process``, the ``_pp`` metrics with :meth:`flip_post_processed_depth`."""
        conditions = list(batch[keys.CONDITION])
        gt = batch[keys.DEPTH_GT]
        depth = self.evaluation_depth(batch, stage)
        (self.val_metrics if stage == "val" else self.test_metrics).update(depth, gt, conditions)
        if stage == "val" and self.val_metrics_pp is not None:
            depth_pp = self.flip_post_processed_depth(
                batch, None if self.val_flip_average else depth)
            self.val_metrics_pp.update(depth_pp, gt, conditions)

    def finish_evaluation(self, metrics: DepthMetrics, stage: str, suffix: str = ""
                          ) -> dict[str, float]:
        """Compute, log as ``{stage}/{group}/{metric}{suffix}`` and reset ``metrics``."""
        values = metrics.compute()
        metrics.reset()
        self.log_dict({f"{stage}/{k}{suffix}": float(v) for k, v in values.items()},
                      sync_dist=False)
        return values

    @override
    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self.evaluate_batch(batch, "val")

    @override
    def on_validation_epoch_end(self) -> None:
        self.finish_evaluation(self.val_metrics, "val")
        if self.val_metrics_pp is not None:
            self.finish_evaluation(self.val_metrics_pp, "val", suffix="_pp")

    @override
    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self.evaluate_batch(batch, "test")

    @override
    def on_test_epoch_end(self) -> None:
        self.test_results = self.finish_evaluation(self.test_metrics, "test")

    # Training: the (flipped) forward, the non-finite guard, memory format, compile, optimisers.

    #: Set from ``run.skip_nonfinite`` (md4all.train): skip a batch whose loss is NaN/Inf
    #: instead of stopping the run.
    skip_nonfinite: bool = False
    skipped_nonfinite: int = 0
    _drop_gradients: bool = False
    #: Set from ``run.channels_last`` (md4all.train): networks and image batches in
    #: channels_last memory format (faster oneDNN convolutions on CPUs; same values).
    channels_last: bool = False
    #: The run's resolved ``run.channels_last`` / ``run.compile`` (:mod:`md4all.speed`), saved
    #: in its checkpoints so that a resumed run keeps them; None outside md4all.train.
    speed: Any = None

    @override
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        if self.speed is not None:
            checkpoint[SPEED_CHECKPOINT_KEY] = {"channels_last": bool(self.speed.channels_last),
                                          "compile": bool(self.speed.compile)}

    def predict_disparities(self, batch: Mapping[str, Any]) -> list[Tensor]:
        """Depth-net disparities of the depth input, per scale ``[B,1,h,w]``.

        In training the whole batch is mirrored with ``flip_probability`` and the outputs are
        mirrored back (spec §5.5, the authors' batch-level flip of the depth input only).
        """
        image = batch[keys.IMAGE_INPUT]
        conditions = list(batch[keys.INPUT_CONDITION])
        flip = self.training and bool(torch.rand(()) < self.flip_probability)
        if not flip:
            return self.depth_net(image, conditions)
        return [flip_horizontally(d) for d in self.depth_net(flip_horizontally(image), conditions)]

    def compile_for_training(self) -> None:
        """``run.compile=true``: ``torch.compile`` the trained networks in place (the
        state-dict keys stay the same) and run the photometric losses on compiled kernels."""
        for net in self.networks().values():
            net.compile()
        for module in self.modules():
            if isinstance(module, SelfSupervisedLoss):
                module.compiled = True

    def apply_memory_format(self) -> None:
        """Convert the networks to channels_last when :attr:`channels_last` is set."""
        if self.channels_last:
            self.to(memory_format=torch.channels_last)

    @override
    def on_fit_start(self) -> None:
        self.apply_memory_format()

    @override
    def on_test_start(self) -> None:
        self.apply_memory_format()

    @override
    def on_after_batch_transfer(self, batch: Any, dataloader_idx: int) -> Any:
        return channels_last_batch(batch) if self.channels_last else batch

    def _nonfinite(self, loss: Tensor, batch: Mapping[str, Any], batch_idx: int) -> bool:
        """Whether to skip this batch; raises when the loss is not finite and skipping is off.

        With several ranks the decision is shared, so that every rank skips the same step.
        """
        bad = (~torch.isfinite(loss.detach())).to(torch.float32)
        if self.trainer.world_size > 1:
            bad = self.trainer.strategy.reduce(bad, reduce_op="max")
        if not bad.item():
            return False
        samples = batch.get(keys.SAMPLE_ID)
        where = (f"step {self.global_step}, batch {batch_idx}, samples "
                 f"{list(samples) if samples is not None else 'unknown'}")
        if not self.skip_nonfinite:
            raise FloatingPointError(
                f"non-finite training loss ({loss.item()}) at {where}; "
                "set run.skip_nonfinite=true to skip such batches"
            )
        self.skipped_nonfinite += 1
        log.warning("skipping a batch with a non-finite loss at %s (%d skipped so far)",
                    where, self.skipped_nonfinite)
        return True

    @override
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor | None:
        losses = self.training_losses(batch)
        batch_size = batch[keys.IMAGE_INPUT].shape[0]
        if self._nonfinite(losses["loss"], batch, batch_idx):
            self.log("train/skipped_nonfinite", float(self.skipped_nonfinite),
                     batch_size=batch_size)
            if self.trainer.world_size == 1:
                return None  # Lightning skips backward and the optimiser step
            # Lightning cannot skip a step with several ranks: every rank backpropagates a zero
            # that reaches each trained parameter (so DDP's all-reduce matches), and
            # on_before_optimizer_step then drops the gradients
            self._drop_gradients = True
            trained = [p.sum() for p in self.parameters() if p.requires_grad]
            return torch.stack(trained).sum() * 0.0
        self.log("train/loss", losses["loss"], prog_bar=True, batch_size=batch_size)
        self.log_dict({f"train/{k}": v for k, v in losses.items() if k != "loss"},
                      batch_size=batch_size)
        return losses["loss"]

    @override
    def on_before_optimizer_step(self, optimizer: torch.optim.Optimizer) -> None:
        """After a skipped batch on several ranks: no gradients, so the optimiser leaves every
        parameter and its state alone. (Lightning's GradScaler has already unscaled the zero
        gradients by now and found them finite; it steps, and the optimiser skips them.)"""
        if not self._drop_gradients:
            return
        self._drop_gradients = False
        for group in optimizer.param_groups:
            for param in group["params"]:
                param.grad = None

    @override
    def configure_optimizers(self) -> Any:
        """One optimiser group per trained network (spec §9: depth and pose, same lr)."""
        groups = [{"params": net.parameters()} for net in self.networks().values()]
        optimizer = self.optimizer_factory(groups)
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer)
        return {"optimizer": optimizer,
                "lr_scheduler": {"scheduler": scheduler, "interval": self.scheduler_interval}}
