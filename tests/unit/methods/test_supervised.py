"""Supervised (AdaBins) method: lr groups, OneCycle, flips, evaluation, rain-AD pairing, overfit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from torch.utils.data import default_collate

from md4all.config import conf_dir
from md4all.data import keys
from md4all.data.mixing import ConditionMixer, translated_path
from md4all.data.nuscenes import NuScenesDepth
from md4all.data.transforms import SampleTransform, to_tensor_image
from md4all.eval.metrics import DepthMetrics
from md4all.io import read_image
from md4all.losses.supervised import SupervisedLoss
from md4all.methods.build import build_module
from md4all.methods.supervised import (
    Supervised,
    adabins_depth,
    group_max_lr,
    one_cycle,
    parameter_groups,
)
from md4all.models.adabins import AdaBins
from md4all.models.depth_decoder import DepthDecoder
from md4all.models.depth_net import DepthNet
from md4all.models.efficientnet import EfficientNet
from md4all.models.normalization import InputNormalizer
from md4all.models.resnet import ResNetEncoder
from md4all.runs import set_train_depth_gt


def tiny_net() -> AdaBins:
    return AdaBins(EfficientNet(0.25, 0.25, head_channels=32), InputNormalizer(), n_bins=16,
                   decoder_features=64, decoder_out_channels=16, n_query_channels=16,
                   patch_size=4, embedding_dim=16, num_heads=2, num_layers=1,
                   dim_feedforward=32, regressor_hidden=32)


def _optimizer(groups):
    return torch.optim.AdamW(groups, weight_decay=0.1)


def _module(**kwargs) -> Supervised:
    return Supervised(tiny_net(), SupervisedLoss(), optimizer=_optimizer, **kwargs)


def _lrs(optimizer: torch.optim.Optimizer) -> list[float]:
    return [g["lr"] for g in optimizer.param_groups]


class TestSchedule:
    @pytest.mark.parametrize("scalar", [False, True])
    def test_one_cycle_encoder_lr(self, scalar):
        lr = 3.57e-4
        optimizer = _optimizer(parameter_groups(tiny_net(), lr, 0.1))
        scheduler = one_cycle(optimizer, group_max_lr(lr, 0.1, scalar), total_steps=100)
        start = _lrs(optimizer)
        for _ in range(29):  # pct_start 0.3: the peak at step 0.3 * 100 - 1
            optimizer.step()
            scheduler.step()
        peak = _lrs(optimizer)
        for _ in range(70):  # the last of the 100 steps
            optimizer.step()
            scheduler.step()
        end = _lrs(optimizer)
        if scalar:  # AdaBins' quirk (profile=official): both groups follow the same schedule
            assert start == pytest.approx([lr / 25] * 2) and peak == pytest.approx([lr] * 2)
        else:
            assert start == pytest.approx([lr / 250, lr / 25])
            assert peak == pytest.approx([lr / 10, lr])
            assert end == pytest.approx([lr / 10 / 2500, lr / 2500])
        assert optimizer.param_groups[1]["betas"][0] == pytest.approx(0.95)  # momentum cycled

    def test_the_synthetic_world_gives_supervised_no_self_supervised_keys(self):
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            sup = compose("train", overrides=["ablation=sup_all", "dataset=synthetic"])
            base = compose("train", overrides=["dataset=synthetic"])
        assert "step_size" not in sup.method.scheduler and "pose_temporal_ordering" not in sup.method
        assert sup.method.scheduler._target_.endswith("one_cycle")
        assert base.method.scheduler.step_size == 1000 and base.method.pose_temporal_ordering
        assert sup.model.encoder.width_multiplier == 0.25  # the tiny AdaBins of the world

    def test_official_profile_key(self, tmp_path):
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            default = compose("train", overrides=["method=supervised", "model=adabins",
                                                  "paths.root_dir=/x"])
            official = compose("train", overrides=["method=supervised", "model=adabins",
                                                   "profile=official"])
        assert default.method.scalar_max_lr is False and official.method.scalar_max_lr is True
        assert default.method.optimizer.weight_decay == 0.1 and default.method.lr == 3.57e-4
        assert default.method.gradient_clip_norm == 0.1
        assert default.data.train.load_depth is False  # the method, not the config, asks for GT
        assert set_train_depth_gt(default).data.train.load_depth is True
        baseline = compose_default()
        assert set_train_depth_gt(baseline).data.train.load_depth is False


def compose_default():
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose("train", overrides=["paths.root_dir=/x"])


class TestModule:
    def test_rejects_a_self_supervised_model(self):
        net = DepthNet(ResNetEncoder(18, stage_widths=[8, 8, 8, 8, 8], blocks_per_stage=[1] * 4),
                       DepthDecoder([8, 8, 8, 8, 8]), InputNormalizer())
        with pytest.raises(ValueError, match="model=adabins"):
            Supervised(net, SupervisedLoss(), optimizer=_optimizer)
        with pytest.raises(ValueError, match="pose_net"):
            Supervised(tiny_net(), SupervisedLoss(), optimizer=_optimizer,
                       pose_net=torch.nn.Linear(1, 1))

    def test_flip_batch_mirrors_input_and_gt_together(self):
        image = torch.rand(3, 3, 64, 128)
        gt = torch.rand(3, 1, 32, 48)
        flipped = _module(flip_probability=1.0).flip_batch(image, gt)
        assert torch.equal(flipped[0], image.flip(-1)) and torch.equal(flipped[1], gt.flip(-1))
        same = _module(flip_probability=0.0).flip_batch(image, gt)
        assert same[0] is image and same[1] is gt
        torch.manual_seed(0)
        mixed_image, mixed_gt = _module(flip_probability=0.5).flip_batch(image, gt)
        for i in range(3):
            mirrored = torch.equal(mixed_image[i], image[i].flip(-1))
            assert mirrored == torch.equal(mixed_gt[i], gt[i].flip(-1))

    def test_missing_gt_names_the_switch(self):
        batch = {keys.IMAGE_INPUT: torch.rand(1, 3, 64, 128), keys.INPUT_CONDITION: ["day-clear"]}
        with pytest.raises(KeyError, match="data.train.load_depth"):
            _module().training_losses(batch)

    def test_flip_averaged_prediction_is_mirror_symmetric(self):
        module = _module().eval()
        image = torch.rand(2, 3, 64, 128)
        batch = {keys.IMAGE: {0: image}, keys.CONDITION: ["day-clear"] * 2}
        mirrored = {keys.IMAGE: {0: image.flip(-1)}, keys.CONDITION: ["day-clear"] * 2}
        with torch.no_grad():
            depth = module.evaluation_depth(batch, "test")
            depth_of_mirror = module.evaluation_depth(mirrored, "test")
            single = module.predict_depth(batch)
        assert depth.shape == (2, 1, 64, 128)
        assert torch.allclose(depth, depth_of_mirror.flip(-1), atol=1e-5)
        assert not torch.allclose(depth, single)

    def test_pp_metrics_take_the_mean_of_the_two_depths(self):
        """Validation with ``val_flip_post_process``: the pp metrics see AdaBins' flip average,
        the raw ones the single prediction (val_flip_average=False)."""
        module = _module(val_flip_post_process=True).eval()
        image = torch.rand(2, 3, 64, 128, generator=torch.Generator().manual_seed(3))
        gt = torch.rand(2, 1, 64, 128, generator=torch.Generator().manual_seed(4)) * 30 + 1
        batch = {keys.IMAGE: {0: image}, keys.CONDITION: ["night-rain", "day-clear"],
                 keys.DEPTH_GT: gt}
        with torch.no_grad():
            module.validation_step(batch, 0)
            net, conditions = module.depth_net, batch[keys.CONDITION]
            mean = 0.5 * (adabins_depth(net, image, conditions, 0.1, 80.0)
                          + adabins_depth(net, image.flip(-1), conditions, 0.1, 80.0).flip(-1))
        expected = DepthMetrics(median_scaling=False)
        expected.update(mean, gt, conditions)
        pp, raw = module.val_metrics_pp.compute(), module.val_metrics.compute()
        assert pp["all/abs_rel"] == pytest.approx(expected.compute()["all/abs_rel"])
        assert pp["all/abs_rel"] != pytest.approx(raw["all/abs_rel"])

    def test_evaluation_clips_to_the_metric_range(self):
        module = _module(eval_min_depth=5.0, eval_max_depth=6.0).eval()
        batch = {keys.IMAGE: {0: torch.rand(1, 3, 64, 128)}, keys.CONDITION: ["day-rain"]}
        with torch.no_grad():
            depth = module.evaluation_depth(batch, "test")
        assert depth.min() >= 5.0 and depth.max() <= 6.0


def _dataset(root: Path, transform: SampleTransform, split: str = "train",
             conditions=("day-clear",)) -> NuScenesDepth:
    return NuScenesDepth(root, split=split, conditions=conditions, frame_ids=[0],
                         drop_static=False, load_depth=True, cache_dir=root.parent / "cache-sup",
                         transform=transform)


def test_rain_ad_input_carries_its_source_frames_lidar(tiny_world: Path):
    mixer = ConditionMixer(conditions=["rain"], x=1.0)
    mixed = _dataset(tiny_world, SampleTransform(64, 128, mixer=mixer))
    raw = _dataset(tiny_world, None)
    assert len(mixed) >= 2
    gts = []
    for i in range(len(mixed)):
        sample, item = mixed[i], raw[i]
        filename = item[keys.FILENAME][0]
        translated = to_tensor_image(read_image(translated_path(mixed.dataroot, "rain", filename)))
        assert bool(sample[keys.IS_TRANSLATED])
        assert sample[keys.INPUT_CONDITION] == "day-rain-translated"
        assert torch.equal(sample[keys.IMAGE_INPUT], translated)
        assert not torch.equal(sample[keys.IMAGE_INPUT], sample[keys.IMAGE][0])
        assert np.array_equal(sample[keys.DEPTH_GT].numpy(), item[keys.DEPTH_GT])  # source LiDAR
        gts.append(item[keys.DEPTH_GT])
    assert not np.array_equal(gts[0], gts[1])  # each frame its own scan
    night = ConditionMixer(conditions=["rain"], x=1.0)
    night_item = _dataset(tiny_world, SampleTransform(64, 128, mixer=night), split="val",
                          conditions=("night-clear",))[0]
    assert not bool(night_item[keys.IS_TRANSLATED])  # real night passes unchanged


def test_tiny_adabins_overfits_one_synthetic_batch(tiny_world: Path):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["method=supervised", "model=adabins",
                                          "dataset=synthetic", "model.bins.dropout=0.0"])
    torch.manual_seed(0)
    module = build_module(cfg.model, cfg.method, flip_probability=0.0)
    batch = default_collate([_dataset(tiny_world, SampleTransform(64, 128))[i] for i in range(2)])
    optimizer = torch.optim.AdamW(module.depth_net.parameters(), lr=2e-3)
    module.train()
    losses = []
    for _ in range(25):
        loss = module.training_losses(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(module.depth_net.parameters(), 1.0)
        optimizer.step()
        losses.append(loss.item())
    assert np.isfinite(losses).all()
    assert min(losses[-5:]) < 0.4 * losses[0], losses


def test_rows_encode_the_supervised_recipe():
    rows = {}
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        for row in ("sup_all", "sup_day", "sup_ad_dTr", "sup_ad_dnTr"):
            rows[row, "nuscenes"] = compose("train", overrides=[f"ablation={row}",
                                                                "dataset=nuscenes"])
        rows["sup_ad_dnTr", "synthetic"] = compose("train", overrides=["ablation=sup_ad_dnTr"])
    for (_, dataset), cfg in rows.items():
        assert cfg.method._target_ == "md4all.methods.supervised.Supervised"
        assert cfg.model.bins.patch_size == (4 if dataset == "synthetic" else 16)
        assert cfg.trainer.max_epochs == 25 and cfg.data.repeat == 1
        assert cfg.augmentation.noise is None and cfg.model.normalizer.mode == "dataset"
    nus = {row: rows[row, "nuscenes"] for row in ("sup_all", "sup_day", "sup_ad_dTr",
                                                   "sup_ad_dnTr")}
    assert list(nus["sup_all"].dataset.train_conditions) == [
        "day-clear", "day-rain", "night-clear", "night-rain"]
    assert list(nus["sup_day"].dataset.train_conditions) == ["day-clear"]
    assert list(nus["sup_ad_dTr"].dataset.train_conditions) == ["day-clear"]
    assert list(nus["sup_ad_dnTr"].dataset.train_conditions) == [
        "day-clear", "night-clear", "night-rain"]
    for row in ("sup_all", "sup_day"):
        assert list(nus[row].mixing.conditions) == []
    for row in ("sup_ad_dTr", "sup_ad_dnTr"):
        assert list(nus[row].mixing.conditions) == ["rain"] and nus[row].mixing.x is None
    assert nus["sup_all"].data.batch_size == 16
