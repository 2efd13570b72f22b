"""SamplePictures (md4all.methods.samples): the grids of a method's validation and test passes."""

from __future__ import annotations

from pathlib import Path

import cv2
import lightning as L
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from fixtures.known_methods import KnownDepth, content_depth
from md4all.data import keys
from md4all.methods.samples import COLUMNS, SamplePictures
from md4all.viz.colormap import colorize_disparity, colorize_sparse_depth
from md4all.viz.figures import depth_grid

CONDITIONS = ["night-rain", "day-clear", "night-rain", "night-rain", "day-clear", "day-rain"]
MAX_DEPTH = 20.0


def items() -> list[dict]:
    gen = torch.Generator().manual_seed(0)
    out = []
    for condition in CONDITIONS:
        gt = torch.rand(1, 8, 12, generator=gen) * 15 + 1
        gt[:, ::2] = 0.0  # sparse: no measurement on every other row
        out.append({keys.IMAGE: {0: torch.rand(3, 8, 12, generator=gen)},
                    keys.CONDITION: condition, keys.DEPTH_GT: gt})
    return out


def run(tmp_path: Path, callback: SamplePictures, stage: str = "validate") -> None:
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False, enable_checkpointing=False,
                        default_root_dir=tmp_path, callbacks=[callback])
    method = KnownDepth(content_depth, eval_max_depth=MAX_DEPTH)
    getattr(trainer, stage)(method, dataloaders=DataLoader(items(), batch_size=2), verbose=False)


def read_rgb(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1]


def test_the_grid_holds_the_first_images_of_each_condition(tmp_path: Path) -> None:
    run(tmp_path, SamplePictures(images_per_condition=2))
    out = tmp_path / "samples" / "val_step000000.png"
    data = items()
    rows, labels = [], []
    for index in (1, 4, 5, 0, 2):  # by condition: day-clear, day-rain, night-rain (first two)
        image = data[index][keys.IMAGE][0]
        rgb = (image.permute(1, 2, 0) * 255).byte().numpy()
        disp = 1.0 / (1.0 + 10.0 * image[0].numpy())
        rows.append([rgb, colorize_disparity(disp),
                     colorize_sparse_depth(data[index][keys.DEPTH_GT][0].numpy(), MAX_DEPTH)])
        labels.append(data[index][keys.CONDITION])
    expected = depth_grid(rows, row_labels=labels, col_labels=COLUMNS)
    np.testing.assert_array_equal(read_rgb(out), expected)


def test_test_pass_and_no_pictures(tmp_path: Path) -> None:
    run(tmp_path / "one", SamplePictures(images_per_condition=1), stage="test")
    written = [p.name for p in (tmp_path / "one" / "samples").iterdir()]
    assert written == ["test_step000000.png"]
    assert read_rgb(tmp_path / "one" / "samples" / written[0]).shape[0] > 3 * 8  # 3 conditions
    run(tmp_path / "none", SamplePictures(images_per_condition=0))
    assert not (tmp_path / "none" / "samples").exists()
    with pytest.raises(ValueError, match="images_per_condition"):
        SamplePictures(images_per_condition=-1)


def test_an_existing_picture_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "samples" / "val_step000000.png"
    out.parent.mkdir(parents=True)
    out.write_bytes(b"earlier")
    run(tmp_path, SamplePictures())
    assert out.read_bytes() == b"earlier"


def test_only_depth_methods_are_drawn(tmp_path: Path) -> None:
    class Plain(L.LightningModule):
        def test_step(self, batch, batch_idx):  # noqa: ANN001, ANN202
            return None

    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path,
                        callbacks=[SamplePictures()])
    with pytest.raises(TypeError, match="DepthMethod"):
        trainer.test(Plain(), dataloaders=DataLoader(items(), batch_size=2), verbose=False)
