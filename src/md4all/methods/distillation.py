"""md4all-DD: a depth net distilled from a frozen day-trained baseline (spec §8.5, §9)."""

from __future__ import annotations

import copy
import logging
from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor, nn
from typing_extensions import override

from md4all.data import keys
from md4all.losses.distillation import DistillationLoss
from md4all.losses.self_supervised import SelfSupervisedLoss
from md4all.methods.base import DepthMethod
from md4all.methods.build import CHECKPOINT_CHOICES
from md4all.methods.self_supervised import relative_poses
from md4all.methods.teacher import load_teacher_depth_net
from md4all.models.depth_net import DepthNet

log = logging.getLogger(__name__)

TEACHER_BN_MODES = ("eval", "train")
TEACHER_NORMALIZATIONS = ("teacher", "student")


def select(batch: Mapping[str, Any], mask: Tensor) -> dict[str, Any]:
    """The samples of a collated batch where ``mask`` (bool ``[B]``) is true."""
    index = mask.nonzero().flatten().tolist()
    out: dict[str, Any] = {}
    for key, value in batch.items():
        if isinstance(value, Tensor):
            out[key] = value[mask]
        elif isinstance(value, Mapping):
            out[key] = select(value, mask)
        elif isinstance(value, (list, tuple)):
            out[key] = [value[i] for i in index]
        else:
            out[key] = value
    return out


class DayDistillation(DepthMethod):
    """Train a depth net only by matching a frozen teacher's disparities (md4all-DD).

    The student sees the depth input (``IMAGE_INPUT``: easy or translated, augmented, batch-flipped
    with ``flip_probability``); the teacher sees the clean easy key frame ``IMAGE[0]``, unflipped,
    with the real ``CONDITION``. The loss is :class:`DistillationLoss` only.

    The teacher is loaded from ``teacher`` when fitting starts (``setup("fit")``), not here, so a
    DD checkpoint can be evaluated without the teacher file. It is kept outside the module registry
    (a plain tuple attribute): it is not in ``parameters()`` (so never in the optimiser),
    ``state_dict()`` or checkpoints, and not affected by Lightning's ``train()``/``eval()``; it is
    moved to the module's device in ``on_fit_start``. Resuming a fit reloads it from ``teacher``.

    Args:
        depth_net: the student, the network that is trained and deployed.
        teacher: path of the baseline checkpoint (.ckpt or run folder); needed only to fit.
        loss: the distillation loss.
        teacher_checkpoint: which checkpoint of a teacher run folder: ``last`` (the authors'
            ``last.ckpt``, spec §9) or ``best`` (the best by the baseline's monitor).
        teacher_bn_mode: ``"eval"`` (BN running stats, frozen) or ``"train"`` (the authors' Q5:
            batch statistics, running stats updated; they only matter if the teacher is later
            run in eval mode, which DD never does).
        teacher_normalization: ``"teacher"`` (its own normaliser, from its checkpoint) or
            ``"student"`` (the authors' Q6: a copy of the student's normaliser, e.g. Daytime).
        pose_net: the pose net; kept (and trained) only with ``easy_loss``. Otherwise discarded:
            the authors run it during DD but it gets no gradient, so it changes nothing.
        easy_loss: ablation A11: samples whose depth input is easy (not translated) are trained
            with these self-supervised losses instead, translated ones by distillation; the
            loss is the sample-weighted mean of the two parts. ``None``: distillation only (DD).
        pose_temporal_ordering: the pose-input order with ``easy_loss`` (see
            :func:`md4all.methods.self_supervised.relative_poses`).
        **shared: the arguments of every method (:class:`~md4all.methods.base.DepthMethod`:
            ``optimizer``, which gets the student only, ``flip_probability`` of the whole batch's
            student input, ``eval_*``, ...); here ``monitor`` defaults to the authors' DD monitor
            ``val/night/abs_rel_pp`` and ``val_flip_post_process`` to ``True`` (one more
            forward pass per validation batch).
    """

    def __init__(
        self,
        depth_net: DepthNet,
        teacher: str | None,
        loss: DistillationLoss,
        teacher_checkpoint: str = "last",
        teacher_bn_mode: str = "eval",
        teacher_normalization: str = "teacher",
        pose_net: nn.Module | None = None,
        easy_loss: SelfSupervisedLoss | None = None,
        pose_temporal_ordering: bool = False,
        **shared: Any,
    ) -> None:
        shared.setdefault("monitor", "val/night/abs_rel_pp")
        shared.setdefault("val_flip_post_process", True)
        super().__init__(**shared)
        if teacher_bn_mode not in TEACHER_BN_MODES:
            raise ValueError(
                f"teacher_bn_mode must be one of {TEACHER_BN_MODES}, got {teacher_bn_mode!r}"
            )
        if teacher_normalization not in TEACHER_NORMALIZATIONS:
            raise ValueError(f"teacher_normalization must be one of {TEACHER_NORMALIZATIONS}, "
                             f"got {teacher_normalization!r}")
        self.save_hyperparameters(
            ignore=["depth_net", "pose_net", "loss", "easy_loss", "optimizer", "scheduler"]
        )
        if easy_loss is not None and pose_net is None:
            raise ValueError("easy_loss (ablation A11) needs the pose net: pass pose_net")
        self.pose_net = pose_net if easy_loss is not None else None
        self.easy_loss = easy_loss
        self.pose_temporal_ordering = pose_temporal_ordering
        self.depth_net = depth_net
        self.loss = loss
        if teacher_checkpoint not in CHECKPOINT_CHOICES:
            raise ValueError(f"teacher_checkpoint must be one of {CHECKPOINT_CHOICES}, "
                             f"got {teacher_checkpoint!r}")
        self.teacher_path = teacher
        self.teacher_checkpoint = teacher_checkpoint
        self.teacher_bn_mode = teacher_bn_mode
        self.teacher_normalization = teacher_normalization
        # A tuple, so nn.Module does not register the teacher (see the class docstring).
        self._teacher: tuple[DepthNet, ...] = ()

    @property
    def teacher(self) -> DepthNet:
        """The frozen teacher depth net; available once :meth:`load_teacher` has run."""
        if not self._teacher:
            raise RuntimeError(
                "the DD teacher is not loaded: fit the module or call load_teacher()"
            )
        return self._teacher[0]

    def load_teacher(self) -> DepthNet:
        """Load, freeze and configure the teacher from ``teacher`` (once); returns it."""
        if self._teacher:
            return self._teacher[0]
        if self.teacher_path is None:
            raise ValueError("DayDistillation needs a teacher to fit: set teacher=PATH to "
                             "a baseline checkpoint written by md4all.train")
        teacher = load_teacher_depth_net(self.teacher_path, self.teacher_checkpoint)
        if self.teacher_normalization == "student":
            teacher.normalizer = copy.deepcopy(self.depth_net.normalizer)
        teacher.requires_grad_(False)
        teacher.train(self.teacher_bn_mode == "train")
        log.info("DD teacher: %s, %s checkpoint (BN %s mode, %s normaliser %r)", self.teacher_path,
                 self.teacher_checkpoint, self.teacher_bn_mode, self.teacher_normalization, teacher.normalizer)
        self._teacher = (teacher.to(device=self.device, dtype=self.dtype),)
        return teacher

    @override
    def setup(self, stage: str) -> None:
        if stage == "fit":
            self.load_teacher()

    @override
    def on_fit_start(self) -> None:
        super().on_fit_start()
        self._teacher = (self.teacher.to(device=self.device, dtype=self.dtype),)

    def teacher_disparities(self, batch: Mapping[str, Any]) -> list[Tensor]:
        """Teacher disparities of the clean easy key frame, unflipped, per scale ``[B,1,h,w]``."""
        teacher = self.teacher
        teacher.train(self.teacher_bn_mode == "train")
        with torch.no_grad():
            return teacher(batch[keys.IMAGE][0], list(batch[keys.CONDITION]))

    @override
    def predict_depth(self, batch: Mapping[str, Any]) -> Tensor:
        """1 / the student's scale-0 disparity ``[B,1,H,W]`` (test-time normaliser)."""
        with self.evaluation_normalizer():
            return self.depth_net.predict_depth(batch[keys.IMAGE][0], list(batch[keys.CONDITION]))

    @override
    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """``{"loss", "distillation", ...}`` of one batch; ``"loss"`` is optimised."""
        disps = self.predict_disparities(batch)
        if self.easy_loss is None:
            distillation = self.loss(disps, self.teacher_disparities(batch))
            return {"loss": distillation, "distillation": distillation}
        return self._hybrid_losses(batch, disps)

    def _hybrid_losses(self, batch: Mapping[str, Any], disps: list[Tensor]) -> dict[str, Tensor]:
        """A11: distillation on the translated samples, self-supervision on the easy ones."""
        translated = batch[keys.IS_TRANSLATED].bool()
        easy = ~translated
        total = disps[0].new_zeros(())
        terms: dict[str, Tensor] = {}
        batch_size = translated.numel()
        if translated.any():
            teacher = self.teacher_disparities(select(batch, translated))
            terms["distillation"] = self.loss([d[translated] for d in disps], teacher)
            total = total + terms["distillation"] * translated.sum() / batch_size
        if easy.any():
            part = select(batch, easy)
            poses = relative_poses(self.pose_net, part[keys.IMAGE_POSE],
                                   list(part[keys.POSE_CONDITION]), self.pose_temporal_ordering)
            ss = self.easy_loss(images=part[keys.IMAGE], disps=[d[easy] for d in disps],
                                poses=poses, K=part[keys.K], inv_K=part[keys.INV_K],
                                pose_gt=part.get(keys.POSE_GT))
            terms.update({f"easy/{k}": v for k, v in ss.items() if k != "loss"})
            total = total + ss["loss"] * easy.sum() / batch_size
        return {"loss": total, **terms}

    @override
    def networks(self) -> dict[str, nn.Module]:
        """The networks a checkpoint holds, by attribute name (not the teacher)."""
        nets: dict[str, nn.Module] = {"depth_net": self.depth_net}
        if self.pose_net is not None:
            nets["pose_net"] = self.pose_net
        return nets
