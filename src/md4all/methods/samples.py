"""Sample pictures of a depth method's validation and test passes (a Lightning callback)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from typing_extensions import override

from md4all.data import keys
from md4all.methods.base import DepthMethod
from md4all.viz.colormap import colorize_disparity, colorize_sparse_depth
from md4all.viz.figures import save_depth_grid

COLUMNS = ["input", "prediction", "LiDAR GT"]


class SamplePictures(L.Callback):
    """After each validation and test pass, a grid of the first ``images_per_condition`` clean
    key frames of every condition: input | predicted disparity | LiDAR GT.

    The prediction is the method's :meth:`~md4all.methods.base.DepthMethod.predict_depth`
    (coloured as disparity), the GT is coloured up to the method's ``eval_max_depth``. Rows are
    sorted by condition. Written by rank 0 to
    ``<default_root_dir>/samples/{val,test}_step{global_step:06d}.png``; an existing file is kept
    (the sanity check and the first validation can share a step).

    Args:
        images_per_condition: rows per condition; 0 writes nothing.
    """

    def __init__(self, images_per_condition: int = 2) -> None:
        if images_per_condition < 0:
            raise ValueError(f"images_per_condition must be >= 0, got {images_per_condition}")
        self.images_per_condition = images_per_condition
        #: condition -> rows of (RGB uint8 [H,W,3], disparity [H,W], GT [Hg,Wg])
        self._rows: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}

    def collect(self, method: DepthMethod, batch: dict[str, Any]) -> None:
        """Keep the samples of ``batch`` whose condition still lacks rows (one forward pass of
        the batch when any does)."""
        conditions = list(batch[keys.CONDITION])
        counts = {c: len(rows) for c, rows in self._rows.items()}
        picked = []
        for i, condition in enumerate(conditions):
            if counts.get(condition, 0) < self.images_per_condition:
                counts[condition] = counts.get(condition, 0) + 1
                picked.append(i)
        if not picked:
            return
        with torch.no_grad():
            disp = 1.0 / method.predict_depth(batch)
        image, gt = batch[keys.IMAGE][0], batch[keys.DEPTH_GT]
        for i in picked:
            rgb = (image[i].permute(1, 2, 0).clamp(0, 1) * 255).byte().cpu().numpy()
            self._rows.setdefault(conditions[i], []).append(
                (rgb, disp[i, 0].float().cpu().numpy(), gt[i, 0].cpu().numpy()))

    def write(self, trainer: L.Trainer, method: DepthMethod, stage: str) -> Path | None:
        """Write (rank 0) and forget the collected rows -> the picture, if one was written."""
        rows, self._rows = self._rows, {}
        if not rows or not trainer.is_global_zero:
            return None
        out = Path(trainer.default_root_dir) / "samples" / f"{stage}_step{trainer.global_step:06d}.png"
        if out.exists():
            return None
        max_depth = float(method.eval_max_depth)
        panels, labels = [], []
        for condition in sorted(rows):
            for rgb, disp, gt in rows[condition]:
                panels.append([rgb, colorize_disparity(disp), colorize_sparse_depth(gt, max_depth)])
                labels.append(condition)
        save_depth_grid(out, panels, row_labels=labels, col_labels=COLUMNS)
        return out

    @override
    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if not isinstance(pl_module, DepthMethod):
            raise TypeError(f"SamplePictures draws a DepthMethod's predictions, got a "
                            f"{type(pl_module).__name__} (drop callbacks.samples)")

    @override
    def on_validation_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule,
                                outputs: Any, batch: Any, batch_idx: int,
                                dataloader_idx: int = 0) -> None:
        self.collect(pl_module, batch)

    @override
    def on_test_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any,
                          batch: Any, batch_idx: int, dataloader_idx: int = 0) -> None:
        self.collect(pl_module, batch)

    @override
    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.write(trainer, pl_module, "val")

    @override
    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.write(trainer, pl_module, "test")
