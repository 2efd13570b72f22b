"""Per-condition normalisation statistics and the ``stats`` command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from md4all.data import keys
from md4all.data.__main__ import main as data_main
from md4all.data.statistics import RunningMoments, normalization_stats
from md4all.io import write_image_atomic


def test_running_moments_equal_torch() -> None:
    g = torch.Generator().manual_seed(0)
    images = [torch.rand(3, 5, 7, generator=g) for _ in range(4)]
    moments = RunningMoments()
    for image in images:
        moments.add(image)
    everything = torch.stack(images).double()
    mean, std = moments.result()
    assert mean == pytest.approx(everything.mean().item(), abs=1e-12)
    assert std == pytest.approx(everything.std().item(), abs=1e-12)


def test_groups_and_translated_images(tmp_path: Path) -> None:
    write_image_atomic(tmp_path / "translated" / "night" / "a.jpg",
                       np.full((4, 4, 3), 51, np.uint8))
    items = [
        {keys.IMAGE: {0: torch.full((3, 4, 4), 0.8)}, keys.CONDITION: "day-clear",
         keys.DATAROOT: str(tmp_path), keys.FILENAME: {0: "a.jpg"}},
        {keys.IMAGE: {0: torch.full((3, 4, 4), 0.1)}, keys.CONDITION: "night-rain",
         keys.DATAROOT: str(tmp_path), keys.FILENAME: {0: "a.jpg"}},
    ]
    plain = normalization_stats(items, progress=False)
    assert plain["day"]["mean"] == pytest.approx(0.8) and plain["day"]["std"] == pytest.approx(0)
    assert plain["night"]["mean"] == pytest.approx(0.1) and plain["night"]["images"] == 1
    with_translated = normalization_stats(items, translated=["night"], progress=False)
    assert with_translated["night"]["images"] == 3  # the real one + two translations
    assert with_translated["night"]["mean"] == pytest.approx((0.1 + 0.2 + 0.2) / 3, abs=1e-6)


def test_stats_command_on_the_tiny_world(tiny_world: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "stats.json"
    code = data_main(["stats", "dataset=synthetic", "dataset.world.preset=tiny",
                      f"paths.data_dir={tiny_world.parents[1]}",
                      f"paths.cache_dir={tmp_path / 'cache'}", "--conditions", "day-clear",
                      "night-clear", "night-rain", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "model.normalizer.day_stats=[" in printed and "model.normalizer.night_stats=[" in printed
    import json

    stats = json.loads(out.read_text())
    assert stats["night"]["mean"] < 0.5 * stats["day"]["mean"]
