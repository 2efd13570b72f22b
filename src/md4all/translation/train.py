"""Translation training entry point (ForkGAN / CycleGAN on two unpaired image folders)::

    python -m md4all.translation.train translate.domain_a=DAY_DIR translate.domain_b=NIGHT_DIR \\
        translate.target=night                       # ForkGAN, the spec's defaults
    python -m md4all.translation.train translator=cyclegan translate.domain_a=... ...
    python -m md4all.translation.train ... ckpt_path=<run>/checkpoints/last.ckpt   # resume

Composes ``conf/translation.yaml`` (``translator`` group: ``forkgan``, ``cyclegan``,
``forkgan_tiny``, ``cyclegan_tiny``); every ``trainer.*`` key reaches ``lightning.Trainer``.
The run folder (``paths.run_dir``, never reused) receives ``config.yaml``, ``checkpoints/``
(``last.ckpt`` every epoch and ``epochNNN.ckpt``), ``samples/epochNNNN.png`` (input, translation,
reconstruction, cycle of fixed images) and ``logs/metrics.csv``. Then translate a dataset with
``python -m md4all.translate translate.checkpoint=<run folder>``.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from md4all.checkpoint_io import RESUME_KEYS, validate_checkpoint
from md4all.cli import hydra_entry_point
from md4all.runs import claim_run_dir
from md4all.translation.data import UnpairedDataModule
from md4all.translation.module import Translation

log = logging.getLogger(__name__)


def _instantiate_all(group: DictConfig | None) -> list:
    return [instantiate(entry) for entry in (group or {}).values() if entry is not None]


def train_translation(cfg: DictConfig) -> L.Trainer:
    """Fit the configured translator on ``translate.domain_a`` / ``translate.domain_b``.

    Raises:
        ValueError: the translator has no networks to train (image-space translators).
        FileNotFoundError: a domain folder or ``ckpt_path`` is missing (before any run folder
            is created).
        ValueError: ``ckpt_path`` is not a full checkpoint that loads with ``weights_only``.
    """
    if cfg.translator.get("kind") != "gan":
        raise ValueError(
            f"translator={cfg.translator.get('kind')} translators have no networks to train; "
            "choose translator=forkgan, cyclegan, forkgan_tiny or cyclegan_tiny")
    if cfg.get("ckpt_path"):  # refuses pickled code before any run folder exists
        validate_checkpoint(cfg.ckpt_path, "ckpt_path", require=RESUME_KEYS)
    data = OmegaConf.to_container(cfg.translate, resolve=True)
    target = data.pop("target", None)
    datamodule = UnpairedDataModule(**data)  # checks the folders before a run folder exists
    run_dir = claim_run_dir(Path(cfg.paths.run_dir), cfg)
    log.info("run dir: %s", run_dir)
    L.seed_everything(cfg.seed, workers=True)
    module: Translation = instantiate(cfg.translator.module, target=target)
    trainer_cfg = OmegaConf.to_container(cfg.trainer, resolve=True)
    if trainer_cfg.get("max_epochs") is None:
        trainer_cfg["max_epochs"] = module.hparams.n_epochs + module.hparams.n_epochs_decay
    loggers = _instantiate_all(cfg.get("logger"))
    trainer = instantiate(trainer_cfg, logger=loggers or False,
                          callbacks=_instantiate_all(cfg.get("callbacks")))
    trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    return trainer


@hydra_entry_point("md4all.translation.train", "translation")
def main(cfg: DictConfig) -> None:
    """Hydra entry point."""
    train_translation(cfg)


if __name__ == "__main__":
    sys.exit(main())
