"""DepthMethod (md4all.methods.base): every method's predict_depth on a net whose output is known,
flip post-processing and flip averaging, the constructor arguments the methods share."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pytest
import torch
from torch import Tensor, nn

from fixtures.known_methods import KnownDepth, content_depth, position_depth
from md4all.data import keys
from md4all.eval.metrics import flip_post_process
from md4all.losses.supervised import SupervisedLoss
from md4all.methods.base import DepthMethod, fuse_flipped, mirrored_batch
from md4all.methods.distillation import DayDistillation
from md4all.methods.self_supervised import SelfSupervised
from md4all.methods.supervised import Supervised
from md4all.models.adabins import AdaBins
from md4all.models.depth_net import DepthNet
from md4all.models.efficientnet import EfficientNet
from md4all.models.normalization import InputNormalizer

MIN, MAX = 0.1, 80.0
A15 = {"mode": "dataset", "dataset_stats": [0.5, 0.5]}  # (x - 0.5) / 0.5 at evaluation


class IdentityEncoder(nn.Identity):
    """Hands the normalised image to the decoder."""

    num_input_images = 1
    num_ch_enc = (3,)


class RedSigmoid(nn.Module):
    """A decoder whose scale-0 sigmoid output is the (normalised) red channel, clipped to [0, 1]."""

    num_ch_enc = (3,)

    def forward(self, x: Tensor) -> list[Tensor]:
        return [x[:, :1].clamp(0.0, 1.0)]


def red_depth_net() -> DepthNet:
    """A DepthNet (identity encoder, identity normaliser) whose sigmoid output is the red channel."""
    return DepthNet(IdentityEncoder(), RedSigmoid(),
                    InputNormalizer("dataset", dataset_stats=(0.0, 1.0)), MIN, MAX)


def monodepth_depth(sigmoid: Tensor) -> Tensor:
    """Monodepth2's rule: depth = 1 / (1/max + (1/min - 1/max) * sigmoid), metres."""
    return 1.0 / (1.0 / MAX + (1.0 / MIN - 1.0 / MAX) * sigmoid)


def red_ramp_batch(batch: int = 2, height: int = 64, width: int = 64) -> dict[str, Any]:
    """Clean key frames whose red channel rises 0 -> 1 from the left column to the right."""
    image = torch.zeros(batch, 3, height, width, dtype=torch.float64)
    image[:, 0] = torch.linspace(0.0, 1.0, width, dtype=torch.float64)
    return {keys.IMAGE: {0: image}, keys.CONDITION: ["day-clear", "night-rain"][:batch]}


def self_supervised(**shared: Any) -> SelfSupervised:
    return SelfSupervised(red_depth_net(), nn.Identity(), nn.Identity(),
                          optimizer=torch.optim.Adam, **shared)


def distillation(**shared: Any) -> DayDistillation:
    return DayDistillation(red_depth_net(), teacher=None, loss=nn.Identity(),
                           optimizer=torch.optim.Adam, **shared)


class TestPredictDepth:
    @pytest.mark.parametrize("make", [self_supervised, distillation])
    def test_disparity_methods_give_monodepth_depth_of_scale_0(self, make):
        module = make().double().eval()
        batch = red_ramp_batch()
        depth = module.predict_depth(batch)
        red = batch[keys.IMAGE][0][:, :1]
        assert depth.shape == (2, 1, 64, 64)
        torch.testing.assert_close(depth, monodepth_depth(red))
        torch.testing.assert_close(depth[..., 0], torch.full((2, 1, 64), MAX, dtype=torch.float64))
        torch.testing.assert_close(depth[..., -1], torch.full((2, 1, 64), MIN, dtype=torch.float64))

    @pytest.mark.parametrize("make", [self_supervised, distillation])
    def test_the_test_time_normaliser_is_used_and_restored(self, make):
        module = make(eval_normalization=A15).double().eval()
        own = module.depth_net.normalizer
        batch = red_ramp_batch()
        depth = module.predict_depth(batch)
        red = batch[keys.IMAGE][0][:, :1]
        torch.testing.assert_close(depth, monodepth_depth(((red - 0.5) / 0.5).clamp(0, 1)))
        assert module.depth_net.normalizer is own

    def test_adabins_depth_is_clipped_and_upsampled_with_corners_aligned(self):
        module = supervised(eval_min_depth=0.5, eval_max_depth=50.0)
        columns = torch.arange(64, dtype=torch.float32)
        half = (1.0 + 0.5 * columns).expand(2, 1, 32, 64).clone()  # 1 .. 32.5 m
        module.depth_net.forward_normalized = lambda x: (None, half)
        batch = {keys.IMAGE: {0: torch.rand(2, 3, 64, 128)}, keys.CONDITION: ["day-clear"] * 2}
        depth = module.predict_depth(batch)
        assert depth.shape == (2, 1, 64, 128)
        full = 1.0 + 0.5 * torch.arange(128, dtype=torch.float32) * 63 / 127  # linear stays linear
        torch.testing.assert_close(depth[0, 0, 10], full)
        half[0, 0] = 500.0
        half[1, 0] = float("nan")
        clipped = module.predict_depth(batch)
        assert torch.all(clipped[0] == 50.0) and torch.all(clipped[1] == 0.5)

    def test_supervised_flip_averages_in_test_only(self):
        """AdaBins' test-time flip: the mean of the depth and the mirrored depth (A.8)."""
        module = supervised(eval_min_depth=0.5, eval_max_depth=50.0)
        columns = torch.arange(64, dtype=torch.float32)
        module.depth_net.forward_normalized = lambda x: (
            None, (1.0 + 0.5 * columns).expand(x.shape[0], 1, 32, 64))
        batch = {keys.IMAGE: {0: torch.rand(1, 3, 64, 128)}, keys.CONDITION: ["day-rain"]}
        single = module.predict_depth(batch)
        torch.testing.assert_close(module.evaluation_depth(batch, "val"), single)
        averaged = module.evaluation_depth(batch, "test")  # the ramp's mean: 1 + 0.5 * 63 / 2
        torch.testing.assert_close(averaged, torch.full_like(single, 1.0 + 0.25 * 63))
        with pytest.raises(ValueError, match="stage must be one of"):
            module.evaluation_depth(batch, "train")


def supervised(**shared: Any) -> Supervised:
    net = AdaBins(EfficientNet(0.25, 0.25, head_channels=32), InputNormalizer(), n_bins=16,
                  decoder_features=64, decoder_out_channels=16, n_query_channels=16,
                  patch_size=4, embedding_dim=16, num_heads=2, num_layers=1,
                  dim_feedforward=32, regressor_hidden=32)
    return Supervised(net, SupervisedLoss(), optimizer=torch.optim.AdamW, **shared).eval()


class TestFlipPostProcessing:
    def test_known_columns_of_the_ramp(self):
        width = 41
        image = torch.rand(2, 3, 3, width, generator=torch.Generator().manual_seed(0))
        batch = {keys.IMAGE: {0: image}, keys.CONDITION: ["day-clear"] * 2}
        method = KnownDepth(position_depth)
        depth_pp = method.flip_post_processed_depth(batch)
        disp = 1.0 + torch.arange(width, dtype=torch.float32)
        mirrored = disp.flip(0)  # the mirrored image's prediction, mirrored back
        fused = 1.0 / depth_pp[0, 0, 0]
        # W = 41: columns 0-2 take the mirrored prediction, 38-40 the original, 4-36 the mean.
        torch.testing.assert_close(fused[:3], mirrored[:3])
        torch.testing.assert_close(fused[38:], disp[38:])
        torch.testing.assert_close(fused[4:37], 0.5 * (disp[4:37] + mirrored[4:37]))
        torch.testing.assert_close(fused[3], 0.5 * mirrored[3] + 0.25 * (disp[3] + mirrored[3]))
        depth = position_depth(image)
        expected = flip_post_process(1.0 / depth, torch.flip(1.0 / depth, dims=[-1]))
        torch.testing.assert_close(1.0 / depth_pp, expected)

    def test_mean_fusion_has_no_ramp_at_the_borders(self):
        image = torch.rand(1, 3, 2, 41, generator=torch.Generator().manual_seed(0))
        batch = {keys.IMAGE: {0: image}, keys.CONDITION: ["day-rain"]}
        depth_row = 1.0 / (1.0 + torch.arange(41, dtype=torch.float32))
        mean = KnownDepth(position_depth, pp_fusion="mean").flip_post_processed_depth(batch)
        torch.testing.assert_close(mean[0, 0, 1], 0.5 * (depth_row + depth_row.flip(0)))
        ramp = KnownDepth(position_depth).flip_post_processed_depth(batch, fusion="ramp")
        torch.testing.assert_close(1.0 / ramp[0, 0, 1, :3], 1.0 / depth_row.flip(0)[:3])
        with pytest.raises(ValueError, match="flip fusion must be one of"):
            fuse_flipped(mean, mean, "median")

    def test_equivariant_model_is_unchanged(self):
        image = torch.rand(1, 3, 4, 9, generator=torch.Generator().manual_seed(1))
        batch = {keys.IMAGE: {0: image}, keys.CONDITION: ["night-clear"]}
        method = KnownDepth(content_depth)
        torch.testing.assert_close(method.flip_post_processed_depth(batch),
                                   method.predict_depth(batch))

    def test_mirrored_batch_flips_only_the_key_frame(self):
        frames = {0: torch.rand(1, 3, 2, 5), -1: torch.rand(1, 3, 2, 5)}
        batch = {keys.IMAGE: frames, keys.CONDITION: ["day-clear"], keys.DEPTH_GT: torch.rand(1)}
        out = mirrored_batch(batch)
        assert torch.equal(out[keys.IMAGE][0], frames[0].flip(-1))
        assert out[keys.IMAGE][-1] is frames[-1] and out[keys.DEPTH_GT] is batch[keys.DEPTH_GT]
        assert batch[keys.IMAGE][0] is frames[0]  # the input batch is left alone

    def test_validation_pp_metrics_score_the_fused_depth(self):
        method = KnownDepth(position_depth, val_flip_post_process=True, eval_max_depth=2.0)
        image = torch.rand(2, 3, 4, 9, generator=torch.Generator().manual_seed(2))
        gt = torch.full((2, 1, 4, 9), 0.5)
        batch = {keys.IMAGE: {0: image}, keys.CONDITION: ["night-clear", "day-clear"],
                 keys.DEPTH_GT: gt}
        logged: dict[str, float] = {}
        method.log_dict = lambda values, **_: logged.update(values)  # type: ignore[method-assign]
        method.validation_step(batch, 0)
        method.on_validation_epoch_end()
        depth = position_depth(image)
        depth_pp = 1.0 / flip_post_process(1.0 / depth, 1.0 / depth.flip(-1))
        expected = ((depth_pp - 0.5).abs() / 0.5).mean()  # every GT pixel is valid
        assert logged["val/all/abs_rel_pp"] == pytest.approx(float(expected), rel=1e-6)
        assert logged["val/all/abs_rel"] == pytest.approx(
            float(((depth - 0.5).abs() / 0.5).mean()), rel=1e-6)


class TestSharedArguments:
    def test_every_method_takes_them_once_in_the_base_class(self):
        for module in (self_supervised(eval_max_depth=60.0, flip_probability=0.25),
                       distillation(eval_max_depth=60.0, flip_probability=0.25),
                       supervised(eval_max_depth=60.0, flip_probability=0.25)):
            assert module.eval_max_depth == 60.0 and module.flip_probability == 0.25
            assert module.val_metrics.max_depth == 60.0
            assert module.hparams["eval_max_depth"] == 60.0  # recorded, the modules are not
            assert "optimizer" not in module.hparams and "depth_net" not in module.hparams

    def test_each_method_keeps_its_own_defaults(self):
        assert self_supervised().monitor == "val/day-clear/abs_rel"
        assert self_supervised().val_metrics_pp is None
        dd = distillation()
        assert dd.monitor == "val/night/abs_rel_pp" and dd.val_metrics_pp is not None
        sup = supervised()
        assert sup.monitor == "val/all/abs_rel" and sup.scheduler_interval == "step"
        assert supervised(scheduler_interval="epoch").scheduler_interval == "epoch"

    def test_bad_arguments_are_named(self):
        with pytest.raises(TypeError, match="sample_images_per_condition"):
            self_supervised(sample_images_per_condition=2)
        with pytest.raises(ValueError, match="scheduler_interval must be"):
            distillation(scheduler_interval="batch")
        with pytest.raises(TypeError, match="optimizer"):
            SelfSupervised(red_depth_net(), nn.Identity(), nn.Identity())

    def test_a_method_must_say_what_depth_it_predicts(self):
        class NoDepth(DepthMethod):
            def training_losses(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
                return {}

            def networks(self) -> dict[str, nn.Module]:
                return {}

        with pytest.raises(TypeError, match="predict_depth"):
            NoDepth(optimizer=torch.optim.SGD)
