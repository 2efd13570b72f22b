"""Input normalisation of the depth and pose networks (spec §5.6, authors' NormalizeDynamic)."""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Real

import torch
from torch import Tensor, nn

MODES = ("dataset", "daytime", "image", "batch", "none")
Stats = tuple[tuple[float, float, float], tuple[float, float, float]]
_EPS = 1e-6  # floor on the std of the "image"/"batch" modes (only matters for constant images)


def _parse_stats(stats: Sequence, name: str) -> Stats:
    """``(m, s)`` or ``((m,m,m), (s,s,s))`` -> per-channel ``(mean3, std3)``."""
    if len(stats) != 2:
        raise ValueError(f"{name} must be (mean, std), got {stats}")
    parsed = []
    for value in stats:
        triple = (value,) * 3 if isinstance(value, Real) else tuple(value)
        if len(triple) != 3 or not all(isinstance(v, Real) for v in triple):
            raise ValueError(f"{name} entries must be a number or 3 numbers, got {stats}")
        parsed.append(tuple(float(v) for v in triple))
    if min(parsed[1]) <= 0:
        raise ValueError(f"{name} std must be positive, got {stats}")
    return parsed[0], parsed[1]


class InputNormalizer(nn.Module):
    """Normalise RGB inputs ``[B,3,H,W] -> [B,3,H,W]``; it holds no parameters or buffers.

    Modes:
        "dataset": ``(x - mean) / std`` with ``dataset_stats`` for every sample.
        "daytime": per sample, ``day_stats`` if its condition contains "day", else
            ``night_stats`` if it contains "night" (e.g. "night-translated"), else the sample is
            left unnormalised, as in the authors' code (an unknown condition passes silently).
        "image": per-image z-score, one scalar mean and unbiased std over ``[3,H,W]``.
        "batch": the authors' "Image" mode, one scalar mean and unbiased std over the whole batch
            tensor, so samples influence each other (their test_simple configs use batch 1).
        "none": identity.

    Stats are ``(mean, std)`` scalars broadcast over RGB or ``((m,m,m), (s,s,s))`` per channel.
    The z-score modes floor the std at 1e-6 so a constant image does not give NaN.
    """

    def __init__(
        self,
        mode: str = "dataset",
        dataset_stats: Sequence = (0.45, 0.225),
        day_stats: Sequence = (0.4130, 0.2093),
        night_stats: Sequence = (0.1652, 0.1728),
    ) -> None:
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"normalisation mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.dataset_stats = _parse_stats(dataset_stats, "dataset_stats")
        self.day_stats = _parse_stats(day_stats, "day_stats")
        self.night_stats = _parse_stats(night_stats, "night_stats")

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}"

    def forward(self, x: Tensor, conditions: Sequence[str]) -> Tensor:
        """``x [B,3,H,W]``; ``conditions``: one condition string per sample (used by "daytime")."""
        if x.dim() != 4 or x.shape[1] != 3:
            raise ValueError(f"InputNormalizer expects [B,3,H,W], got {list(x.shape)}")
        if self.mode == "none":
            return x
        if self.mode == "dataset":
            mean, std = (x.new_tensor(v).view(1, 3, 1, 1) for v in self.dataset_stats)
            return (x - mean) / std
        if self.mode == "daytime":
            mean, std = self._daytime_stats(x, conditions)
            return (x - mean) / std
        if self.mode == "image":
            mean = x.mean(dim=(1, 2, 3), keepdim=True)
            std = x.std(dim=(1, 2, 3), keepdim=True)
            return (x - mean) / std.clamp_min(_EPS)
        return (x - x.mean()) / x.std().clamp_min(_EPS)

    def _daytime_stats(self, x: Tensor, conditions: Sequence[str]) -> tuple[Tensor, Tensor]:
        """Per-sample ``mean, std`` ``[B,3,1,1]`` chosen from each condition string."""
        if len(conditions) != x.shape[0]:
            raise ValueError(
                f"daytime normalisation needs one condition per sample: got {len(conditions)} "
                f"conditions for a batch of {x.shape[0]}"
            )
        identity = ((0.0,) * 3, (1.0,) * 3)
        chosen = [
            self.day_stats if "day" in c else self.night_stats if "night" in c else identity
            for c in conditions
        ]
        mean = torch.tensor([m for m, _ in chosen], dtype=x.dtype, device=x.device)
        std = torch.tensor([s for _, s in chosen], dtype=x.dtype, device=x.device)
        return mean.view(-1, 3, 1, 1), std.view(-1, 3, 1, 1)
