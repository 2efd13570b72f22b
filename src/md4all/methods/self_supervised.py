"""Self-supervised depth: md4all's baseline (Monodepth2 + velocity), Monodepth2 itself, and AD."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from torch import Tensor, nn
from typing_extensions import override

from md4all.data import keys
from md4all.geometry.pose import invert_pose
from md4all.losses.self_supervised import SelfSupervisedLoss
from md4all.losses.temporal import temporal_consistency_loss
from md4all.methods.base import DepthMethod
from md4all.models.depth_net import DepthNet
from md4all.models.pose import PoseNet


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


class SelfSupervised(DepthMethod):
    """Monodepth2-style training of a depth and a pose network (spec §8, §9).

    ``method=baseline`` (velocity weight 0.02, metric scale), ``method=md2`` (no velocity,
    median-scaled evaluation); md4all-AD is this module fed translated depth inputs.

    Args:
        depth_net: the network that is trained and deployed.
        pose_net: relative pose key -> reference frame.
        loss: photometric + smoothness + velocity terms.
        pose_temporal_ordering: Monodepth2's time-ordered pose inputs, inverted for past frames
            (see :func:`relative_poses`); the authors' code: ``False``.
        temporal_consistency_weight: weight of a temporal consistency term (not the paper's;
            ablation ``tc_AD``): the depth of the key input against the depth net's depth of
            the clean easy frame +1 (else -1), carried by the predicted pose (detached), see
            :func:`md4all.losses.temporal.temporal_consistency_loss`; 0: off (one more depth
            forward pass per batch when on).
        **shared: the arguments of every method (:class:`~md4all.methods.base.DepthMethod`:
            ``optimizer`` with one group for depth and one for pose, ``scheduler``,
            ``flip_probability`` of the whole batch's depth input, ``eval_*``, ``monitor``, ...).
    """

    def __init__(
        self,
        depth_net: DepthNet,
        pose_net: PoseNet,
        loss: SelfSupervisedLoss,
        pose_temporal_ordering: bool = False,
        temporal_consistency_weight: float = 0.0,
        **shared: Any,
    ) -> None:
        super().__init__(**shared)
        if temporal_consistency_weight < 0:
            raise ValueError(f"temporal_consistency_weight must be >= 0, got "
                             f"{temporal_consistency_weight}")
        self.save_hyperparameters(ignore=["depth_net", "pose_net", "loss", "optimizer", "scheduler"])
        self.depth_net = depth_net
        self.pose_net = pose_net
        self.loss = loss
        self.pose_temporal_ordering = pose_temporal_ordering
        self.temporal_consistency_weight = temporal_consistency_weight

    @override
    def predict_depth(self, batch: Mapping[str, Any]) -> Tensor:
        """1 / the depth net's scale-0 disparity ``[B,1,H,W]`` (test-time normaliser)."""
        with self.evaluation_normalizer():
            return self.depth_net.predict_depth(batch[keys.IMAGE][0], list(batch[keys.CONDITION]))

    def predict_poses(self, batch: Mapping[str, Any]) -> dict[int, Tensor]:
        """Key -> reference camera pose ``[B,4,4]`` for every context frame of the batch."""
        conditions = list(batch.get(keys.POSE_CONDITION, batch[keys.CONDITION]))
        return relative_poses(self.pose_net, batch[keys.IMAGE_POSE], conditions,
                              self.pose_temporal_ordering)

    @override
    def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """All loss terms of one batch; ``"loss"`` is the total that is optimised."""
        disps, poses = self.predict_disparities(batch), self.predict_poses(batch)
        terms = self.loss(images=batch[keys.IMAGE], disps=disps, poses=poses, K=batch[keys.K],
                          inv_K=batch[keys.INV_K], pose_gt=batch.get(keys.POSE_GT))
        if self.temporal_consistency_weight > 0:
            fid = 1 if 1 in poses else -1
            ref_disp = self.depth_net(batch[keys.IMAGE][fid], list(batch[keys.CONDITION]))[0]
            consistency = temporal_consistency_loss(1.0 / disps[0], 1.0 / ref_disp,
                                                    poses[fid].detach(), batch[keys.K],
                                                    batch[keys.INV_K])
            terms["temporal_consistency"] = consistency
            terms["loss"] = terms["loss"] + self.temporal_consistency_weight * consistency
        return terms

    @override
    def networks(self) -> dict[str, nn.Module]:
        """The networks a checkpoint holds, by attribute name."""
        return {"depth_net": self.depth_net, "pose_net": self.pose_net}
