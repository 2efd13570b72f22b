"""AdaBins (UnetAdaptiveBins, spec A.1-A.4, A.9) as an md4all depth net, every size configurable.

Pipeline: normalised RGB ``[B,3,H,W]`` -> EfficientNet taps -> U-Net decoder (``DecoderBN``) ->
``[B,C,H/2,W/2]`` -> mini-ViT: per-image bin widths (regression token) and range-attention maps
(query tokens · per-pixel keys) -> 1x1 conv + softmax over bins -> depth = Σ_k p_k c_k with the
bin centres c_k. ``forward`` returns ``(bin_edges [B,n_bins+1], depth [B,1,H/2,W/2])``.

Module names are AdaBins' (``encoder.original_model.*``, ``decoder.conv2``,
``decoder.up{1..4}._net.{0,1,3,4}``, ``decoder.conv3``, ``adaptive_bins_layer.patch_transformer.*``,
``adaptive_bins_layer.conv3x3``, ``adaptive_bins_layer.regressor.{0,2,4}``, ``conv_out.0``), so the
public AdaBins checkpoints load with :func:`adabins_state_dict` + ``load_state_dict``. The defaults
are the full-size model (78,257,328 parameters with 256 bins; encoder 28,340,784).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from md4all.models.efficientnet import EfficientNet
from md4all.models.normalization import InputNormalizer
from md4all.models.weights import load_matching
from md4all.ops import bin_centers

NORMS = ("linear", "softmax", "sigmoid")
BIN_WIDTH_EPS = 0.1  # added to the relu'd regressor output in the 'linear' norm (spec A.4)
# Spec A.9: legacy key prefixes of AdaBins' checkpoints -> current names.
LEGACY_RENAMES = (
    ("adaptive_bins_layer.embedding_conv.", "adaptive_bins_layer.conv3x3."),
    ("patch_transformer.embedding_encoder", "patch_transformer.embedding_convPxP"),
)


class UpSampleBN(nn.Module):
    """Upsample to the skip's size (bilinear, corners aligned), concat, 2x (3x3 conv, BN, LReLU).

    ``x [B,Cx,h,w]``, ``skip [B,Cs,H,W]`` -> ``[B,out,H,W]``; ``skip_input = Cx + Cs``.
    """

    def __init__(self, skip_input: int, output_features: int) -> None:
        super().__init__()
        self._net = nn.Sequential(
            nn.Conv2d(skip_input, output_features, 3, padding=1),
            nn.BatchNorm2d(output_features),
            nn.LeakyReLU(0.01),
            nn.Conv2d(output_features, output_features, 3, padding=1),
            nn.BatchNorm2d(output_features),
            nn.LeakyReLU(0.01),
        )

    def forward(self, x: Tensor, skip: Tensor) -> Tensor:
        up = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=True)
        return self._net(torch.cat([up, skip], dim=1))


class DecoderBN(nn.Module):
    """AdaBins' U-Net decoder over the five taps ``[s2, s4, s8, s16, s32]`` -> ``[B,out,H/2,W/2]``.

    Widths ``num_features`` / 2, / 4, / 8, / 16 after each upsampling (AdaBins: 2048 -> 128).
    ``conv2`` is a 1x1 conv with padding 1 (AdaBins' quirk: it grows the s32 map by 2 px a side).

    Args:
        skip_channels: channels of the five taps (B5: 24, 40, 64, 176, 2048).
        num_features: decoder width after ``conv2``.
        out_channels: channels of the output map (``conv3``, AdaBins' ``num_classes``: 128).
    """

    def __init__(self, skip_channels: Sequence[int], num_features: int = 2048,
                 out_channels: int = 128) -> None:
        super().__init__()
        if len(skip_channels) != 5:
            raise ValueError(f"DecoderBN needs 5 tap widths, got {list(skip_channels)}")
        if num_features % 16 or num_features < 16:
            raise ValueError(f"decoder num_features must be a multiple of 16, got {num_features}")
        c0, c1, c2, c3, bottleneck = (int(c) for c in skip_channels)
        f = int(num_features)
        self.conv2 = nn.Conv2d(bottleneck, f, 1, padding=1)
        self.up1 = UpSampleBN(f + c3, f // 2)
        self.up2 = UpSampleBN(f // 2 + c2, f // 4)
        self.up3 = UpSampleBN(f // 4 + c1, f // 8)
        self.up4 = UpSampleBN(f // 8 + c0, f // 16)
        self.conv3 = nn.Conv2d(f // 16, out_channels, 3, padding=1)

    def forward(self, taps: Sequence[Tensor]) -> Tensor:
        block0, block1, block2, block3, block4 = taps
        x = self.conv2(block4)
        x = self.up1(x, block3)
        x = self.up2(x, block2)
        x = self.up3(x, block1)
        x = self.up4(x, block0)
        return self.conv3(x)


class PatchTransformerEncoder(nn.Module):
    """Patch embedding (``patch_size`` conv, stride ``patch_size``) + learned positions + encoder.

    ``[B,C,h,w]`` -> tokens ``[S,B,E]`` (sequence first), ``S = floor(h/p) floor(w/p)`` in raster
    order; ``S`` may not exceed the ``max_tokens`` rows of the positional table.
    """

    def __init__(self, in_channels: int, patch_size: int = 16, embedding_dim: int = 128,
                 num_heads: int = 4, num_layers: int = 4, dim_feedforward: int = 1024,
                 dropout: float = 0.1, max_tokens: int = 500) -> None:
        super().__init__()
        layer = nn.TransformerEncoderLayer(embedding_dim, num_heads,
                                           dim_feedforward=dim_feedforward, dropout=dropout)
        self.transformer_encoder = nn.TransformerEncoder(layer, num_layers=num_layers,
                                                         enable_nested_tensor=False)
        self.embedding_convPxP = nn.Conv2d(in_channels, embedding_dim, patch_size,
                                           stride=patch_size)
        self.positional_encodings = nn.Parameter(torch.rand(max_tokens, embedding_dim))

    def forward(self, x: Tensor) -> Tensor:
        tokens = self.embedding_convPxP(x).flatten(2)  # [B,E,S]
        count = tokens.shape[-1]
        tokens = tokens + self.positional_encodings[:count].T.unsqueeze(0)
        return self.transformer_encoder(tokens.permute(2, 0, 1))


class PixelWiseDotProduct(nn.Module):
    """``x [B,E,h,w]``, ``queries [B,Q,E]`` -> range-attention maps ``[B,Q,h,w]`` (dot products)."""

    def forward(self, x: Tensor, queries: Tensor) -> Tensor:
        b, e, h, w = x.shape
        if queries.shape[-1] != e:
            raise ValueError(f"query width {queries.shape[-1]} != key width {e}")
        maps = torch.bmm(x.view(b, e, h * w).permute(0, 2, 1), queries.permute(0, 2, 1))
        return maps.permute(0, 2, 1).reshape(b, queries.shape[1], h, w)


class MiniViT(nn.Module):
    """AdaBins' adaptive-bins module (mViT, spec A.4).

    Token 0 -> regressor MLP -> ``n_bins`` normalised bin widths (sum 1, each > 0 for 'linear');
    tokens ``1..n_query`` are the queries dotted with per-pixel keys (3x3 conv of the input).

    Returns ``(widths [B,n_bins], range_attention_maps [B,n_query,h,w])``.
    """

    def __init__(self, in_channels: int = 128, n_query_channels: int = 128, patch_size: int = 16,
                 dim_out: int = 256, embedding_dim: int = 128, num_heads: int = 4,
                 num_layers: int = 4, dim_feedforward: int = 1024, dropout: float = 0.1,
                 regressor_hidden: int = 256, max_tokens: int = 500, norm: str = "linear") -> None:
        super().__init__()
        if norm not in NORMS:
            raise ValueError(f"bin-width norm must be one of {NORMS}, got {norm!r}")
        if embedding_dim % num_heads:
            raise ValueError(f"embedding_dim {embedding_dim} must be divisible by num_heads "
                             f"{num_heads}")
        self.norm = norm
        self.n_query_channels = n_query_channels
        self.patch_size = patch_size
        self.max_tokens = max_tokens
        self.patch_transformer = PatchTransformerEncoder(
            in_channels, patch_size, embedding_dim, num_heads, num_layers, dim_feedforward,
            dropout, max_tokens,
        )
        self.dot_product_layer = PixelWiseDotProduct()
        self.conv3x3 = nn.Conv2d(in_channels, embedding_dim, 3, padding=1)
        self.regressor = nn.Sequential(
            nn.Linear(embedding_dim, regressor_hidden),
            nn.LeakyReLU(),
            nn.Linear(regressor_hidden, regressor_hidden),
            nn.LeakyReLU(),
            nn.Linear(regressor_hidden, dim_out),
        )

    def token_count(self, height: int, width: int) -> int:
        """Tokens of an ``h x w`` input map."""
        return (height // self.patch_size) * (width // self.patch_size)

    def check_size(self, height: int, width: int) -> None:
        """Raise a ValueError unless ``n_query + 1 <= tokens <= max_tokens`` for ``h x w``."""
        count = self.token_count(height, width)
        low, high = self.n_query_channels + 1, self.max_tokens
        if not low <= count <= high:
            raise ValueError(
                f"AdaBins mini-ViT: a {height}x{width} decoder map gives {count} patch tokens "
                f"(patch {self.patch_size}); it needs between n_query_channels + 1 = {low} and "
                f"max_tokens = {high}. Change the input size or model.bins.patch_size / "
                "model.bins.n_query_channels / model.bins.max_tokens"
            )

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        self.check_size(*x.shape[-2:])
        tokens = self.patch_transformer(x)  # [S,B,E]
        keys = self.conv3x3(x)
        head = tokens[0]
        queries = tokens[1: self.n_query_channels + 1].permute(1, 0, 2)
        maps = self.dot_product_layer(keys, queries)
        y = self.regressor(head)
        if self.norm == "linear":
            y = torch.relu(y) + BIN_WIDTH_EPS
        elif self.norm == "softmax":
            return torch.softmax(y, dim=1), maps
        else:
            y = torch.sigmoid(y)
        return y / y.sum(dim=1, keepdim=True), maps


class AdaBinsEncoder(nn.Module):
    """Holds the backbone as ``original_model`` (AdaBins' key prefix) and returns its 5 taps."""

    def __init__(self, backbone: EfficientNet) -> None:
        super().__init__()
        self.original_model = backbone

    @property
    def feature_channels(self) -> list[int]:
        return list(self.original_model.feature_channels)

    def forward(self, x: Tensor) -> list[Tensor]:
        return self.original_model(x)


class AdaBins(nn.Module):
    """AdaBins depth net for md4all: ``image [B,3,H,W]`` in [0,1] -> (bin edges, depth).

    Args:
        encoder: the backbone (:class:`EfficientNet`; B5 AdvProp for the full model).
        normalizer: input normalisation (AdaBins: ImageNet mean/std per channel).
        n_bins: adaptive bins (AdaBins' shipped models: 256).
        min_depth, max_depth: the bin range ``min_val`` / ``max_val`` in metres; predictions lie
            strictly inside it.
        decoder_features: ``DecoderBN`` width (2048).
        decoder_out_channels: channels of the decoder map fed to the mini-ViT (128).
        n_query_channels: query tokens = range-attention maps (128).
        patch_size: mini-ViT patch size on the half-resolution decoder map (16).
        embedding_dim, num_heads, num_layers, dim_feedforward, dropout: transformer (128, 4, 4,
            1024, 0.1).
        regressor_hidden: width of the bin-width MLP (256).
        max_tokens: rows of the positional table (500): the token-count limit.
        norm: bin-width normalisation ``linear`` (default), ``softmax`` or ``sigmoid``.
    """

    def __init__(
        self,
        encoder: EfficientNet,
        normalizer: InputNormalizer,
        n_bins: int = 256,
        min_depth: float = 1e-3,
        max_depth: float = 80.0,
        decoder_features: int = 2048,
        decoder_out_channels: int = 128,
        n_query_channels: int = 128,
        patch_size: int = 16,
        embedding_dim: int = 128,
        num_heads: int = 4,
        num_layers: int = 4,
        dim_feedforward: int = 1024,
        dropout: float = 0.1,
        regressor_hidden: int = 256,
        max_tokens: int = 500,
        norm: str = "linear",
    ) -> None:
        super().__init__()
        if not 0 < min_depth < max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth} and {max_depth}")
        if n_bins < 2:
            raise ValueError(f"n_bins must be >= 2, got {n_bins}")
        self.normalizer = normalizer
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self.n_bins = int(n_bins)
        self.encoder = AdaBinsEncoder(encoder)
        self.decoder = DecoderBN(self.encoder.feature_channels, decoder_features,
                                 decoder_out_channels)
        self.adaptive_bins_layer = MiniViT(
            decoder_out_channels, n_query_channels, patch_size, n_bins, embedding_dim, num_heads,
            num_layers, dim_feedforward, dropout, regressor_hidden, max_tokens, norm,
        )
        self.conv_out = nn.Sequential(nn.Conv2d(n_query_channels, n_bins, 1), nn.Softmax(dim=1))

    def check_input_size(self, height: int, width: int) -> None:
        """Raise a ValueError naming the limits if an ``H x W`` input gives a bad token count."""
        self.adaptive_bins_layer.check_size(-(-height // 2), -(-width // 2))

    def forward_normalized(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Already-normalised ``[B,3,H,W]`` -> ``(bin_edges [B,n+1], depth [B,1,H/2,W/2])``."""
        features = self.decoder(self.encoder(x))
        widths, maps = self.adaptive_bins_layer(features)
        probabilities = self.conv_out(maps)
        widths = (self.max_depth - self.min_depth) * widths
        edges = torch.cumsum(F.pad(widths, (1, 0), value=self.min_depth), dim=1)
        centers = bin_centers(edges)
        depth = (probabilities * centers[:, :, None, None]).sum(dim=1, keepdim=True)
        return edges, depth

    def forward(self, image: Tensor, conditions: Sequence[str]) -> tuple[Tensor, Tensor]:
        """``image [B,3,H,W]`` in [0,1], one condition per sample (normalisation) ->
        ``(bin_edges [B,n_bins+1], depth [B,1,ceil(H/2),ceil(W/2)])`` in metres."""
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"AdaBins expects images [B,3,H,W], got {list(image.shape)}")
        self.check_input_size(*image.shape[-2:])
        return self.forward_normalized(self.normalizer(image, conditions))

    def predict_depth(self, image: Tensor, conditions: Sequence[str]) -> Tensor:
        """``image [B,3,H,W]`` -> depth ``[B,1,H,W]`` (bilinear, corners aligned, from H/2)."""
        depth = self(image, conditions)[1]
        return F.interpolate(depth, size=image.shape[-2:], mode="bilinear", align_corners=True)

    def encoder_parameters(self) -> list[nn.Parameter]:
        """The backbone's parameters (AdaBins' ``get_1x_lr_params``)."""
        return list(self.encoder.parameters())

    def head_parameters(self) -> list[nn.Parameter]:
        """Decoder, mini-ViT and ``conv_out`` (AdaBins' ``get_10x_lr_params``)."""
        return [p for name, p in self.named_parameters() if not name.startswith("encoder.")]


def adabins_state_dict(checkpoint: Mapping[str, Any]) -> dict[str, Tensor]:
    """The model state dict of an AdaBins checkpoint (spec A.9), ready for ``AdaBins``.

    Accepts ``{"model": state_dict, ...}`` (AdaBins' ``model_io.save_checkpoint``) or a bare state
    dict; strips a leading ``module.`` (DDP) and applies the two legacy renames.
    """
    state = checkpoint.get("model", checkpoint)
    if not isinstance(state, Mapping):
        raise ValueError(f"an AdaBins checkpoint holds its weights under 'model', got "
                         f"{type(state).__name__}")
    out: dict[str, Tensor] = {}
    for key, value in state.items():
        name = key[len("module."):] if key.startswith("module.") else key
        for old, new in LEGACY_RENAMES:
            name = name.replace(old, new)
        out[name] = value
    return out


def load_adabins_checkpoint(model: AdaBins, path: str | Path) -> None:
    """Load a public AdaBins checkpoint (e.g. ``AdaBins_kitti.pt``) strictly into ``model``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"AdaBins checkpoint not found: {path}")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - re-raised with the file named
        raise ValueError(f"cannot read {path} as an AdaBins checkpoint: {error}") from error
    load_matching(model, adabins_state_dict(checkpoint), strict=True,
                  what=f"AdaBins checkpoint {path}")
