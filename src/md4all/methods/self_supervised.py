"""Self-supervised depth: md4all's baseline (Monodepth2 + velocity), Monodepth2 itself, and AD."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.utilities import rank_zero_only
from torch import Tensor, nn
from typing_extensions import override

from md4all.data import keys
from md4all.eval.metrics import DepthMetrics, flip_post_process
from md4all.geometry.pose import invert_pose
from md4all.losses.self_supervised import SelfSupervisedLoss
from md4all.models.depth_net import DepthNet
from md4all.models.normalization import InputNormalizer
from md4all.models.pose import PoseNet
from md4all.viz.colormap import colorize_disparity, colorize_sparse_depth
from md4all.viz.figures import save_depth_grid

log = logging.getLogger(__name__)

OptimizerFactory = Callable[..., torch.optim.Optimizer]
SchedulerFactory = Callable[..., torch.optim.lr_scheduler.LRScheduler]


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


def relative_poses(pose_net: PoseNet, frames: Mapping[int, Tensor], conditions: Sequence[str],
                   temporal_ordering: bool = False) -> dict[int, Tensor]:
    """Key -> reference camera pose ``[B,4,4]`` for every context frame of ``frames``.

    Args:
        pose_net: ``pose_net(a, b)`` predicts the transform from camera ``a`` to camera ``b``.
        frames: frame id -> pose input ``[B,3,H,W]``; 0 is the key frame.
        conditions: per-sample condition labels (normalisation).
        temporal_ordering: feed the frames in time order and invert for past frames
            (Monodepth2), so the net always sees forward motion; ``False`` is the authors'
            ``[key, ref]`` order for every frame (spec §6.2).
    """
    poses = {}
    for fid in frames:
        if fid == 0:
            continue
        if temporal_ordering and fid < 0:
            poses[fid] = invert_pose(pose_net(frames[fid], frames[0], conditions))
        else:
            poses[fid] = pose_net(frames[0], frames[fid], conditions)
    return poses


class DepthMethod(L.LightningModule):
    """What every md4all depth method shares: the (flipped) training forward and evaluation.

    The base LightningModule of the methods, which set ``depth_net``,
    call :meth:`init_training` and :meth:`init_evaluation`, and
    implement :meth:`training_losses` and :meth:`networks`.
    """

    depth_net: DepthNet
    flip_probability: float
    optimizer_factory: OptimizerFactory
    scheduler_factory: SchedulerFactory | None
    scheduler_interval: str

    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """All loss terms of one batch; ``"loss"`` is the total that is optimised."""
        raise NotImplementedError

    def networks(self) -> dict[str, nn.Module]:
        """The trained networks, by attribute name (one optimiser group each)."""
        raise NotImplementedError

    def init_training(self, optimizer: OptimizerFactory, scheduler: SchedulerFactory | None,
                      scheduler_interval: str, flip_probability: float) -> None:
        """Store the optimiser/scheduler factories and the batch-flip probability."""
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(
                f"scheduler_interval must be 'epoch' or 'step', got {scheduler_interval!r}"
            )
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.scheduler_interval = scheduler_interval
        self.flip_probability = flip_probability

    def init_evaluation(self, min_depth: float, max_depth: float, sample_images_per_condition: int,
                        normalization: Mapping[str, Any] | None = None,
                        val_flip_post_process: bool = False) -> None:
        """Set up val/test metrics, sample pictures and the test-time normalisation.

        Args:
            min_depth, max_depth: GT validity range of the metrics.
            sample_images_per_condition: pictures per condition written after each evaluation.
            normalization: :class:`InputNormalizer` arguments used instead of the depth net's
                own at evaluation (ablation A15: ``{mode: dataset}``); ``None``: the net's own.
            val_flip_post_process: validation also logs the flip post-processed metrics
                ``val/{group}/{metric}_pp`` (spec §10's ``_pp`` mode, no median scaling).
        """
        self.eval_max_depth = max_depth
        self.sample_images_per_condition = sample_images_per_condition
        self.val_metrics = DepthMetrics(min_depth=min_depth, max_depth=max_depth)
        self.test_metrics = DepthMetrics(min_depth=min_depth, max_depth=max_depth)
        self.val_metrics_pp = (DepthMetrics(min_depth=min_depth, max_depth=max_depth,
                                            median_scaling=False)
                               if val_flip_post_process else None)
        self.test_results: dict[str, float] = {}
        self.eval_normalizer = InputNormalizer(**normalization) if normalization else None
        self._samples: dict[str, list] = {}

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

    # Lightning hooks shared by every method: they rely on ``training_losses`` and ``networks``.
    #: Set from ``trainer.skip_nonfinite`` (md4all.train): skip a batch whose loss is NaN/Inf
    #: instead of stopping the run.
    skip_nonfinite: bool = False
    skipped_nonfinite: int = 0
    _drop_gradients: bool = False
    #: Set from ``trainer.channels_last`` (md4all.train): networks and image batches in
    #: channels_last memory format (faster oneDNN convolutions on CPUs; same values).
    channels_last: bool = False

    def compile_for_training(self) -> None:
        """``trainer.compile=true``: ``torch.compile`` the trained networks in place (the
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
                "set trainer.skip_nonfinite=true to skip such batches"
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
    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self.evaluate_batch(batch, self.val_metrics, self.val_metrics_pp)

    @override
    def on_validation_epoch_end(self) -> None:
        self.finish_evaluation(self.val_metrics, "val")
        if self.val_metrics_pp is not None:
            self.finish_evaluation(self.val_metrics_pp, "val", suffix="_pp")

    @override
    def test_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        self.evaluate_batch(batch, self.test_metrics)

    @override
    def on_test_epoch_end(self) -> None:
        self.test_results = self.finish_evaluation(self.test_metrics, "test")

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

    def evaluate_batch(self, batch: Mapping[str, Any], metrics: DepthMetrics,
                       metrics_pp: DepthMetrics | None = None) -> Tensor:
        """Update ``metrics`` with the scale-0 depth of the clean key frames and ``metrics_pp``
        with its flip post-processed depth (spec §10) -> disparity ``[B,1,H,W]``."""
        image = batch[keys.IMAGE][0]
        conditions = list(batch[keys.CONDITION])
        with self.evaluation_normalizer():
            disp = self.depth_net(image, conditions)[0]
            if metrics_pp is not None:
                disp_flipped = self.depth_net(flip_horizontally(image), conditions)[0]
                disp_pp = flip_post_process(disp, flip_horizontally(disp_flipped))
                metrics_pp.update(1.0 / disp_pp, batch[keys.DEPTH_GT], conditions)
        metrics.update(1.0 / disp, batch[keys.DEPTH_GT], conditions)
        self._collect_samples(image, disp, batch[keys.DEPTH_GT], conditions)
        return disp

    def _collect_samples(self, image: Tensor, disp: Tensor, gt: Tensor,
                         conditions: Sequence[str]) -> None:
        if self.sample_images_per_condition <= 0:
            return
        for i, condition in enumerate(conditions):
            rows = self._samples.setdefault(condition, [])
            if len(rows) < self.sample_images_per_condition:
                rgb = (image[i].permute(1, 2, 0).clamp(0, 1) * 255).byte().cpu().numpy()
                rows.append((rgb, disp[i, 0].float().cpu().numpy(), gt[i, 0].cpu().numpy()))

    def finish_evaluation(self, metrics: DepthMetrics, stage: str, suffix: str = ""
                          ) -> dict[str, float]:
        """Compute, log as ``{stage}/{group}/{metric}{suffix}``, reset, write the sample grid."""
        values = metrics.compute()
        metrics.reset()
        self.log_dict({f"{stage}/{k}{suffix}": float(v) for k, v in values.items()},
                      sync_dist=False)
        self._write_samples(stage)
        return values

    @rank_zero_only
    def _write_samples(self, stage: str) -> None:
        samples, self._samples = self._samples, {}
        trainer = getattr(self, "_trainer", None)
        if not samples or trainer is None:
            return
        rows, labels = [], []
        for condition in sorted(samples):
            for rgb, disp, gt in samples[condition]:
                max_depth = float(self.eval_max_depth)
                rows.append([rgb, colorize_disparity(disp), colorize_sparse_depth(gt, max_depth)])
                labels.append(condition)
        out = Path(trainer.default_root_dir) / "samples" / f"{stage}_step{trainer.global_step:06d}.png"
        if out.exists():
            return
        save_depth_grid(out, rows, row_labels=labels, col_labels=["input", "prediction", "LiDAR GT"])


class SelfSupervised(DepthMethod):
    """Monodepth2-style training of a depth and a pose network (spec §8, §9).

    ``method=baseline`` (velocity weight 0.02, metric scale), ``method=md2`` (no velocity,
    median-scaled evaluation); md4all-AD is this module fed translated depth inputs.

    Args:
        depth_net: the network that is trained and deployed.
        pose_net: relative pose key -> reference frame.
        loss: photometric + smoothness + velocity terms.
        optimizer: ``f(params) -> Optimizer`` (Hydra ``_partial_``); depth and pose get one group each.
        scheduler: ``f(optimizer) -> LRScheduler`` or ``None``.
        scheduler_interval: ``epoch`` (authors) or ``step``.
        flip_probability: chance that a whole batch's depth input is mirrored (spec §5.5).
        pose_temporal_ordering: Monodepth2's time-ordered pose inputs, inverted for past frames
            (see :func:`relative_poses`); the authors' code: ``False``.
        eval_min_depth, eval_max_depth: GT validity range of the metrics.
        eval_normalization: test-time input normalisation instead of the depth net's own
            (``None``: the net's own; ablation A15 uses ``{mode: dataset}``).
        monitor: the metric the best checkpoint is chosen by (kept for the record).
        sample_images_per_condition: pictures per condition written after each evaluation.
        build_config: the model/method config as JSON, stored in checkpoints so evaluation
            can rebuild the networks without the training command.
    """

    def __init__(
        self,
        depth_net: DepthNet,
        pose_net: PoseNet,
        loss: SelfSupervisedLoss,
        optimizer: OptimizerFactory,
        scheduler: SchedulerFactory | None = None,
        scheduler_interval: str = "epoch",
        flip_probability: float = 0.5,
        pose_temporal_ordering: bool = False,
        eval_min_depth: float = 0.1,
        eval_max_depth: float = 80.0,
        eval_normalization: Mapping[str, Any] | None = None,
        monitor: str = "val/day-clear/abs_rel",
        sample_images_per_condition: int = 2,
        build_config: str | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["depth_net", "pose_net", "loss", "optimizer", "scheduler"])
        self.depth_net = depth_net
        self.pose_net = pose_net
        self.loss = loss
        self.init_training(optimizer, scheduler, scheduler_interval, flip_probability)
        self.pose_temporal_ordering = pose_temporal_ordering
        self.init_evaluation(eval_min_depth, eval_max_depth, sample_images_per_condition,
                             eval_normalization)

    def predict_poses(self, batch: Mapping[str, Any]) -> dict[int, Tensor]:
        """Key -> reference camera pose ``[B,4,4]`` for every context frame of the batch."""
        conditions = list(batch.get(keys.POSE_CONDITION, batch[keys.CONDITION]))
        return relative_poses(self.pose_net, batch[keys.IMAGE_POSE], conditions,
                              self.pose_temporal_ordering)

    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """All loss terms of one batch; ``"loss"`` is the total that is optimised."""
        return self.loss(
            images=batch[keys.IMAGE],
            disps=self.predict_disparities(batch),
            poses=self.predict_poses(batch),
            K=batch[keys.K],
            inv_K=batch[keys.INV_K],
            pose_gt=batch.get(keys.POSE_GT),
        )

    def networks(self) -> dict[str, nn.Module]:
        """The networks a checkpoint holds, by attribute name."""
        return {"depth_net": self.depth_net, "pose_net": self.pose_net}
