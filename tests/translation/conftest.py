"""Fixtures of the translation tests: fixed unpaired image sets and a tiny trained ForkGAN."""

from __future__ import annotations

from pathlib import Path

import cv2
import lightning as L
import numpy as np
import pytest

from md4all.io import write_image_atomic
from md4all.translation.data import UnpairedDataModule
from md4all.translation.module import Translation

# A tiny ForkGAN that trains on 24-64 px images (the domain classifier needs >= 24 px here).
TINY = {"ngf": 8, "ndf": 8, "n_blocks": 3, "disc_layers": 2, "disc_scales": 1,
        "classifier_layers": 1, "pool_size": 4}


def write_domain(folder: Path, n: int, level: float, tint: tuple[float, float, float],
                 size: tuple[int, int], seed: int) -> list[Path]:
    """``n`` smooth random-texture PNGs of ``size`` (H, W) around brightness ``level``."""
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n):
        texture = cv2.resize(rng.random((8, 8, 3)), (size[1], size[0]),
                             interpolation=cv2.INTER_CUBIC)
        image = np.clip(level * (0.6 + 0.8 * texture) * np.asarray(tint), 0.0, 1.0)
        paths.append(folder / f"{i:02d}.png")
        write_image_atomic(paths[-1], (image * 255).astype(np.uint8))
    return paths


@pytest.fixture(scope="session")
def domains(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Fixed unpaired sets: 6 bright warm "day" and 6 dark blue "night" 32x32 images."""
    root = tmp_path_factory.mktemp("domains")
    write_domain(root / "day", 6, 0.6, (1.0, 0.95, 0.85), (32, 32), seed=0)
    write_domain(root / "night", 6, 0.2, (0.7, 0.8, 1.2), (32, 32), seed=1)
    return root / "day", root / "night"


@pytest.fixture(scope="session")
def tiny_checkpoint(domains: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A Lightning checkpoint of a tiny ForkGAN trained 2 steps (target night)."""
    run = tmp_path_factory.mktemp("tiny_forkgan")
    L.seed_everything(0)
    module = Translation(**TINY, target="night", n_epochs=1, n_epochs_decay=0)
    data = UnpairedDataModule(*domains, load_size=(32, 32), num_workers=0, batch_size=2,
                              preview_size=0, length=4)
    trainer = L.Trainer(max_epochs=1, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False,
                        default_root_dir=run)
    trainer.fit(module, data)
    path = run / "checkpoints" / "last.ckpt"
    trainer.save_checkpoint(path)
    return path
