"""md4all-DD's day-distillation loss: the student's relative error to a teacher (spec §8.5)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

SPACES = ("disparity", "depth")


class DistillationLoss(nn.Module):
    """``(1/S) * sum_s mean(|x_s - y_s| / x_s)`` over the chosen decoder scales.

    ``x`` is the student and ``y`` the teacher, each scale at its native resolution, with no
    masking; the student is the denominator.

    Args:
        space: ``"disparity"`` applies the formula to the scaled disparities themselves (the
            authors' code, spec §8.5 / Q4); ``"depth"`` applies it to the depths ``1/x``, ``1/y``
            (the paper's Eq. 1).
        scales: indices into the per-scale lists that enter the mean; None = every given scale.

    The teacher targets are detached inside, so gradients only ever reach the student.
    """

    def __init__(self, space: str = "disparity", scales: Sequence[int] | None = None) -> None:
        super().__init__()
        if space not in SPACES:
            raise ValueError(f"distillation space must be one of {SPACES}, got {space!r}")
        if scales is not None:
            scales = [int(s) for s in scales]
            if not scales or min(scales) < 0 or len(set(scales)) != len(scales):
                raise ValueError(f"scales must be distinct indices >= 0, got {scales}")
        self.space = space
        self.scales = scales

    def extra_repr(self) -> str:
        return f"space={self.space!r}, scales={self.scales}"

    def _selected(self, count: int) -> list[int]:
        if self.scales is None:
            return list(range(count))
        if max(self.scales) >= count:
            raise ValueError(f"scales {self.scales} asked for, but only {count} scales were given")
        return self.scales

    def forward(self, student: Sequence[Tensor], teacher: Sequence[Tensor]) -> Tensor:
        """Per scale s, ``student[s]`` and ``teacher[s]`` are scaled disparities ``[B,1,h_s,w_s]``
        (positive) of the same shape -> scalar tensor ``[]``."""
        if len(student) != len(teacher) or not student:
            raise ValueError(
                f"need the same non-zero number of scales, got {len(student)} student and "
                f"{len(teacher)} teacher disparities"
            )
        terms = []
        for s in self._selected(len(student)):
            x, y = student[s], teacher[s].detach()
            if x.shape != y.shape:
                raise ValueError(
                    f"scale {s}: student {list(x.shape)} and teacher {list(y.shape)} differ"
                )
            if self.space == "depth":
                x, y = 1.0 / x, 1.0 / y
            terms.append(((x - y).abs() / x).mean())
        return torch.stack(terms).mean()
