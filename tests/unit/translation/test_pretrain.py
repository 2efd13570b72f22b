"""Translation pre-training (md4all.translation.train with ``pretrain.*``): the stage order,
the pre-trained weights carried into the fine-tuning, resume at and around the stage boundary,
and the errors. Pre-training reads Boreas lists (day-clear / snow), fine-tuning the day / night
fixture folders; a tiny ForkGAN of 2 batches an epoch."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import pytest
import torch
from hydra.utils import instantiate

from fixtures.boreas import write_boreas
from fixtures.translation import translation_config
from md4all.translation.boreas import domain_lists, read_tags, write_lists
from md4all.translation.module import STAGE_KEY
from md4all.translation.train import PRETRAINED, train_translation


def load(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def samples(run: Path) -> list[str]:
    folder = run / "samples"
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


@pytest.fixture(scope="module")
def lists(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("boreas")
    tags = write_boreas(root)
    return write_lists(domain_lists(root, read_tags(tags)), root / "lists")


def config(domains: tuple[Path, Path], lists: dict[str, Path], run: Path, *overrides: str):
    """Pre-training 1 + 1 epochs on the Boreas lists, fine-tuning 1 + 1 on ``domains``;
    checkpoints every epoch."""
    return translation_config(
        domains, run, f"pretrain.domain_a={lists['day-clear']}",
        f"pretrain.domain_b={lists['snow']}", "pretrain.length=4", "pretrain.n_epochs=1",
        "pretrain.n_epochs_decay=1", "callbacks.checkpoint.every_n_epochs=1", *overrides)


@pytest.fixture(scope="module")
def two_stage(domains: tuple[Path, Path], lists: dict[str, Path],
              tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("pretrain") / "run"
    trainer = train_translation(config(domains, lists, run))
    assert trainer.current_epoch == 2  # the fine-tuning's own 1 + 1 epochs
    return run


def test_stage_order_and_files(two_stage: Path) -> None:
    pre = two_stage / "pretrain"
    assert samples(pre) == ["epoch0000.png", "epoch0001.png"]
    assert samples(two_stage) == ["epoch0000.png", "epoch0001.png"]
    assert (pre / "logs" / "metrics.csv").is_file()
    assert (two_stage / "logs" / "metrics.csv").is_file()
    boundary = load(pre / "checkpoints" / PRETRAINED)
    assert boundary[STAGE_KEY] == "pretrain" and boundary["epoch"] == 2  # saved after the fit
    final = load(two_stage / "checkpoints" / "last.ckpt")
    assert final[STAGE_KEY] == "train" and final["epoch"] == 1
    # the pre-training finished before the fine-tuning began
    assert (pre / "checkpoints" / PRETRAINED).stat().st_mtime <= (
        two_stage / "checkpoints" / "epoch000.ckpt").stat().st_mtime
    # the pre-training's schedule decayed to 0; the fine-tuning starts its own at lr > 0
    assert boundary["lr_schedulers"][0]["_last_lr"][0] == 0.0
    first = load(two_stage / "checkpoints" / "epoch000.ckpt")
    assert first["lr_schedulers"][0]["_last_lr"][0] > 0.0


def test_fine_tuning_starts_from_the_pretrained_weights(two_stage: Path,
                                                         domains: tuple[Path, Path],
                                                         lists: dict[str, Path]) -> None:
    """Resume from the boundary file: nothing left to pre-train, and with no fine-tuning step the
    fine-tuned module holds exactly the pre-trained weights (fresh optimisers)."""
    boundary = two_stage / "pretrain" / "checkpoints" / PRETRAINED
    run = two_stage.parent / "from_boundary"
    trainer = train_translation(config(domains, lists, run, f"ckpt_path={boundary}",
                                       "trainer.max_steps=0"))
    assert samples(run / "pretrain") == [] and trainer.global_step == 0
    expected = load(boundary)["state_dict"]
    weights = trainer.lightning_module.state_dict()
    assert weights.keys() == expected.keys()
    for name, value in expected.items():
        assert torch.equal(weights[name], value), name
    L.seed_everything(42)  # the run's seed: a fresh module is not what the fine-tuning got
    fresh = instantiate(translation_config(domains, run.parent / "unused").translator.module)
    assert any(not torch.equal(value, expected[name])
               for name, value in fresh.state_dict().items())


def test_resume_inside_the_pretraining(two_stage: Path, domains: tuple[Path, Path],
                                       lists: dict[str, Path]) -> None:
    """A kill after pre-training epoch 0: the resume runs pre-training epoch 1, then fine-tunes."""
    run = two_stage.parent / "resumed_pretrain"
    trainer = train_translation(config(
        domains, lists, run, f"ckpt_path={two_stage / 'pretrain' / 'checkpoints' / 'epoch000.ckpt'}"))
    assert samples(run / "pretrain") == ["epoch0001.png"]
    assert samples(run) == ["epoch0000.png", "epoch0001.png"]
    assert trainer.current_epoch == 2


def test_resume_of_the_fine_tuning_skips_the_pretraining(two_stage: Path,
                                                         domains: tuple[Path, Path],
                                                         lists: dict[str, Path]) -> None:
    run = two_stage.parent / "resumed_finetune"
    train_translation(config(domains, lists, run,
                             f"ckpt_path={two_stage / 'checkpoints' / 'epoch000.ckpt'}"))
    assert not (run / "pretrain").exists()
    assert samples(run) == ["epoch0001.png"]


def test_errors_before_a_run_folder_exists(two_stage: Path, domains: tuple[Path, Path],
                                           lists: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="pretrain.domain_b=.*no such folder"):
        train_translation(config(domains, lists, tmp_path / "a",
                                 f"pretrain.domain_b={tmp_path}/boreas_snow"))
    with pytest.raises(ValueError, match="must be set together"):
        train_translation(translation_config(domains, tmp_path / "b",
                                             f"pretrain.domain_a={lists['day-clear']}"))
    with pytest.raises(ValueError, match="is a pre-training checkpoint: set pretrain.domain_a"):
        train_translation(translation_config(
            domains, tmp_path / "c",
            f"ckpt_path={two_stage / 'pretrain' / 'checkpoints' / PRETRAINED}"))
    assert not any(tmp_path.iterdir())


def test_cyclegan_pretrains_too(domains: tuple[Path, Path], lists: dict[str, Path],
                                tmp_path: Path) -> None:
    """The stages are the translator's: a tiny CycleGAN, 1 pre-training and 1 fine-tuning epoch."""
    trainer = train_translation(config(domains, lists, tmp_path / "run", "translator=cyclegan_tiny",
                                       "pretrain.n_epochs_decay=0",
                                       "translator.module.n_epochs_decay=0"))
    assert trainer.lightning_module.architecture == "cyclegan" and trainer.current_epoch == 1
    boundary = load(tmp_path / "run" / "pretrain" / "checkpoints" / PRETRAINED)
    assert boundary[STAGE_KEY] == "pretrain" and boundary["epoch"] == 1
    assert boundary["global_step"] == 2 * 2  # 2 batches of 2 optimiser steps
