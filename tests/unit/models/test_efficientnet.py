"""EfficientNet: tf_efficientnet_b5_ap key layout and counts, TF padding, taps, weight loading."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from md4all.models.efficientnet import (
    EfficientNet,
    parameter_count,
    round_channels,
    round_repeats,
    tf_same_pad,
)

# tf_efficientnet_b5_ap as spec A.2 tabulates it: kind, repeats, kernel, stride, out channels.
B5_STAGES = [("ds", 3, 3, 1, 24), ("ir", 5, 3, 2, 40), ("ir", 5, 5, 2, 64), ("ir", 7, 3, 2, 128),
             ("ir", 7, 5, 1, 176), ("ir", 9, 5, 2, 304), ("ir", 3, 3, 1, 512)]


def _bn(prefix: str, ch: int) -> dict[str, tuple[int, ...]]:
    out = {f"{prefix}.{n}": (ch,) for n in ("weight", "bias", "running_mean", "running_var")}
    return out | {f"{prefix}.num_batches_tracked": ()}


def b5_public_layout() -> dict[str, tuple[int, ...]]:
    """Key -> shape of ``tf_efficientnet_b5_ap-9e82fae8.pth`` from its documented layout (A.2.1)."""
    keys = {"conv_stem.weight": (48, 3, 3, 3)} | _bn("bn1", 48)
    in_ch = 48
    for s, (kind, repeats, k, _, out) in enumerate(B5_STAGES):
        for b in range(repeats):
            p = f"blocks.{s}.{b}"
            se = in_ch // 4
            if kind == "ds":
                keys[f"{p}.conv_dw.weight"] = (in_ch, 1, k, k)
                keys |= _bn(f"{p}.bn1", in_ch)
                keys |= {f"{p}.se.conv_reduce.weight": (se, in_ch, 1, 1),
                         f"{p}.se.conv_reduce.bias": (se,),
                         f"{p}.se.conv_expand.weight": (in_ch, se, 1, 1),
                         f"{p}.se.conv_expand.bias": (in_ch,)}
                keys[f"{p}.conv_pw.weight"] = (out, in_ch, 1, 1)
                keys |= _bn(f"{p}.bn2", out)
            else:
                mid = in_ch * 6
                keys[f"{p}.conv_pw.weight"] = (mid, in_ch, 1, 1)
                keys |= _bn(f"{p}.bn1", mid)
                keys[f"{p}.conv_dw.weight"] = (mid, 1, k, k)
                keys |= _bn(f"{p}.bn2", mid)
                keys |= {f"{p}.se.conv_reduce.weight": (se, mid, 1, 1),
                         f"{p}.se.conv_reduce.bias": (se,),
                         f"{p}.se.conv_expand.weight": (mid, se, 1, 1),
                         f"{p}.se.conv_expand.bias": (mid,)}
                keys[f"{p}.conv_pwl.weight"] = (out, mid, 1, 1)
                keys |= _bn(f"{p}.bn3", out)
            in_ch = out
    keys["conv_head.weight"] = (2048, 512, 1, 1)
    keys |= _bn("bn2", 2048)
    return keys | {"classifier.weight": (1000, 2048), "classifier.bias": (1000,)}


@pytest.fixture(scope="module")
def b5() -> EfficientNet:
    return EfficientNet(keep_classifier=True)


def _shapes(module: torch.nn.Module) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


class TestLayout:
    def test_b5_keys_and_shapes_equal_the_public_file(self, b5):
        expected = b5_public_layout()
        assert _shapes(b5) == expected
        assert list(b5.state_dict()) == list(expected)  # same order too
        assert len(expected) == 854

    def test_b5_parameter_counts(self, b5):
        assert parameter_count(b5) == 30_389_784  # with the classifier (spec A.2.1)
        assert parameter_count(EfficientNet()) == 28_340_784  # AdaBins' encoder (spec A.1)
        assert len(EfficientNet().state_dict()) == 852

    def test_scaling_rules(self):
        assert [round_channels(c, 1.6) for c in (32, 16, 24, 40, 80, 112, 192, 320, 1280)] == [
            48, 24, 40, 64, 128, 176, 304, 512, 2048]
        assert [round_repeats(r, 2.2) for r in (1, 2, 2, 3, 3, 4, 1)] == [3, 5, 5, 7, 7, 9, 3]
        assert round_channels(40, 0.25) == 16  # 8 would be more than 10 % below 10

    def test_tiny_variant_is_configurable(self):
        tiny = EfficientNet(width_multiplier=0.25, depth_multiplier=0.25, head_channels=64)
        assert [s.repeats for s in tiny.stages] == [1] * 7
        assert tiny.feature_channels == [8, 8, 16, 32, 64]
        assert parameter_count(tiny) < 200_000


class TestForward:
    def test_taps_channels_and_strides(self):
        tiny = EfficientNet(width_multiplier=0.5, depth_multiplier=0.5).eval()
        with torch.no_grad():
            taps = tiny(torch.rand(2, 3, 96, 160))
        assert [t.shape[1] for t in taps] == tiny.feature_channels
        sizes = [tuple(t.shape[-2:]) for t in taps]
        assert sizes == [(48, 80), (24, 40), (12, 20), (6, 10), (3, 5)]

    def test_b5_taps(self, b5):
        with torch.no_grad():
            taps = b5.eval()(torch.rand(1, 3, 64, 96))
        assert [t.shape[1] for t in taps] == [24, 40, 64, 176, 2048]
        assert taps[-1].shape[-2:] == (2, 3)

    def test_head_tap_is_the_raw_conv_output(self):
        net = EfficientNet(width_multiplier=0.25, depth_multiplier=0.25).eval()
        x = torch.rand(1, 3, 64, 64)
        with torch.no_grad():
            before = net(x)[-1]
            net.bn2.weight.zero_()  # bn2 / act2 never reach the taps
            assert torch.equal(net(x)[-1], before)

    def test_rejects_non_rgb(self):
        with pytest.raises(ValueError, match=r"\[B,3,H,W\]"):
            EfficientNet(0.25, 0.25)(torch.rand(1, 4, 32, 32))


class TestSamePadding:
    @pytest.mark.parametrize(("size", "kernel", "expected"),
                             [(5, 3, (1, 1)), (6, 3, (0, 1)), (7, 5, (2, 2)), (8, 5, (1, 2))])
    def test_stride2_pads_like_tensorflow(self, size, kernel, expected):
        x = torch.zeros(1, 1, size, size)
        out = tf_same_pad(x, kernel, 2)
        total = max((math.ceil(size / 2) - 1) * 2 + kernel - size, 0)
        assert sum(expected) == total
        assert out.shape[-1] == size + total
        manual = F.pad(x, [expected[0], expected[1], expected[0], expected[1]])
        assert torch.equal(out, manual)

    def test_stride2_output_size_is_ceil(self):
        net = EfficientNet(width_multiplier=0.25, depth_multiplier=0.25).eval()
        with torch.no_grad():
            assert net.conv_stem(torch.rand(1, 3, 33, 47)).shape[-2:] == (17, 24)


class TestWeights:
    def test_public_state_dict_round_trips(self, b5, tmp_path):
        gen = torch.Generator().manual_seed(0)
        state = {k: torch.randn(s, generator=gen) if s else torch.tensor(7)
                 for k, s in b5_public_layout().items()}
        path = tmp_path / "tf_efficientnet_b5_ap.pth"  # random weights: no hash in the name
        torch.save(state, path)
        loaded = EfficientNet(weights=str(path)).state_dict()  # classifier dropped
        assert "classifier.weight" not in loaded
        assert all(torch.equal(loaded[k], state[k]) for k in loaded)
        b5.load_imagenet(path)  # keep_classifier=True: the classifier loads too
        assert torch.equal(b5.state_dict()["classifier.weight"], state["classifier.weight"])

    def test_wrong_shapes_name_the_file(self, tmp_path):
        net = EfficientNet(width_multiplier=0.25, depth_multiplier=0.25)
        state = net.state_dict()
        state["conv_stem.weight"] = torch.zeros(9, 3, 3, 3)
        path = tmp_path / "bad.pth"
        torch.save(state, path)
        with pytest.raises(RuntimeError, match="bad.pth.*conv_stem.weight"):
            EfficientNet(width_multiplier=0.25, depth_multiplier=0.25, weights=str(path))
