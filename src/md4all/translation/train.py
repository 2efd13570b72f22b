"""Translation training entry point (ForkGAN / CycleGAN on two unpaired image folders)::

    python -m md4all.translation.train translate.domain_a=DAY_DIR translate.domain_b=NIGHT_DIR \\
        translate.target=night                       # ForkGAN, the spec's defaults
    python -m md4all.translation.train translator=cyclegan translate.domain_a=... ...
    python -m md4all.translation.train ... ckpt_path=<run>/checkpoints/last.ckpt   # resume
    python -m md4all.translation.train ... pretrain.domain_a=CLEAR_LIST pretrain.domain_b=SNOW_LIST

Composes ``conf/translation.yaml`` (``translator`` group: ``forkgan``, ``cyclegan``,
``forkgan_tiny``, ``cyclegan_tiny``); every ``trainer.*`` key reaches ``lightning.Trainer``.
The run folder (``paths.run_dir``, never reused) receives ``config.yaml``, ``checkpoints/``
(``last.ckpt`` every epoch and ``epochNNN.ckpt``), ``samples/epochNNNN.png`` (input, translation,
reconstruction, cycle of fixed images) and ``logs/metrics.csv``. Then translate a dataset with
``python -m md4all.translate translate.checkpoint=<run folder>``.

With ``pretrain.domain_a/b`` set (md4all pre-trains its snow ForkGAN on Boreas), a pre-training
stage on those folders runs first, in ``<run>/pretrain/`` (the same files, its own schedule
``pretrain.n_epochs`` / ``n_epochs_decay`` / ``max_steps``; every other ``translate.*`` setting
is shared), ending in ``pretrain/checkpoints/pretrained.ckpt``. The fine-tuning on
``translate.domain_a/b`` then starts from those weights with fresh optimisers and its own
schedule, in the run folder itself. ``ckpt_path`` resumes either stage: a pre-training
checkpoint (``last.ckpt`` or ``pretrained.ckpt``, which only fine-tunes) continues pre-training
and then fine-tunes; a fine-tuning checkpoint skips the pre-training.
"""

from __future__ import annotations

import copy
import logging
import sys
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from md4all.checkpoint_io import RESUME_KEYS, validate_checkpoint
from md4all.cli import hydra_entry_point
from md4all.runs import claim_run_dir
from md4all.translation.data import UnpairedDataModule
from md4all.translation.module import STAGE_KEY, Translation

# The pre-training stage's own data settings; every other translate.* key is shared.
PRETRAIN_DATA_KEYS = ("domain_a", "domain_b", "source_crop", "length")
PRETRAINED = "pretrained.ckpt"  # the pre-training stage's final weights (the stage boundary)

log = logging.getLogger(__name__)


def _instantiate_all(group: DictConfig | None) -> list:
    return [instantiate(entry) for entry in (group or {}).values() if entry is not None]


def _stage_config(cfg: DictConfig, run_dir: Path) -> DictConfig:
    """``cfg`` with ``paths.run_dir`` at ``run_dir`` (where the trainer, callbacks and loggers
    write)."""
    stage = copy.deepcopy(cfg)
    OmegaConf.update(stage, "paths.run_dir", str(run_dir))
    return stage


def _fit(cfg: DictConfig, module: Translation, datamodule: UnpairedDataModule,
         ckpt_path: str | None, **trainer_overrides: int) -> L.Trainer:
    """Fit ``module`` with ``cfg``'s trainer, callbacks and loggers."""
    trainer_cfg = OmegaConf.to_container(cfg.trainer, resolve=True)
    trainer_cfg.update(trainer_overrides)
    if trainer_cfg.get("max_epochs") is None:
        trainer_cfg["max_epochs"] = module.hparams.n_epochs + module.hparams.n_epochs_decay
    loggers = _instantiate_all(cfg.get("logger"))
    trainer = instantiate(trainer_cfg, logger=loggers or False,
                          callbacks=_instantiate_all(cfg.get("callbacks")))
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path, weights_only=True)
    return trainer


def _pretrain_data(cfg: DictConfig, data: dict[str, Any]) -> dict[str, Any] | None:
    """The pre-training stage's :class:`UnpairedDataModule` arguments (``None``: no stage).

    Raises:
        ValueError: only one of ``pretrain.domain_a`` / ``domain_b`` is set.
    """
    pretrain = cfg.get("pretrain") or {}
    domains = [pretrain.get("domain_a"), pretrain.get("domain_b")]
    if domains == [None, None]:
        return None
    if None in domains:
        raise ValueError("pretrain.domain_a and pretrain.domain_b must be set together (got "
                         f"domain_a={domains[0]}, domain_b={domains[1]})")
    return {**data, **{key: pretrain.get(key) for key in PRETRAIN_DATA_KEYS},
            "config_key": "pretrain"}


def train_translation(cfg: DictConfig) -> L.Trainer:
    """Fit the configured translator on ``translate.domain_a`` / ``translate.domain_b``, after
    the optional pre-training stage on ``pretrain.domain_a`` / ``domain_b``.

    Returns:
        The trainer of the last stage (the fine-tuning when there are two).

    Raises:
        ValueError: the translator has no networks to train (image-space translators).
        FileNotFoundError: a domain folder (``translate.*`` or ``pretrain.*``) or ``ckpt_path``
            is missing (before any run folder is created).
        ValueError: ``ckpt_path`` is not a full checkpoint that loads with ``weights_only``, or
            is a pre-training checkpoint while ``pretrain.domain_a/b`` are unset.
    """
    if cfg.translator.get("kind") != "gan":
        raise ValueError(
            f"translator={cfg.translator.get('kind')} translators have no networks to train; "
            "choose translator=forkgan, cyclegan, forkgan_tiny or cyclegan_tiny")
    resume_stage = None
    if cfg.get("ckpt_path"):  # refuses pickled code before any run folder exists
        checkpoint = validate_checkpoint(cfg.ckpt_path, "ckpt_path", require=RESUME_KEYS)
        resume_stage = checkpoint.get(STAGE_KEY, "train")
    data = OmegaConf.to_container(cfg.translate, resolve=True)
    target = data.pop("target", None)
    datamodule = UnpairedDataModule(**data)  # checks the folders before a run folder exists
    pre_data = _pretrain_data(cfg, data)
    if resume_stage == "pretrain" and pre_data is None:
        raise ValueError(f"ckpt_path={cfg.ckpt_path} is a pre-training checkpoint: set "
                         "pretrain.domain_a and pretrain.domain_b to continue that stage")
    pre_datamodule = (UnpairedDataModule(**pre_data)
                      if pre_data is not None and resume_stage != "train" else None)
    if pre_data is not None and pre_datamodule is None:
        log.info("ckpt_path is a fine-tuning checkpoint: the pre-training stage is skipped")
    run_dir = claim_run_dir(Path(cfg.paths.run_dir), cfg)
    log.info("run dir: %s", run_dir)
    L.seed_everything(cfg.seed, workers=True)
    module: Translation = instantiate(cfg.translator.module, target=target)
    ckpt_path = cfg.get("ckpt_path")
    if pre_datamodule is not None:
        schedule = {key: cfg.pretrain.get(key) for key in ("n_epochs", "n_epochs_decay")}
        schedule = {key: value for key, value in schedule.items() if value is not None}
        pre_module: Translation = instantiate(cfg.translator.module, target=target, **schedule)
        pre_module.stage = "pretrain"
        pre_cfg = _stage_config(cfg, run_dir / "pretrain")
        log.info("pre-training stage: %s", pre_cfg.paths.run_dir)
        trainer = _fit(pre_cfg, pre_module, pre_datamodule, ckpt_path, max_epochs=None,
                       max_steps=cfg.pretrain.get("max_steps", -1))
        trainer.save_checkpoint(Path(pre_cfg.paths.run_dir) / "checkpoints" / PRETRAINED)
        module.load_state_dict(pre_module.state_dict())
        ckpt_path = None
        log.info("fine-tuning from the pre-trained weights: %s", run_dir)
    return _fit(cfg, module, datamodule, ckpt_path)


@hydra_entry_point("md4all.translation.train", "translation")
def main(cfg: DictConfig) -> None:
    """Hydra entry point."""
    train_translation(cfg)


if __name__ == "__main__":
    sys.exit(main())
