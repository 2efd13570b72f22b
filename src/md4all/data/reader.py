"""What every dataset reader shares: its items are a list of sample records, each with a condition."""

from __future__ import annotations

from typing import Any

import torch


class SampleListReader(torch.utils.data.Dataset):
    """Base of the dataset readers (nuScenes, RobotCar, DENSE): ``self.samples`` holds one record
    per item (a dict with at least ``condition``), built by the subclass's indexing."""

    samples: list[dict[str, Any]]

    def __len__(self) -> int:
        return len(self.samples)

    def conditions_of_items(self) -> list[str]:
        """The condition of every item, in index order (no file access)."""
        return [sample["condition"] for sample in self.samples]
