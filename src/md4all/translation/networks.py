"""Networks of the day-to-adverse translators: ForkGAN and CycleGAN (spec Part B.1-B.3).

ForkGAN's generator (:class:`ForkGenerator`) is a shared encoder that forks into two decoders;
its sub-modules and their indices follow the md4all/port state-dict layout, so the authors'
released generator weights load strictly (spec B.1, §12.2)::

    model_enc.*   shared encoder, output [B,4·ngf,H/4,W/4] (the "percep" feature)
    model_dec.*   RECONSTRUCTION decoder (no noise)     <- naming trap (spec B.9.1)
    model_rec.*   TRANSLATION decoder (Gaussian noise)

``forward`` returns ``(feature, reconstruction, translation)`` in that order. With
``norm="none"`` (md4all's default) every generator conv except the reconstruction head is a
weight-demodulated conv without bias, stored as a 5-D ``(1,out,in,k,k)`` weight.

CycleGAN's generator (:class:`CycleGenerator`) is the classic ResNet generator (instance norm,
transposed-conv upsampling). Discriminators are 70x70 PatchGANs (:class:`NLayerDiscriminator`),
optionally multi-scale (:class:`MultiscaleDiscriminator`, pix2pixHD style, ForkGAN's ``ms3``),
and ForkGAN's :class:`DomainClassifier` reads encoder features.

Translation noise (spec Q17): the port adds N(0, 0.02²) in the translation decoder at every call,
also at inference. Here :class:`GaussianNoise` is active in training mode only, unless
``ForkGenerator.set_inference_noise(True)``; per-sample ``torch.Generator`` s make it reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from torch import Tensor, nn

NORMS = ("none", "instance", "batch")
ARCHITECTURES = ("forkgan", "cyclegan")


def norm_layer(norm: str, channels: int) -> nn.Module:
    """``none`` -> Identity (keeps the state-dict indices), ``instance`` -> InstanceNorm2d without
    affine or running stats, ``batch`` -> BatchNorm2d."""
    if norm == "none":
        return nn.Identity()
    if norm == "instance":
        return nn.InstanceNorm2d(channels, affine=False, track_running_stats=False)
    if norm == "batch":
        return nn.BatchNorm2d(channels)
    raise ValueError(f"norm must be one of {NORMS}, got {norm!r}")


class DemodulatedConv2d(nn.Module):
    """A bias-free conv whose output filters are scaled to unit L2 norm at every call.

    The weight is stored as ``(1, out, in, k, k)`` (the port's layout); the forward pass divides
    each filter ``w[o]`` by ``sqrt(sum(w[o]²) + eps)`` and convolves ``[B,in,H,W]`` -> ``[B,out,H',W']``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 padding: int = 0, dilation: int = 1, eps: float = 1e-8) -> None:
        super().__init__()
        self.weight = nn.Parameter(
            torch.empty(1, out_channels, in_channels, kernel_size, kernel_size))
        nn.init.normal_(self.weight, 0.0, 0.02)
        self.stride, self.padding, self.dilation, self.eps = stride, padding, dilation, eps

    def demodulated_weight(self) -> Tensor:
        """``[out,in,k,k]`` filters of unit L2 norm."""
        w = self.weight[0]
        return w * torch.rsqrt(w.pow(2).sum(dim=(1, 2, 3), keepdim=True) + self.eps)

    def forward(self, x: Tensor) -> Tensor:
        return F.conv2d(x, self.demodulated_weight(), None, self.stride, self.padding,
                        self.dilation)


def conv_factory(norm: str, demodulate: bool) -> Callable[..., nn.Module]:
    """The generator's conv: demodulated (norm none, ForkGAN) or plain with a bias only under
    instance norm (the pix2pix/CycleGAN rule)."""
    if demodulate:
        return DemodulatedConv2d

    def conv(in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
             padding: int = 0, dilation: int = 1) -> nn.Conv2d:
        return nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding, dilation,
                         bias=norm == "instance")

    return conv


class GaussianNoise(nn.Module):
    """Adds ``N(0, std²)`` to its input in training mode (and at inference if ``always``).

    ``generators`` (one ``torch.Generator`` per sample, set through
    :meth:`ForkGenerator.seeded_noise`) make the draws reproducible whatever the batch and device:
    the noise is drawn on the CPU and moved to the input's device.
    """

    def __init__(self, std: float = 0.02) -> None:
        super().__init__()
        self.std = std
        self.always = False
        self.generators: Sequence[torch.Generator] | None = None

    def forward(self, x: Tensor) -> Tensor:
        if self.std == 0 or not (self.training or self.always):
            return x
        if self.generators is None:
            return x + self.std * torch.randn_like(x)
        if len(self.generators) != x.shape[0]:
            raise ValueError(f"{len(self.generators)} noise generators for a batch of {x.shape[0]}")
        noise = torch.stack([torch.randn(x.shape[1:], generator=g) for g in self.generators])
        return x + self.std * noise.to(device=x.device, dtype=x.dtype)


class ResnetBlock(nn.Module):
    """``x + block(x)``; block = pad -> conv3 -> norm -> ReLU -> pad -> conv3 -> norm.

    ForkGAN (port): reflect pads (3, 1) with dilation 2 (the map grows by 2 px, then shrinks back);
    CycleGAN: reflect pads (1, 1), dilation 1. ``conv_block`` indices 1 and 5 hold the convs.
    """

    def __init__(self, channels: int, conv: Callable[..., nn.Module], norm: str,
                 dilation: int = 1, pads: tuple[int, int] = (1, 1)) -> None:
        super().__init__()
        self.conv_block = nn.Sequential(
            nn.ReflectionPad2d(pads[0]), conv(channels, channels, 3, dilation=dilation),
            norm_layer(norm, channels), nn.ReLU(True),
            nn.ReflectionPad2d(pads[1]), conv(channels, channels, 3, dilation=dilation),
            norm_layer(norm, channels),
        )

    def forward(self, x: Tensor) -> Tensor:
        return x + self.conv_block(x)


def _check_size(x: Tensor, multiple: int) -> None:
    if x.ndim != 4 or x.shape[-2] % multiple or x.shape[-1] % multiple:
        raise ValueError(f"expected [B,C,H,W] with H and W multiples of {multiple} (two stride-2 "
                         f"downsamplings and upsamplings), got {tuple(x.shape)}")


class ForkGenerator(nn.Module):
    """ForkGAN's generator ``[B,3,H,W] -> (feature [B,4ngf,H/4,W/4], rec [B,3,H,W], fake [B,3,H,W])``.

    Args:
        in_channels, out_channels: image channels.
        ngf: width of the first layer (64 in ForkGAN).
        n_blocks: residual blocks in total: ``ceil(n/2)`` in the encoder, the rest in each decoder.
        norm: ``none`` (demodulated convs, md4all's default), ``instance`` or ``batch``.
        noise_std: the translation decoder's Gaussian noise (0.02; 0 disables it).

    H and W must be multiples of 4. Outputs are in [-1, 1] (tanh).
    """

    def __init__(self, in_channels: int = 3, out_channels: int = 3, ngf: int = 64,
                 n_blocks: int = 9, norm: str = "none", noise_std: float = 0.02) -> None:
        super().__init__()
        if n_blocks < 2:
            raise ValueError(f"ForkGAN needs n_blocks >= 2 (encoder and decoders), got {n_blocks}")
        conv = conv_factory(norm, demodulate=norm == "none")
        n_enc = math.ceil(n_blocks / 2)
        n_dec = n_blocks - n_enc
        width = 4 * ngf

        def block() -> ResnetBlock:
            return ResnetBlock(width, conv, norm, dilation=2, pads=(3, 1))

        self.model_enc = nn.Sequential(
            nn.ReflectionPad2d(3), conv(in_channels, ngf, 7), norm_layer(norm, ngf), nn.ReLU(True),
            conv(ngf, 2 * ngf, 3, stride=2, padding=1), norm_layer(norm, 2 * ngf), nn.ReLU(True),
            conv(2 * ngf, width, 3, stride=2, padding=1), norm_layer(norm, width), nn.ReLU(True),
            *[block() for _ in range(n_enc)],
        )
        self.model_dec = nn.Sequential(  # reconstruction
            *[block() for _ in range(n_dec)], *self._upsampling(conv, norm, ngf),
            nn.ReflectionPad2d(3), nn.Conv2d(ngf, out_channels, 7), nn.Tanh(),
        )
        self.model_rec = nn.Sequential(  # translation
            GaussianNoise(noise_std), block(), GaussianNoise(noise_std),
            *[block() for _ in range(n_dec - 1)], *self._upsampling(conv, norm, ngf),
            nn.ReflectionPad2d(3), conv(ngf, out_channels, 7), nn.Tanh(),
        )

    @staticmethod
    def _upsampling(conv: Callable[..., nn.Module], norm: str, ngf: int) -> list[nn.Module]:
        layers: list[nn.Module] = []
        for mult in (4, 2):
            layers += [nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                       nn.ReflectionPad2d(1), conv(ngf * mult, ngf * mult // 2, 3),
                       norm_layer(norm, ngf * mult // 2), nn.ReLU(True)]
        return layers

    @property
    def reconstruction_decoder(self) -> nn.Sequential:
        return self.model_dec

    @property
    def translation_decoder(self) -> nn.Sequential:
        return self.model_rec

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        _check_size(x, 4)
        feature = self.model_enc(x)
        return feature, self.model_dec(feature), self.model_rec(feature)

    def translate(self, x: Tensor) -> Tensor:
        """Only the translation branch: ``[B,3,H,W]`` in [-1,1] -> ``[B,3,H,W]`` in [-1,1]."""
        _check_size(x, 4)
        return self.model_rec(self.model_enc(x))

    def noise_layers(self) -> Iterator[GaussianNoise]:
        return (m for m in self.modules() if isinstance(m, GaussianNoise))

    def set_inference_noise(self, enabled: bool) -> None:
        """Keep the translation noise on in eval mode (the authors' behaviour, spec Q17)."""
        for layer in self.noise_layers():
            layer.always = enabled

    @contextmanager
    def seeded_noise(self, generators: Sequence[torch.Generator] | None) -> Iterator[None]:
        """Within the block, sample ``i``'s noise is drawn from ``generators[i]``."""
        layers = list(self.noise_layers())
        for layer in layers:
            layer.generators = generators
        try:
            yield
        finally:
            for layer in layers:
                layer.generators = None


class CycleGenerator(nn.Module):
    """CycleGAN's ResNet generator ``[B,3,H,W] -> [B,3,H,W]`` (tanh, [-1,1]).

    c7s1-ngf, two stride-2 convs, ``n_blocks`` residual blocks, two stride-2 transposed convs,
    c7s1-3. H and W must be multiples of 4.
    """

    def __init__(self, in_channels: int = 3, out_channels: int = 3, ngf: int = 64,
                 n_blocks: int = 9, norm: str = "instance") -> None:
        super().__init__()
        conv = conv_factory(norm, demodulate=False)
        bias = norm == "instance"
        layers: list[nn.Module] = [nn.ReflectionPad2d(3), conv(in_channels, ngf, 7),
                                   norm_layer(norm, ngf), nn.ReLU(True)]
        for mult in (1, 2):
            layers += [conv(ngf * mult, ngf * mult * 2, 3, stride=2, padding=1),
                       norm_layer(norm, ngf * mult * 2), nn.ReLU(True)]
        layers += [ResnetBlock(4 * ngf, conv, norm) for _ in range(n_blocks)]
        for mult in (4, 2):
            layers += [nn.ConvTranspose2d(ngf * mult, ngf * mult // 2, 3, stride=2, padding=1,
                                          output_padding=1, bias=bias),
                       norm_layer(norm, ngf * mult // 2), nn.ReLU(True)]
        layers += [nn.ReflectionPad2d(3), nn.Conv2d(ngf, out_channels, 7), nn.Tanh()]
        self.model = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        _check_size(x, 4)
        return self.model(x)

    def translate(self, x: Tensor) -> Tensor:
        """``[B,3,H,W]`` in [-1,1] -> ``[B,3,H,W]`` in [-1,1]."""
        return self(x)


Generator = ForkGenerator | CycleGenerator


def build_generator(architecture: str = "forkgan", ngf: int = 64, n_blocks: int = 9,
                    norm: str = "none", noise_std: float = 0.02) -> Generator:
    """One generator of ``architecture`` (``forkgan`` or ``cyclegan``)."""
    if architecture == "forkgan":
        return ForkGenerator(ngf=ngf, n_blocks=n_blocks, norm=norm, noise_std=noise_std)
    if architecture == "cyclegan":
        return CycleGenerator(ngf=ngf, n_blocks=n_blocks, norm=norm)
    raise ValueError(f"architecture must be one of {ARCHITECTURES}, got {architecture!r}")


class NLayerDiscriminator(nn.Module):
    """PatchGAN ``[B,3,H,W] -> [B,1,h,w]`` logits (70x70 receptive field for ``n_layers=3``).

    Convs 4x4: stride 2 for the first ``n_layers``, then stride 1 twice; LeakyReLU 0.2. The middle
    convs carry a bias only under instance norm; they are never demodulated.
    """

    def __init__(self, in_channels: int = 3, ndf: int = 64, n_layers: int = 3,
                 norm: str = "none") -> None:
        super().__init__()
        bias = norm == "instance"
        layers: list[nn.Module] = [nn.Conv2d(in_channels, ndf, 4, 2, 1), nn.LeakyReLU(0.2, True)]
        mult = 1
        for n in range(1, n_layers + 1):
            previous, mult = mult, min(2**n, 8)
            stride = 2 if n < n_layers else 1
            layers += [nn.Conv2d(ndf * previous, ndf * mult, 4, stride, 1, bias=bias),
                       norm_layer(norm, ndf * mult), nn.LeakyReLU(0.2, True)]
        layers.append(nn.Conv2d(ndf * mult, 1, 4, 1, 1))
        self.model = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.model(x)


class MultiscaleDiscriminator(nn.Module):
    """``num_scales`` independent PatchGANs on the image and its 2x, 4x ... average-pooled
    versions (pix2pixHD; ForkGAN's ``ms3``). Returns a list of ``[B,1,h_s,w_s]`` maps, finest first.
    """

    def __init__(self, in_channels: int = 3, ndf: int = 64, n_layers: int = 3,
                 norm: str = "none", num_scales: int = 3) -> None:
        super().__init__()
        if num_scales < 1:
            raise ValueError(f"num_scales must be >= 1, got {num_scales}")
        self.scales = nn.ModuleList(
            NLayerDiscriminator(in_channels, ndf, n_layers, norm) for _ in range(num_scales))
        self.downsample = nn.AvgPool2d(3, stride=2, padding=1, count_include_pad=False)

    def forward(self, x: Tensor) -> list[Tensor]:
        outputs = []
        for i, net in enumerate(self.scales):
            if i:
                x = self.downsample(x)
            outputs.append(net(x))
        return outputs


class DomainClassifier(nn.Module):
    """ForkGAN's domain classifier on encoder features ``[B,4ngf,h,w] -> [B,w']`` logits.

    ``n_layers`` x (conv 3x3 stride 2 without padding, InstanceNorm, LeakyReLU 0.2) with widths
    4ngf, 2ngf, 2ngf, then a 1x1 conv to one channel, averaged over channel and height.
    """

    def __init__(self, ngf: int = 64, n_layers: int = 3) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels = 4 * ngf
        for n in range(n_layers):
            out = 4 * ngf if n == 0 else 2 * ngf
            layers += [nn.Conv2d(channels, out, 3, stride=2),
                       nn.InstanceNorm2d(out, affine=False, track_running_stats=False),
                       nn.LeakyReLU(0.2, True)]
            channels = out
        layers.append(nn.Conv2d(channels, 1, 1))
        self.model = nn.Sequential(*layers)

    def forward(self, feature: Tensor) -> Tensor:
        return self.model(feature).mean(dim=(1, 2))


def init_weights(net: nn.Module, gain: float = 0.02) -> nn.Module:
    """The pix2pix "normal" initialisation: conv/linear weights N(0, gain), zero biases,
    BatchNorm weights N(1, gain)."""
    for module in net.modules():
        name = type(module).__name__
        if ("Conv" in name or "Linear" in name) and getattr(module, "weight", None) is not None:
            nn.init.normal_(module.weight, 0.0, gain)
            if getattr(module, "bias", None) is not None:
                nn.init.zeros_(module.bias)
        elif "BatchNorm2d" in name:
            nn.init.normal_(module.weight, 1.0, gain)
            nn.init.zeros_(module.bias)
    return net


def count_parameters(net: nn.Module) -> int:
    """Number of parameters of ``net``."""
    return sum(p.numel() for p in net.parameters())
