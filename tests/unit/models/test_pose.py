"""PoseDecoder / PoseNet: key layout (spec §11.1), scaling and bias, input order, output form."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from md4all.geometry.pose import pose_vec_to_matrix
from md4all.models.normalization import InputNormalizer
from md4all.models.pose import PoseDecoder, PoseNet
from md4all.models.resnet import ResNetEncoder

ENC = [64, 64, 128, 256, 512]
SMALL = dict(stage_widths=(32, 32, 64, 128, 256), blocks_per_stage=(1, 1, 1, 1))


def _zero_decoder(last_bias: list[float], **kwargs) -> PoseDecoder:
    """A decoder whose output is exactly ``last_bias`` (all weights and other biases zero)."""
    dec = PoseDecoder(ENC, **kwargs)
    for conv in dec.net:
        torch.nn.init.zeros_(conv.weight)
        torch.nn.init.zeros_(conv.bias)
    dec.net[3].bias.data = torch.tensor(last_bias)
    return dec


def _pose_net(**decoder_kwargs) -> PoseNet:
    enc = ResNetEncoder(18, num_input_images=2, **SMALL)
    dec = PoseDecoder(enc.num_ch_enc, **decoder_kwargs)
    return PoseNet(enc, dec, InputNormalizer("dataset"))


class TestPoseDecoder:
    def test_keys_and_shapes_match_spec(self):
        shapes = {k: tuple(v.shape) for k, v in PoseDecoder(ENC).state_dict().items()}
        assert shapes == {
            "net.0.weight": (256, 512, 1, 1), "net.0.bias": (256,),
            "net.1.weight": (256, 256, 3, 3), "net.1.bias": (256,),
            "net.2.weight": (256, 256, 3, 3), "net.2.bias": (256,),
            "net.3.weight": (12, 256, 1, 1), "net.3.bias": (12,),
        }  # fmt: skip

    def test_scales_and_first_frame_only(self):
        bias = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] + [100.0] * 6
        feats = [torch.rand(2, 512, 2, 4)]
        rot, trans = _zero_decoder(bias)(feats)
        torch.testing.assert_close(rot, torch.tensor([[0.01, 0.02, 0.03]] * 2))
        torch.testing.assert_close(trans, torch.tensor([[0.04, 0.05, 0.06]] * 2))

    def test_translation_scale_and_bias(self):
        dec = _zero_decoder(
            [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] * 2,
            rotation_scale=0.01,
            translation_scale=1.0,
            translation_bias=(0.0, 0.0, -0.8),
        )
        rot, trans = dec([torch.rand(1, 512, 2, 4)])
        torch.testing.assert_close(rot, torch.tensor([[0.01, 0.02, 0.03]]))
        torch.testing.assert_close(trans, torch.tensor([[4.0, 5.0, 6.0 - 0.8]]))

    def test_bias_alone_at_zero_weights(self):
        dec = _zero_decoder([0.0] * 12, translation_bias=(0.1, -0.2, -0.8))
        _, trans = dec([torch.rand(3, 512, 1, 2)])
        torch.testing.assert_close(trans, torch.tensor([[0.1, -0.2, -0.8]] * 3))
        assert "translation_bias" not in dec.state_dict()

    def test_parity_with_functional_reference(self):
        torch.manual_seed(0)
        dec = PoseDecoder(ENC, rotation_scale=0.5, translation_scale=2.0)
        x = torch.randn(2, 512, 3, 5)
        w = [(conv.weight, conv.bias) for conv in dec.net]
        y = F.relu(F.conv2d(x, *w[0]))
        y = F.relu(F.conv2d(y, *w[1], padding=1))
        y = F.relu(F.conv2d(y, *w[2], padding=1))
        y = F.conv2d(y, *w[3]).mean(dim=(2, 3))  # [B, 12] = 2 frames x [rot, trans]
        rot, trans = dec([x])
        torch.testing.assert_close(rot, 0.5 * y[:, 0:3])
        torch.testing.assert_close(trans, 2.0 * y[:, 3:6])


class TestPoseNet:
    def test_state_dict_layout(self):
        enc = ResNetEncoder(18, num_input_images=2)
        sd = PoseNet(enc, PoseDecoder(enc.num_ch_enc), InputNormalizer()).state_dict()
        assert sd["encoder.encoder.conv1.weight"].shape == (64, 6, 7, 7)
        assert sd["decoder.net.0.weight"].shape == (256, 512, 1, 1)
        assert all(k.startswith(("encoder.encoder.", "decoder.net.")) for k in sd)

    def test_output_is_rigid_transform(self):
        net = _pose_net(translation_scale=1.0).eval()
        key, ref = torch.rand(2, 2, 3, 64, 64)
        with torch.no_grad():
            pose = net(key, ref, ["day-clear", "night"])
        assert pose.shape == (2, 4, 4)
        torch.testing.assert_close(pose[:, 3], torch.tensor([[0.0, 0, 0, 1]] * 2))
        rot = pose[:, :3, :3]
        torch.testing.assert_close(rot @ rot.transpose(1, 2), torch.eye(3).expand(2, 3, 3))

    def test_key_first_and_matches_manual_pipeline(self):
        net = _pose_net().eval()
        seen = []
        net.encoder.register_forward_hook(lambda m, inp, out: seen.append(inp[0]))
        key, ref = torch.rand(2, 1, 3, 64, 64)
        with torch.no_grad():
            pose = net(key, ref, ["day"])
            norm_key, norm_ref = (key - 0.45) / 0.225, (ref - 0.45) / 0.225
            torch.testing.assert_close(seen[0], torch.cat([norm_key, norm_ref], dim=1))
            rot, trans = net.decoder(net.encoder(seen[0]))
        torch.testing.assert_close(pose, pose_vec_to_matrix(rot, trans, "euler"))

    def test_needs_two_image_encoder(self):
        enc = ResNetEncoder(18, **SMALL)
        with pytest.raises(ValueError, match="2-image encoder"):
            PoseNet(enc, PoseDecoder(enc.num_ch_enc), InputNormalizer())

    def test_decoder_channels_checked(self):
        enc = ResNetEncoder(18, num_input_images=2, **SMALL)
        with pytest.raises(ValueError, match="512 channels.*256"):
            PoseNet(enc, PoseDecoder(ENC), InputNormalizer())
