"""DepthDecoder: Monodepth2 key layout (spec §11.1), outputs, parity with a functional reference."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from md4all.models.depth_decoder import (
    Conv3x3,
    ConvBlock,
    DepthDecoder,
    FoldedDepthDecoder,
    SingleChannelConv3x3,
    UpsampledConvBlock,
    upsampled_conv_kernel,
)
from md4all.timing import count_flops

ENC = [64, 64, 128, 256, 512]
# spec §11.1: index -> (out, in) channels of the decoder ModuleList
SPEC_SHAPES = {
    0: (256, 512), 1: (256, 512), 2: (128, 256), 3: (128, 256), 4: (64, 128),
    5: (64, 128), 6: (32, 64), 7: (32, 96), 8: (16, 32), 9: (16, 16),
    10: (1, 16), 11: (1, 32), 12: (1, 64), 13: (1, 128),
}  # fmt: skip


def _features(batch: int = 2, h: int = 64, w: int = 128, channels=ENC) -> list[torch.Tensor]:
    gen = torch.Generator().manual_seed(1)
    return [
        torch.randn(batch, c, h // 2 ** (i + 1), w // 2 ** (i + 1), generator=gen)
        for i, c in enumerate(channels)
    ]


def _reference_forward(sd: dict[str, torch.Tensor], feats: list[torch.Tensor]) -> list:
    """Monodepth2's decoder written from the spec with functional ops and the raw state dict."""

    def conv3x3(x, k):
        prefix = f"decoder.{k}.conv.conv" if k < 10 else f"decoder.{k}.conv"
        x = F.pad(x, (1, 1, 1, 1), mode="reflect")
        return F.conv2d(x, sd[f"{prefix}.weight"], sd[f"{prefix}.bias"])

    x, outs = feats[4], {}
    for level in (4, 3, 2, 1, 0):
        k = 2 * (4 - level)
        x = F.elu(conv3x3(x, k))
        x = x.repeat_interleave(2, dim=2).repeat_interleave(2, dim=3)
        if level > 0:
            x = torch.cat([x, feats[level - 1]], dim=1)
        x = F.elu(conv3x3(x, k + 1))
        if level < 4:
            outs[level] = torch.sigmoid(conv3x3(x, 10 + level))
    return [outs[s] for s in range(4)]


class TestDepthDecoder:
    def test_keys_and_shapes_match_spec(self):
        sd = DepthDecoder(ENC).state_dict()
        expected = {}
        for k, (out, inp) in SPEC_SHAPES.items():
            name = f"decoder.{k}.conv.conv" if k < 10 else f"decoder.{k}.conv"
            expected[f"{name}.weight"] = (out, inp, 3, 3)
            expected[f"{name}.bias"] = (out,)
        assert {k: tuple(v.shape) for k, v in sd.items()} == expected

    def test_outputs_shapes_and_range(self):
        outs = DepthDecoder(ENC)(_features())
        assert [tuple(o.shape) for o in outs] == [(2, 1, 64 // 2**s, 128 // 2**s) for s in range(4)]
        for o in outs:
            assert torch.all((o > 0) & (o < 1))

    def test_parity_with_functional_reference(self):
        torch.manual_seed(0)
        dec = DepthDecoder(ENC)
        feats = _features()
        for got, ref in zip(dec(feats), _reference_forward(dec.state_dict(), feats), strict=True):
            torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)

    def test_disp_bias_init(self):
        dec = DepthDecoder(ENC, disp_bias_init=-4.6)
        for k in range(10, 14):
            assert torch.all(dec.decoder[k].conv.bias == -4.6)
        for k in range(10, 14):
            torch.nn.init.zeros_(dec.decoder[k].conv.weight)
        expected = torch.sigmoid(torch.tensor(-4.6))
        for o in dec(_features()):
            torch.testing.assert_close(o, torch.full_like(o, expected.item()))

    def test_default_bias_is_pytorch_init(self):
        biases = torch.stack([DepthDecoder(ENC).decoder[10].conv.bias for _ in range(4)])
        assert biases.unique().numel() == 4  # random, not a constant

    def test_fewer_scales_and_small_encoder(self):
        small = [32, 32, 64, 128, 256]
        dec = DepthDecoder(small, scales=(0,))
        assert len(dec.decoder) == 11
        assert dec.state_dict()["decoder.1.conv.conv.weight"].shape == (256, 384, 3, 3)
        outs = dec(_features(channels=small))
        assert [tuple(o.shape) for o in outs] == [(2, 1, 64, 128)]

    @pytest.mark.parametrize(
        "kwargs", [{"scales": (1, 2)}, {"scales": (0, 2)}, {"num_ch_dec": (16, 32)}]
    )
    def test_bad_arguments(self, kwargs):
        with pytest.raises(ValueError):
            DepthDecoder(ENC, **kwargs)

    def test_wrong_feature_count(self):
        with pytest.raises(ValueError, match="5 encoder features, got 4"):
            DepthDecoder(ENC)(_features()[:4])


def _upsample_then_block(block: ConvBlock, x: torch.Tensor, skip: torch.Tensor | None):
    """The decoder's own order: nearest 2x upsampling, concatenation, reflect-padded conv, ELU."""
    up = F.interpolate(x, scale_factor=2, mode="nearest")
    return block(up if skip is None else torch.cat([up, skip], dim=1))


class TestUpsampledConvBlock:
    def test_centre_tap_kernel_known_value(self):
        # a 3x3 kernel with only its centre tap reads pixel j of the low-res image for both
        # outputs 2j and 2j+1: transposed taps 1 and 2 per axis
        weight = torch.zeros(1, 1, 3, 3, dtype=torch.float64)
        weight[0, 0, 1, 1] = 1.0
        axis = torch.tensor([0.0, 1.0, 1.0, 0.0], dtype=torch.float64)
        assert torch.equal(upsampled_conv_kernel(weight)[0, 0], torch.outer(axis, axis))

    def test_kernel_sums_all_taps_per_phase(self):
        weight = torch.randn(3, 2, 3, 3, dtype=torch.float64)
        kernel = upsampled_conv_kernel(weight)  # [C,O,4,4]
        assert kernel.shape == (2, 3, 4, 4) and kernel.dtype == torch.float64
        # each output phase (even/odd row, even/odd column) uses every 3x3 tap once
        for a in (0, 1):
            for b in (0, 1):
                phase = kernel[:, :, [3 - a, 1 - a]][:, :, :, [3 - b, 1 - b]]
                torch.testing.assert_close(phase.sum((-2, -1)), weight.sum((-2, -1)).T)

    @pytest.mark.parametrize("size", [(2, 2), (3, 5), (5, 9)])
    @pytest.mark.parametrize("skip_channels", [0, 3])
    def test_float64_parity_with_upsampling(self, size, skip_channels):
        torch.manual_seed(0)
        block = ConvBlock(4 + skip_channels, 6).double().eval()
        x = torch.randn(2, 4, *size, dtype=torch.float64)
        skip = (torch.randn(2, skip_channels, 2 * size[0], 2 * size[1], dtype=torch.float64)
                if skip_channels else None)
        folded = UpsampledConvBlock(block, upsampled_channels=4)
        torch.testing.assert_close(folded(x, skip), _upsample_then_block(block, x, skip),
                                   rtol=0, atol=1e-12)

    def test_skip_must_match(self):
        block = UpsampledConvBlock(ConvBlock(7, 2), upsampled_channels=4)
        with pytest.raises(ValueError, match="3 skip channels, got None"):
            block(torch.randn(1, 4, 3, 3))
        with pytest.raises(ValueError, match="upsampled_channels must be in 1..7"):
            UpsampledConvBlock(ConvBlock(7, 2), upsampled_channels=8)


class TestSingleChannelConv3x3:
    def test_float64_parity(self):
        torch.manual_seed(0)
        conv = Conv3x3(5, 1).double()
        x = torch.randn(2, 5, 6, 11, dtype=torch.float64)
        torch.testing.assert_close(SingleChannelConv3x3(conv)(x), conv(x), rtol=0, atol=1e-12)

    def test_constant_image_known_value(self):
        conv = Conv3x3(2, 1).double()
        with torch.no_grad():
            conv.conv.weight.fill_(0.5)
            conv.conv.bias.fill_(-1.0)
        out = SingleChannelConv3x3(conv)(torch.full((1, 2, 4, 4), 3.0, dtype=torch.float64))
        assert torch.all(out == 0.5 * 3.0 * 18 - 1.0)

    def test_needs_one_output(self):
        with pytest.raises(ValueError, match="1-output conv, got 4"):
            SingleChannelConv3x3(Conv3x3(2, 4))


class TestFoldedDepthDecoder:
    @pytest.mark.parametrize("size", [(64, 128), (64, 64), (96, 160)])
    def test_float64_parity_with_scale_0(self, size):
        torch.manual_seed(0)
        decoder = DepthDecoder(ENC).double().eval()
        feats = [f.double() for f in _features(h=size[0], w=size[1])]
        with torch.no_grad():
            expected = decoder(feats)[0]
            folded = FoldedDepthDecoder(decoder)(feats)
        assert len(folded) == 1
        torch.testing.assert_close(folded[0], expected, rtol=0, atol=1e-12)

    def test_flops_saved_on_the_upsampled_channels(self):
        decoder = DepthDecoder(ENC, scales=(0,)).eval()
        folded_decoder = FoldedDepthDecoder(decoder)
        feats = _features(batch=1)  # image 64x128
        with torch.no_grad():
            plain = count_flops(lambda: decoder(feats))
            folded = count_flops(lambda: folded_decoder(feats))
        # per output pixel and (upsampled input, output) channel pair 4 instead of 9 taps; the
        # disparity conv's matmul does the conv's multiply-adds
        saved = sum(2 * (64 >> i) * (128 >> i) * 5 * decoder.num_ch_dec[i] ** 2 for i in range(5))
        assert plain - folded == saved and folded < 0.8 * plain

    def test_leaves_the_decoder_alone(self):
        decoder = DepthDecoder(ENC)
        before = {k: v.clone() for k, v in decoder.state_dict().items()}
        FoldedDepthDecoder(decoder)
        assert decoder.training and all(torch.equal(before[k], v)
                                        for k, v in decoder.state_dict().items())

    def test_wrong_feature_count(self):
        with pytest.raises(ValueError, match="5 encoder features, got 4"):
            FoldedDepthDecoder(DepthDecoder(ENC))(_features()[:4])
