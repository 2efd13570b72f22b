"""InputNormalizer: every mode against hand-computed values (spec §5.6)."""

from __future__ import annotations

import pytest
import torch

from md4all.models.normalization import InputNormalizer

f64 = torch.float64


def _images(batch: int = 3) -> torch.Tensor:
    return torch.rand(batch, 3, 4, 5, generator=torch.Generator().manual_seed(0), dtype=f64)


class TestModes:
    def test_dataset(self):
        x = _images()
        out = InputNormalizer("dataset")(x, ["night"] * 3)
        torch.testing.assert_close(out, (x - 0.45) / 0.225)

    def test_dataset_known_value(self):
        x = torch.full((1, 3, 2, 2), 0.9)
        out = InputNormalizer("dataset")(x, ["x"])
        torch.testing.assert_close(out, torch.full_like(x, 2.0))

    def test_daytime_per_sample(self):
        x = _images(4)
        conds = ["day-clear", "night-translated", "dusk", "day-rain-translated"]
        out = InputNormalizer("daytime")(x, conds)
        torch.testing.assert_close(out[0], (x[0] - 0.4130) / 0.2093)
        torch.testing.assert_close(out[1], (x[1] - 0.1652) / 0.1728)
        torch.testing.assert_close(out[2], x[2])  # unknown condition: left as is (authors' code)
        torch.testing.assert_close(out[3], (x[3] - 0.4130) / 0.2093)

    def test_daytime_custom_per_channel_stats(self):
        norm = InputNormalizer(
            "daytime", day_stats=((0.1, 0.2, 0.3), (0.5, 0.25, 1.0)), night_stats=(0.2, 0.5)
        )
        x = torch.ones(2, 3, 1, 1)
        out = norm(x, ["day", "night-rain"])
        torch.testing.assert_close(out[0].flatten(), torch.tensor([1.8, 3.2, 0.7]))
        torch.testing.assert_close(out[1].flatten(), torch.full((3,), 1.6))

    def test_image_mode_per_sample(self):
        x = _images()
        x[1] = x[1] * 5 + 2  # another sample's scale must not matter
        out = InputNormalizer("image")(x, [""] * 3)
        for b in range(3):
            values = x[b].flatten().tolist()
            mean = sum(values) / len(values)
            std = (sum((v - mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5
            torch.testing.assert_close(out[b], (x[b] - mean) / std)

    def test_batch_mode_one_scalar(self):
        x = torch.tensor([0.0, 1.0, 2.0, 3.0], dtype=f64).view(1, 1, 2, 2).expand(2, 3, 2, 2)
        x = x + torch.tensor([0.0, 4.0], dtype=f64).view(2, 1, 1, 1)
        out = InputNormalizer("batch")(x, ["", ""])
        values = x.flatten().tolist()
        mean = sum(values) / 24
        std = (sum((v - mean) ** 2 for v in values) / 23) ** 0.5
        torch.testing.assert_close(out, (x - mean) / std)
        assert not torch.allclose(out, InputNormalizer("image")(x, ["", ""]))

    def test_constant_image_is_finite(self):
        out = InputNormalizer("image")(torch.full((1, 3, 2, 2), 0.5), [""])
        assert torch.all(out == 0)

    def test_none(self):
        x = _images()
        assert torch.equal(InputNormalizer("none")(x, []), x)

    def test_no_state_dict_entries(self):
        assert InputNormalizer("daytime").state_dict() == {}


class TestErrors:
    def test_unknown_mode(self):
        with pytest.raises(ValueError, match="'Dataset'"):
            InputNormalizer("Dataset")

    @pytest.mark.parametrize("stats", [(0.4,), ((0.1, 0.2), (0.3, 0.4)), (0.4, 0.0)])
    def test_bad_stats(self, stats):
        with pytest.raises(ValueError, match="day_stats"):
            InputNormalizer("daytime", day_stats=stats)

    def test_condition_count(self):
        with pytest.raises(ValueError, match="2 conditions for a batch of 3"):
            InputNormalizer("daytime")(_images(), ["day", "night"])

    def test_shape(self):
        with pytest.raises(ValueError, match=r"\[1, 1, 4, 4\]"):
            InputNormalizer()(torch.zeros(1, 1, 4, 4), ["day"])
