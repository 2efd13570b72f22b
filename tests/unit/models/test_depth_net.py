"""DepthNet: output range and shapes, depth prediction, input checks, composition."""

from __future__ import annotations

import re

import pytest
import torch

from md4all.models.depth_decoder import DepthDecoder
from md4all.models.depth_net import DepthNet
from md4all.models.normalization import InputNormalizer
from md4all.models.resnet import ResNetEncoder

SMALL = dict(stage_widths=(32, 32, 64, 128, 256), blocks_per_stage=(1, 1, 1, 1))


def _net(mode: str = "daytime", **kwargs) -> DepthNet:
    torch.manual_seed(0)
    enc = ResNetEncoder(18, **SMALL)
    return DepthNet(enc, DepthDecoder(enc.num_ch_enc), InputNormalizer(mode), **kwargs).eval()


class TestDepthNet:
    def test_outputs_in_disparity_range(self):
        net = _net(min_depth=0.5, max_depth=40.0)
        with torch.no_grad():
            outs = net(torch.rand(2, 3, 64, 96), ["day-clear", "night"])
        assert [tuple(o.shape) for o in outs] == [(2, 1, 64 // 2**s, 96 // 2**s) for s in range(4)]
        for o in outs:
            assert torch.all((o >= 1 / 40.0) & (o <= 1 / 0.5))

    def test_extreme_sigmoids_hit_the_range_ends(self):
        net = _net()
        conv = net.decoder.decoder[10].conv
        torch.nn.init.zeros_(conv.weight)
        x = torch.rand(1, 3, 64, 64)
        with torch.no_grad():
            torch.nn.init.constant_(conv.bias, -50.0)
            torch.testing.assert_close(net(x, ["day"])[0], torch.full((1, 1, 64, 64), 1 / 80))
            torch.nn.init.constant_(conv.bias, 50.0)
            torch.testing.assert_close(net(x, ["day"])[0], torch.full((1, 1, 64, 64), 10.0))

    def test_predict_depth(self):
        net = _net()
        x = torch.rand(2, 3, 64, 64)
        with torch.no_grad():
            depth = net.predict_depth(x, ["day", "night"])
            disp = net(x, ["day", "night"])[0]
        assert depth.shape == (2, 1, 64, 64)
        torch.testing.assert_close(depth, 1 / disp)
        assert torch.all((depth >= 0.1) & (depth <= 80.0))

    def test_normalizer_applied_first(self):
        net = _net("dataset")
        x = torch.rand(1, 3, 64, 128)
        with torch.no_grad():
            sig = net.decoder(net.encoder((x - 0.45) / 0.225))[0]
            expected = 1 / 80 + (10 - 1 / 80) * sig
            torch.testing.assert_close(net(x, ["night"])[0], expected)

    @pytest.mark.parametrize("shape", [(1, 3, 48, 64), (1, 3, 64, 70), (1, 3, 32, 64)])
    def test_shape_not_divisible_by_32(self, shape):
        with pytest.raises(ValueError, match="divisible by 32.*" + re.escape(str(list(shape)))):
            _net()(torch.rand(shape), ["day"])

    def test_state_dict_prefixes(self):
        keys = _net().state_dict().keys()
        assert all(k.startswith(("encoder.encoder.", "decoder.decoder.")) for k in keys)

    def test_mismatched_parts(self):
        enc = ResNetEncoder(18, **SMALL)
        with pytest.raises(ValueError, match="encoder channels"):
            DepthNet(enc, DepthDecoder([64, 64, 128, 256, 512]), InputNormalizer())
        two = ResNetEncoder(18, num_input_images=2, **SMALL)
        with pytest.raises(ValueError, match="1-image encoder"):
            DepthNet(two, DepthDecoder(two.num_ch_enc), InputNormalizer())
