"""Condition mixing: proportions, the easy-frame guarantees, missing translations; augmentations."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from fixtures.nuscenes import make_tiny_nuscenes
from md4all.data import keys
from md4all.data.augment import HeavyNoise, RandomErasing
from md4all.data.mixing import ConditionMixer, translated_label
from md4all.data.nuscenes import NuScenesDepth
from md4all.data.transforms import SampleTransform
from md4all.io import ImageReadError, write_image_atomic

H, W = 64, 128


class TestProportions:
    @pytest.mark.parametrize("conditions", [["night"], ["night", "rain"]])
    def test_default_x_splits_equally(self, conditions: list[str]) -> None:
        mixer = ConditionMixer(conditions)
        assert mixer.x == pytest.approx(len(conditions) / (len(conditions) + 1))
        g = torch.Generator().manual_seed(0)
        n = 30000
        counts = Counter(mixer.choose(g) for _ in range(n))
        share = 1 / (len(conditions) + 1)
        for outcome in [None, *conditions]:
            assert counts[outcome] / n == pytest.approx(share, abs=0.015)

    def test_explicit_x(self) -> None:
        g = torch.Generator().manual_seed(1)
        mixer = ConditionMixer(["night", "rain"], x=0.2)
        counts = Counter(mixer.choose(g) for _ in range(30000))
        assert counts[None] / 30000 == pytest.approx(0.8, abs=0.015)
        assert counts["night"] / 30000 == pytest.approx(0.1, abs=0.01)

    def test_official_sequential_order(self) -> None:
        g = torch.Generator().manual_seed(2)
        mixer = ConditionMixer(sequential={"rain": 0.5, "night": 0.33})
        counts = Counter(mixer.choose(g) for _ in range(30000))
        assert counts["night"] / 30000 == pytest.approx(0.33, abs=0.015)
        assert counts["rain"] / 30000 == pytest.approx(0.335, abs=0.015)

    def test_official_order_switch(self) -> None:
        official = ConditionMixer(["night", "rain"], official_order=True)
        assert official.sequential == {"rain": 0.5, "night": 0.33}
        assert ConditionMixer(["night"], official_order=True).sequential is None

    def test_bad_settings(self) -> None:
        with pytest.raises(ValueError, match="mixing.x"):
            ConditionMixer(["night"], x=1.5)
        with pytest.raises(ValueError, match="mixing.conditions"):
            ConditionMixer([], x=0.5)
        with pytest.raises(ValueError, match="mixing.on_missing"):
            ConditionMixer(["night"], on_missing="ignore")

    def test_labels(self) -> None:
        assert translated_label("night") == "night-translated"
        assert translated_label("rain") == "day-rain-translated"


@pytest.fixture()
def dataset(tmp_path: Path) -> NuScenesDepth:
    info = make_tiny_nuscenes(tmp_path / "nus", image_size=(W, H))
    ds = NuScenesDepth(info["dataroot"], version="mini", split="train", conditions=["day-clear"],
                       cache_dir=tmp_path / "cache")
    rng = np.random.default_rng(0)
    for i in range(len(ds)):
        for name in ds[i][keys.FILENAME].values():  # key frames and their context sweeps
            for condition, level in (("night", 10), ("rain", 120)):
                noise = rng.integers(0, 5, (H, W, 3), dtype=np.uint8)
                img = np.full((H, W, 3), level, np.uint8) + noise
                write_image_atomic(info["dataroot"] / "translated" / condition / name, img)
    return ds


class TestMixedSamples:
    def test_x_zero_is_exactly_the_baseline(self, dataset: NuScenesDepth) -> None:
        item = dataset[0]
        torch.manual_seed(5)
        base = SampleTransform(H, W)(item)
        torch.manual_seed(5)
        mixed = SampleTransform(H, W, mixer=ConditionMixer(["night"], x=0.0))(item)
        for key in (keys.IMAGE_INPUT, keys.K):
            assert torch.equal(base[key], mixed[key])
        assert mixed[keys.INPUT_CONDITION] == base[keys.CONDITION]

    def test_translated_input_only_replaces_the_depth_input(self, dataset: NuScenesDepth) -> None:
        item = dataset[0]
        easy = SampleTransform(H, W)(item)
        mixed = SampleTransform(H, W, mixer=ConditionMixer(["night"], x=1.0))(item)
        assert mixed[keys.IS_TRANSLATED] and mixed[keys.INPUT_CONDITION] == "night-translated"
        assert mixed[keys.IMAGE_INPUT].mean() < 0.1  # the dark translated frame
        for fid in (0, -1, 1):
            assert torch.equal(mixed[keys.IMAGE][fid], easy[keys.IMAGE][fid])
            assert torch.equal(mixed[keys.IMAGE_POSE][fid], easy[keys.IMAGE_POSE][fid])

    @pytest.mark.parametrize(("pose", "targets"), [(True, True), (False, True), (True, False)])
    def test_ablation_switches_translate_context_frames(self, dataset: NuScenesDepth, pose: bool,
                                                        targets: bool) -> None:
        item = dataset[0]
        mixer = ConditionMixer(["night"], x=1.0, translate_pose=pose, translate_targets=targets)
        sample = SampleTransform(H, W, mixer=mixer)(item)
        for fid in (0, -1, 1):
            assert (sample[keys.IMAGE_POSE][fid].mean() < 0.1) == pose
            assert (sample[keys.IMAGE][fid].mean() < 0.1) == targets
        assert sample[keys.POSE_CONDITION] == ("night-translated" if pose else "day-clear")

    def test_missing_translation_is_an_error_naming_it(self, dataset: NuScenesDepth) -> None:
        item = dataset[0]
        path = Path(item[keys.DATAROOT]) / "translated" / "night" / item[keys.FILENAME][0]
        path.unlink()
        with pytest.raises(ImageReadError, match=re.escape(str(path))):
            SampleTransform(H, W, mixer=ConditionMixer(["night"], x=1.0))(item)
        mixer = ConditionMixer(["night"], x=1.0, on_missing="skip")
        sample = SampleTransform(H, W, mixer=mixer)(item)
        assert not sample[keys.IS_TRANSLATED] and mixer.missing == 1

    def test_wrong_translation_size_is_an_error(self, dataset: NuScenesDepth) -> None:
        item = dataset[0]
        path = Path(item[keys.DATAROOT]) / "translated" / "night" / item[keys.FILENAME][0]
        write_image_atomic(path, np.zeros((32, 64, 3), np.uint8))
        with pytest.raises(ValueError, match="expected the network size"):
            SampleTransform(H, W, mixer=ConditionMixer(["night"], x=1.0))(item)

    def test_only_easy_frames_are_swapped(self, dataset: NuScenesDepth) -> None:
        item = dict(dataset[0], **{keys.CONDITION: "night-clear"})
        sample = SampleTransform(H, W, mixer=ConditionMixer(["night"], x=1.0))(item)
        assert not sample[keys.IS_TRANSLATED] and sample[keys.INPUT_CONDITION] == "night-clear"

    def test_noise_shared_by_depth_and_pose_input_of_a_frame(self, dataset: NuScenesDepth) -> None:
        item = dataset[0]
        torch.manual_seed(0)
        sample = SampleTransform(H, W, noise=HeavyNoise(probability=1.0))(item)
        clean = sample[keys.IMAGE]
        assert torch.equal(sample[keys.IMAGE_INPUT], sample[keys.IMAGE_POSE][0])
        assert not torch.equal(sample[keys.IMAGE_POSE][1], clean[1])
        diff0 = sample[keys.IMAGE_POSE][0] - clean[0]
        diff1 = sample[keys.IMAGE_POSE][1] - clean[1]
        assert not torch.allclose(diff0, diff1)  # independent patterns per frame


class TestAugmentations:
    def test_gaussian_noise_moments(self) -> None:
        p = HeavyNoise().pattern((3, 200, 200), torch.Generator().manual_seed(0))
        assert p.mean().item() == pytest.approx(0.005, abs=1e-3)
        assert p.std().item() == pytest.approx(0.045, abs=1e-3)

    def test_uniform_noise_range(self) -> None:
        p = HeavyNoise(distribution="uniform").pattern((3, 100, 100), torch.Generator().manual_seed(0))
        assert p.min() >= 0.005 and p.max() <= 0.05 and p.mean() == pytest.approx(0.0275, abs=1e-3)

    def test_noise_clamps_and_quantizes(self) -> None:
        noise = HeavyNoise(quantize=True)
        out = noise.apply(torch.full((3, 2, 2), 0.999), torch.full((3, 2, 2), 0.2))
        assert torch.all(out == 1.0)
        out = noise.apply(torch.full((1,), 0.5), torch.full((1,), 0.001))
        assert out.item() == pytest.approx(128 / 255)

    def test_erasing_patch_size_and_probability(self) -> None:
        g = torch.Generator().manual_seed(0)
        erase = RandomErasing(probability=1.0)
        for _ in range(50):
            out = erase(torch.ones(3, 64, 128), g)
            share = (out[0] == 0).float().mean().item()
            assert 0.04 <= share <= 0.11
        never = RandomErasing(probability=0.0)
        img = torch.ones(3, 8, 8)
        assert never(img) is img
