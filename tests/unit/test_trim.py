"""md4all.trim: convolutions trimmed to the taps that meet their input."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from md4all.models.normalization import InputNormalizer
from md4all.models.pose import PoseDecoder, PoseNet
from md4all.models.resnet import ResNetEncoder
from md4all.temporal import FrozenPose
from md4all.trim import trim_padding_taps, used_taps


def _taps_by_brute_force(size: int, kernel: int, stride: int, padding: int) -> set[int]:
    """The taps that multiply a non-padding input: an input of ones, a one-hot kernel each."""
    used = set()
    for tap in range(kernel):
        weight = torch.zeros(1, 1, kernel, 1, dtype=torch.float64)
        weight[0, 0, tap] = 1.0
        ones = torch.ones(1, 1, size, 1, dtype=torch.float64)
        if nn.functional.conv2d(ones, weight, stride=(stride, 1), padding=(padding, 0)).any():
            used.add(tap)
    return used


@pytest.mark.parametrize(("size", "kernel", "stride", "padding"), [
    (size, *conv) for size in (1, 2, 3, 5, 8)
    for conv in ((3, 1, 1), (3, 2, 1), (7, 2, 3), (1, 1, 0), (5, 1, 2), (3, 1, 0))
    if size + 2 * conv[2] >= conv[0]])  # an output exists
def test_used_taps_match_a_brute_force_count(size, kernel, stride, padding) -> None:
    first, last = used_taps(size, kernel, stride, padding)
    assert set(range(first, last + 1)) == _taps_by_brute_force(size, kernel, stride, padding)


class _Tower(nn.Module):
    """Strided convolutions down to 1x1 maps, a residual add, a pose-decoder-like head."""

    def __init__(self) -> None:
        super().__init__()
        self.stem = nn.Conv2d(3, 8, 7, stride=2, padding=3)
        self.down = nn.Sequential(nn.Conv2d(8, 16, 3, stride=2, padding=1), nn.ReLU(),
                                  nn.Conv2d(16, 16, 3, stride=2, padding=1))
        self.side = nn.Conv2d(16, 16, 3, padding=1, bias=False)
        self.head = nn.ModuleList([nn.Conv2d(16, 16, 3, padding=1), nn.Conv2d(16, 4, 1)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.down(torch.relu(self.stem(x)))
        x = x + self.side(x)
        for conv in self.head:
            x = conv(x)
        return x.mean(dim=(2, 3))


@pytest.mark.parametrize("size", [(8, 8), (16, 8), (8, 24), (5, 7), (64, 32)])
def test_a_trimmed_net_computes_the_same_at_its_size(size) -> None:
    torch.manual_seed(0)
    net = _Tower().double().eval()
    x = torch.rand(2, 3, *size, dtype=torch.float64)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    trimmed = trim_padding_taps(net, x)
    torch.testing.assert_close(trimmed(x), net(x), rtol=1e-12, atol=1e-12)
    assert all(torch.equal(before[k], v) for k, v in net.state_dict().items())  # unchanged
    if size == (8, 8):  # the last three convolutions see 1x1 maps: their centre tap only
        assert trimmed.side.kernel_size == (1, 1) and trimmed.side.padding == (0, 0)
        assert trimmed.head[0].kernel_size == (1, 1)
        assert trimmed.down[2].kernel_size == (2, 2)  # a 2x2 input, stride 2: taps 1..2
        torch.testing.assert_close(trimmed.side.weight, net.side.weight[:, :, 1:2, 1:2])
    if size == (64, 32):  # maps of 4x2 and more: only the 2-wide ones lose a column
        assert trimmed.stem.kernel_size == (7, 7) and trimmed.side.kernel_size == (3, 3)


def test_what_is_kept_whole() -> None:
    x = torch.rand(1, 4, 1, 1)
    # zero padding would keep taps 1..2 of these (a 2x2 input, stride 2); reflection reads all
    reflect = nn.Conv2d(4, 4, 3, stride=2, padding=1, padding_mode="reflect")
    assert trim_padding_taps(nn.Conv2d(4, 4, 3, stride=2, padding=1), x.expand(1, 4, 2, 2)
                             ).kernel_size == (2, 2)
    assert trim_padding_taps(reflect, x.expand(1, 4, 2, 2)).kernel_size == (3, 3)
    dilated = nn.Conv2d(4, 4, 3, padding=2, dilation=2)
    assert trim_padding_taps(dilated, x).kernel_size == (3, 3)

    class Twice(nn.Module):  # one convolution at two input sizes
        def __init__(self) -> None:
            super().__init__()
            self.conv = nn.Conv2d(4, 4, 3, padding=1)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.conv(x).sum() + self.conv(torch.rand(1, 4, 6, 6)).sum()

    assert trim_padding_taps(Twice(), x).conv.kernel_size == (3, 3)
    conv = nn.Conv2d(4, 4, 3, padding=1)  # a module that is itself a convolution
    trimmed = trim_padding_taps(conv, x)
    assert trimmed is not conv and trimmed.kernel_size == (1, 1)
    torch.testing.assert_close(trimmed(x), conv(x))


def test_frozen_pose_of_a_resnet18_pose_net_is_the_eager_pose_at_each_size() -> None:
    torch.manual_seed(0)
    encoder = ResNetEncoder(18, num_input_images=2)
    net = PoseNet(encoder, PoseDecoder(encoder.num_ch_enc), InputNormalizer("dataset")).eval()
    for module in net.modules():  # non-trivial batch norm statistics (folded by the freeze)
        if isinstance(module, nn.BatchNorm2d):
            module.running_mean.uniform_(-0.1, 0.1)
            module.running_var.uniform_(0.5, 1.5)
    frozen = FrozenPose(net, "day")
    for size in ((16, 32), (48, 80)):
        earlier, later = torch.rand(1, 3, *size), torch.rand(1, 3, *size)
        with torch.no_grad():
            eager = net(earlier, later, ["day"])
        torch.testing.assert_close(frozen(earlier, later), eager, rtol=1e-4, atol=1e-5)
    weights = sum(p.numel() for p in net.parameters())
    small = torch.rand(1, 3, 16, 32)
    trimmed = sum(p.numel() for p in trim_padding_taps(net, small, small, ["day"]).parameters())
    assert trimmed < 0.35 * weights  # layer4 and the decoder on 1x1 maps: centre taps only
