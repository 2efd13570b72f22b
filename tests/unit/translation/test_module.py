"""The Translation LightningModule: optimisers, schedule, and that a few steps learn."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch

from fixtures.translation import TINY
from md4all.translation.data import UnpairedDataModule
from md4all.translation.module import Translation, linear_decay


class LossRecorder(L.Callback):
    def __init__(self) -> None:
        self.history: list[dict[str, float]] = []

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, *args) -> None:
        self.history.append(dict(pl_module.last_losses))


def fit(domains: tuple[Path, Path], steps: int, size: int, **module_args) -> list[dict[str, float]]:
    """Train ``steps`` iterations (batch 2, fixed pairs, no flips) and return the loss history."""
    L.seed_everything(0)
    module = Translation(**{**TINY, "n_epochs": 100, "n_epochs_decay": 0, **module_args})
    data = UnpairedDataModule(*domains, load_size=(size, size), flip=False, serial_batches=True,
                              length=2 * steps, batch_size=2, num_workers=0, preview_size=0)
    recorder = LossRecorder()
    trainer = L.Trainer(max_epochs=1, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False,
                        callbacks=[recorder])
    trainer.fit(module, data)
    assert len(recorder.history) == steps
    return recorder.history


def drop(history: list[dict[str, float]], key: str, n: int = 3) -> float:
    """Mean of the last ``n`` values over the mean of the first ``n``."""
    return float(np.mean([h[key] for h in history[-n:]]) / np.mean([h[key] for h in history[:n]]))


def test_forkgan_lowers_cycle_and_reconstruction_losses(domains: tuple[Path, Path]) -> None:
    history = fit(domains, steps=12, size=24)
    assert drop(history, "train/G/cycle_l1") < 0.75
    assert drop(history, "train/G/rec_l1") < 0.6
    assert all(np.isfinite(v) for h in history for v in h.values())


@pytest.mark.slow
def test_forkgan_learns_clearly_in_thirty_steps(domains: tuple[Path, Path]) -> None:
    history = fit(domains, steps=30, size=32)
    assert drop(history, "train/G/cycle_l1") < 0.6
    assert drop(history, "train/G/rec_l1") < 0.5


def test_cyclegan_lowers_the_cycle_loss(domains: tuple[Path, Path]) -> None:
    history = fit(domains, steps=10, size=24, architecture="cyclegan", norm="instance",
                  n_blocks=2, lambda_identity=0.5, eps=1e-8)
    assert drop(history, "train/G/cycle_l1") < 0.7
    assert "train/G/identity" in history[0] and "train/G/rec_l1" not in history[0]


class TestOptimisation:
    def test_forkgan_has_five_adams_with_the_ports_settings(self) -> None:
        module = Translation(**TINY)
        optimizers, schedulers = module.configure_optimizers()
        assert module.optimizer_names() == ["generators", "translation", "reconstruction",
                                            "refinement", "classifier"]
        assert len(optimizers) == len(schedulers) == 5
        for opt in optimizers:
            group = opt.param_groups[0]
            assert group["lr"] == 2e-4 and group["betas"] == (0.5, 0.999) and group["eps"] == 1e-4
        owned = [sum(p.numel() for g in o.param_groups for p in g["params"]) for o in optimizers]
        assert sum(owned) == sum(p.numel() for p in module.parameters())  # each net once
        assert sorted(module.discriminators) == ["rec_a", "rec_b", "refine_a", "refine_b",
                                                 "trans_a", "trans_b"]

    def test_cyclegan_has_a_generator_and_a_discriminator_optimiser(self) -> None:
        module = Translation(**{**TINY, "architecture": "cyclegan", "norm": "instance"})
        assert module.optimizer_names() == ["generators", "translation"]
        assert module.classifier is None and sorted(module.discriminators) == ["trans_a", "trans_b"]

    def test_linear_decay(self) -> None:
        factor = linear_decay(100, 100)
        assert [factor(e) for e in (0, 99)] == [1.0, 1.0]
        assert factor(100) == pytest.approx(1 - 1 / 101)
        assert factor(199) == pytest.approx(1 / 101)  # the last epoch still learns

    def test_unknown_architecture(self) -> None:
        with pytest.raises(ValueError, match="architecture"):
            Translation(architecture="unit")


def test_preview_rows_are_eval_mode_and_deterministic() -> None:
    torch.manual_seed(0)
    module = Translation(**TINY)
    images = {"a": torch.rand(2, 3, 24, 24) * 2 - 1, "b": torch.rand(1, 3, 24, 24) * 2 - 1}
    rows, labels, columns = module.preview_rows(images)
    assert labels == ["A0", "A1", "B0"] and len(columns) == 4
    assert all(panel.shape == (24, 24, 3) and panel.dtype == np.uint8 for r in rows for panel in r)
    again, _, _ = module.preview_rows(images)
    assert all(np.array_equal(x, y) for r, s in zip(rows, again, strict=True)
               for x, y in zip(r, s, strict=True))
    assert module.training
