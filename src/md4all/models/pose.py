"""Pose network: two-image ResNet encoder + Monodepth2's pose decoder (spec §6.2, §11.1)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from md4all.geometry.pose import ROTATION_MODES, pose_vec_to_matrix
from md4all.models.normalization import InputNormalizer
from md4all.models.resnet import ResNetEncoder


class PoseDecoder(nn.Module):
    """Last encoder feature ``[B,C,h,w]`` -> (rotation ``[B,3]``, translation ``[B,3]``).

    ``net`` = squeeze 1x1 (C->256), two 3x3 (256->256), 1x1 (256 -> 6n), ReLU between, keys
    ``net.0``..``net.3`` as in Monodepth2. The output is averaged over space, split into
    ``n = num_frames_to_predict_for`` vectors ``[rotation(3), translation(3)]`` of which only the
    first is used, then ``rotation = rotation_scale * r`` and
    ``translation = translation_scale * t + translation_bias``. Monodepth2 scales both by 0.01;
    ``translation_bias`` is in camera coordinates (x right, y down, z forward).
    """

    def __init__(
        self,
        num_ch_enc: Sequence[int],
        num_frames_to_predict_for: int = 2,
        rotation_scale: float = 0.01,
        translation_scale: float = 0.01,
        translation_bias: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        super().__init__()
        if num_frames_to_predict_for < 1:
            raise ValueError(
                f"num_frames_to_predict_for must be >= 1, got {num_frames_to_predict_for}"
            )
        bias = [float(b) for b in translation_bias]
        if len(bias) != 3:
            raise ValueError(f"translation_bias needs 3 values, got {bias}")
        self.in_channels = int(num_ch_enc[-1])
        self.num_frames = int(num_frames_to_predict_for)
        self.rotation_scale = float(rotation_scale)
        self.translation_scale = float(translation_scale)
        self.register_buffer("translation_bias", torch.tensor(bias), persistent=False)
        self.net = nn.ModuleList(
            [
                nn.Conv2d(self.in_channels, 256, 1),
                nn.Conv2d(256, 256, 3, padding=1),
                nn.Conv2d(256, 256, 3, padding=1),
                nn.Conv2d(256, 6 * self.num_frames, 1),
            ]
        )
        self.relu = nn.ReLU()

    def forward(self, features: Sequence[Tensor]) -> tuple[Tensor, Tensor]:
        """Encoder features (only the last, ``[B,C,h,w]``, is used) -> ``([B,3], [B,3])``."""
        x = features[-1]
        for index, conv in enumerate(self.net):
            x = conv(x)
            if index < len(self.net) - 1:
                x = self.relu(x)
        vec = x.mean(dim=(2, 3)).view(-1, self.num_frames, 6)[:, 0]
        rotation = self.rotation_scale * vec[:, :3]
        translation = self.translation_scale * vec[:, 3:] + self.translation_bias
        return rotation, translation


class PoseNet(nn.Module):
    """Relative pose key-camera -> ref-camera ``[B,4,4]`` from a normalised image pair.

    The encoder sees ``cat([norm(key), norm(ref)])`` along channels, always key first (the
    authors' rule; no temporal ordering or inversion as in Monodepth2).

    Args:
        encoder: a ``ResNetEncoder`` with ``num_input_images=2``.
        decoder: a ``PoseDecoder`` built for the encoder's last channel count.
        normalizer: applied to both images with the same conditions.
        rotation_mode: "euler" (authors) or "axisangle" (Monodepth2), see ``pose_vec_to_matrix``.
    """

    def __init__(
        self,
        encoder: ResNetEncoder,
        decoder: PoseDecoder,
        normalizer: InputNormalizer,
        rotation_mode: str = "euler",
    ) -> None:
        super().__init__()
        if encoder.num_input_images != 2:
            raise ValueError(
                f"PoseNet needs a 2-image encoder, got num_input_images={encoder.num_input_images}"
            )
        if decoder.in_channels != encoder.num_ch_enc[-1]:
            raise ValueError(
                f"PoseDecoder takes {decoder.in_channels} channels but the encoder gives "
                f"{encoder.num_ch_enc[-1]}"
            )
        if rotation_mode not in ROTATION_MODES:
            raise ValueError(
                f"rotation_mode must be one of {ROTATION_MODES}, got {rotation_mode!r}"
            )
        self.encoder = encoder
        self.decoder = decoder
        self.normalizer = normalizer
        self.rotation_mode = rotation_mode

    def forward(self, key: Tensor, ref: Tensor, conditions: Sequence[str]) -> Tensor:
        """``key, ref [B,3,H,W]`` in [0,1], one condition per sample -> ``T_ref<-key`` ``[B,4,4]``.

        The returned transform maps key-camera coordinates to ref-camera coordinates.
        """
        if key.shape != ref.shape:
            raise ValueError(
                f"key and ref images differ in shape: {list(key.shape)} vs {list(ref.shape)}"
            )
        pair = torch.cat(
            [self.normalizer(key, conditions), self.normalizer(ref, conditions)], dim=1
        )
        rotation, translation = self.decoder(self.encoder(pair))
        return pose_vec_to_matrix(rotation, translation, self.rotation_mode)
