"""Depth network: normalisation -> ResNet encoder -> disparity decoder (spec §6.1)."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from md4all.geometry.warping import disp_to_depth
from md4all.models.depth_decoder import DepthDecoder
from md4all.models.normalization import InputNormalizer
from md4all.models.resnet import ResNetEncoder

STRIDE = 32  # total downsampling of the encoder; H and W must be multiples of it
MIN_SIZE = 2 * STRIDE  # the decoder's reflection padding needs >= 2 pixels at stride 32


class DepthNet(nn.Module):
    """Monocular depth network returning scaled disparities (inverse depth, 1/m) per scale.

    Args:
        encoder: a 1-image ``ResNetEncoder``.
        decoder: a ``DepthDecoder`` built for the encoder's ``num_ch_enc``.
        normalizer: applied to the input with the per-sample conditions.
        min_depth, max_depth: range of ``disp_to_depth`` in metres (spec: 0.1 and 80).
    """

    def __init__(
        self,
        encoder: ResNetEncoder,
        decoder: DepthDecoder,
        normalizer: InputNormalizer,
        min_depth: float = 0.1,
        max_depth: float = 80.0,
    ) -> None:
        super().__init__()
        if encoder.num_input_images != 1:
            raise ValueError(
                f"DepthNet needs a 1-image encoder, got num_input_images={encoder.num_input_images}"
            )
        if list(decoder.num_ch_enc) != list(encoder.num_ch_enc):
            raise ValueError(
                f"DepthDecoder was built for encoder channels {decoder.num_ch_enc}, "
                f"the encoder gives {encoder.num_ch_enc}"
            )
        if not 0 < min_depth < max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth} and {max_depth}")
        self.encoder = encoder
        self.decoder = decoder
        self.normalizer = normalizer
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)

    def _sigmoid_outputs(self, image: Tensor, conditions: Sequence[str]) -> list[Tensor]:
        size = image.shape[-2:]
        if image.dim() != 4 or any(n % STRIDE or n < MIN_SIZE for n in size):
            raise ValueError(
                f"DepthNet needs images [B,3,H,W] with H and W divisible by {STRIDE} and at "
                f"least {MIN_SIZE}, got {list(image.shape)}"
            )
        return self.decoder(self.encoder(self.normalizer(image, conditions)))

    def forward(self, image: Tensor, conditions: Sequence[str]) -> list[Tensor]:
        """``image [B,3,H,W]`` in [0,1] -> per scale s scaled disparity ``[B,1,H/2^s,W/2^s]``.

        Values lie in ``[1/max_depth, 1/min_depth]``.
        """
        outputs = self._sigmoid_outputs(image, conditions)
        return [disp_to_depth(d, self.min_depth, self.max_depth)[0] for d in outputs]

    def predict_depth(self, image: Tensor, conditions: Sequence[str]) -> Tensor:
        """``image [B,3,H,W]`` -> depth in metres at scale 0 ``[B,1,H,W]`` (gradients kept)."""
        disp = self._sigmoid_outputs(image, conditions)[0]
        return disp_to_depth(disp, self.min_depth, self.max_depth)[1]
