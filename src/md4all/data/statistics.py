"""Per-condition input statistics for md4all's time-dependent normalisation (spec §5.6)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import torch
from torch.utils.data import Dataset
from tqdm import tqdm

from md4all.data import keys
from md4all.data.mixing import translated_label
from md4all.data.transforms import to_tensor_image
from md4all.io import read_image

DAYTIME_GROUPS: dict[str, str] = {"day": "day", "night": "night"}


class RunningMoments:
    """Scalar mean and standard deviation over every pixel and channel seen (float64 sums)."""

    def __init__(self) -> None:
        self.n = 0
        self.total = 0.0
        self.total_sq = 0.0

    def add(self, image: torch.Tensor) -> None:
        x = image.double()
        self.n += x.numel()
        self.total += x.sum().item()
        self.total_sq += (x * x).sum().item()

    def result(self) -> tuple[float, float]:
        """``(mean, std)``; std with Bessel's correction, as ``torch.std``."""
        mean = self.total / self.n
        var = (self.total_sq - self.n * mean * mean) / max(self.n - 1, 1)
        return mean, max(var, 0.0) ** 0.5


def _group_of(condition: str, groups: Mapping[str, str]) -> str | None:
    return next((name for name, sub in groups.items() if sub in condition), None)


def normalization_stats(
    dataset: Dataset,
    groups: Mapping[str, str] = DAYTIME_GROUPS,
    translated: Sequence[str] = (),
    progress: bool = True,
) -> dict[str, dict[str, float]]:
    """Scalar mean/std of the clean key frames per condition group.

    Args:
        dataset: items in the batch contract (``IMAGE[0]`` in [0, 1], ``CONDITION``; for
            ``translated`` also ``DATAROOT`` and ``FILENAME``), e.g. a split of any md4all reader.
        groups: group name -> substring of the condition (default day / night, as the authors).
        translated: translation folders whose images are counted too, under their translated
            label (``night`` -> ``night-translated`` -> group night), for datasets whose real
            training frames are all easy.
        progress: show a progress bar.

    Returns:
        ``{group: {"mean", "std", "images"}}`` for every group that received images.
    """
    moments = {name: RunningMoments() for name in groups}
    counts = dict.fromkeys(groups, 0)

    def add(condition: str, image: torch.Tensor) -> None:
        group = _group_of(condition, groups)
        if group is not None:
            moments[group].add(image)
            counts[group] += 1

    items: Iterable = tqdm(dataset, desc="statistics", disable=not progress)  # type: ignore[arg-type]
    for item in items:
        add(item[keys.CONDITION], item[keys.IMAGE][0])
        for condition in translated:
            path = Path(item[keys.DATAROOT]) / "translated" / condition / item[keys.FILENAME][0]
            add(translated_label(condition), to_tensor_image(read_image(path)))
    return {
        name: {"mean": m.result()[0], "std": m.result()[1], "images": counts[name]}
        for name, m in moments.items() if counts[name]
    }
