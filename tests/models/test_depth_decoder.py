"""DepthDecoder: Monodepth2 key layout (spec §11.1), outputs, parity with a functional reference."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from md4all.models.depth_decoder import DepthDecoder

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
