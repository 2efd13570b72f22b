"""SampleTransform: resizing with intrinsics, colour jitter semantics, the batch contract."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from md4all.data import keys
from md4all.data.transforms import (
    ColorJitter,
    JitterFactors,
    SampleTransform,
    apply_color_jitter,
    resize_image,
)


def _raw_item(h: int = 90, w: int = 160) -> dict:
    rng = np.random.default_rng(0)
    K = np.eye(4)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = 100.0, 110.0, 80.0, 45.0
    return {
        keys.IMAGE: {fid: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for fid in (0, -1, 1)},
        keys.K: K,
        keys.POSE_GT: {-1: np.eye(4), 1: np.eye(4)},
        keys.DEPTH_GT: np.zeros((1, h, w), np.float32),
        keys.CONDITION: "night-rain",
        keys.SAMPLE_ID: "tok",
    }


class TestIntrinsics:
    def test_transform_scales_K_to_network_size(self) -> None:
        sample = SampleTransform(64, 128)(_raw_item())
        assert torch.allclose(sample[keys.K][0, 0], torch.tensor(100.0 * 128 / 160))
        assert torch.allclose(sample[keys.K][1, 2], torch.tensor(45.0 * 64 / 90))
        assert torch.allclose(sample[keys.K] @ sample[keys.INV_K], torch.eye(4), atol=1e-5)


class TestResize:
    def test_identity_when_already_sized(self) -> None:
        img = _raw_item()[keys.IMAGE][0]
        assert resize_image(img, 90, 160) is img

    def test_area_resize_of_constant_blocks(self) -> None:
        img = np.zeros((4, 4, 3), np.uint8)
        img[:2, :2] = 200
        out = resize_image(img, 2, 2)
        assert out[0, 0, 0] == 200 and out[1, 1, 0] == 0


class TestColorJitter:
    def test_identity_factors_change_nothing(self) -> None:
        img = torch.rand(3, 8, 8)
        assert torch.allclose(apply_color_jitter(img, JitterFactors()), img, atol=1e-6)

    def test_brightness_is_multiplicative_and_clamped(self) -> None:
        img = torch.full((3, 2, 2), 0.6)
        out = apply_color_jitter(img, JitterFactors(brightness=2.0))
        assert torch.all(out == 1.0)
        out = apply_color_jitter(img, JitterFactors(brightness=0.5))
        assert torch.allclose(out, torch.full_like(img, 0.3))

    def test_zero_saturation_gives_gray(self) -> None:
        img = torch.rand(3, 5, 5)
        out = apply_color_jitter(img, JitterFactors(saturation=0.0))
        gray = 0.299 * img[0] + 0.587 * img[1] + 0.114 * img[2]
        for c in range(3):
            assert torch.allclose(out[c], gray, atol=1e-6)

    def test_full_turn_hue_is_identity(self) -> None:
        img = torch.rand(3, 5, 5)
        out = apply_color_jitter(img, JitterFactors(hue=0.5))
        back = apply_color_jitter(out, JitterFactors(hue=-0.5))
        assert torch.allclose(back, img, atol=1e-4)
        assert not torch.allclose(out, img, atol=1e-2)

    def test_draws_within_ranges(self) -> None:
        jitter = ColorJitter(brightness=(0.9, 1.1), hue=(-0.01, 0.01))
        g = torch.Generator().manual_seed(0)
        for _ in range(20):
            f = jitter.draw(g)
            assert 0.9 <= f.brightness <= 1.1 and -0.01 <= f.hue <= 0.01

    def test_bad_range_names_the_key(self) -> None:
        with pytest.raises(ValueError, match="color_jitter.contrast"):
            ColorJitter(contrast=(1.2, 0.8))


class TestSampleTransform:
    def test_contract(self) -> None:
        sample = SampleTransform(64, 128, ColorJitter())(_raw_item())
        assert set(sample[keys.IMAGE]) == {0, -1, 1}
        assert sample[keys.IMAGE][0].shape == (3, 64, 128)
        assert sample[keys.IMAGE_INPUT].shape == (3, 64, 128)
        assert sample[keys.IMAGE][0].dtype == torch.float32
        assert 0.0 <= sample[keys.IMAGE][0].min() and sample[keys.IMAGE][0].max() <= 1.0
        assert sample[keys.CONDITION] == sample[keys.INPUT_CONDITION] == "night-rain"
        assert sample[keys.DEPTH_GT].shape == (1, 90, 160)  # GT stays at its resolution
        assert set(sample[keys.POSE_GT]) == {-1, 1}
        assert not sample[keys.IS_TRANSLATED]

    def test_clean_frames_unaugmented_inputs_share_one_jitter(self) -> None:
        torch.manual_seed(3)
        item = _raw_item()
        clean = SampleTransform(64, 128)(item)
        aug = SampleTransform(64, 128, ColorJitter(brightness=(0.5, 0.5), contrast=(1, 1),
                                                    saturation=(1, 1), hue=(0, 0)))(item)
        assert torch.equal(aug[keys.IMAGE][0], clean[keys.IMAGE][0])
        for fid in (0, -1, 1):
            expected = (clean[keys.IMAGE][fid] * 0.5).clamp(0, 1)
            assert torch.allclose(aug[keys.IMAGE_POSE][fid], expected, atol=1e-6)
        assert torch.equal(aug[keys.IMAGE_INPUT], aug[keys.IMAGE_POSE][0])
