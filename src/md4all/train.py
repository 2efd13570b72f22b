"""Training entry point: ``python -m md4all.train method=baseline dataset=synthetic``.

Composes ``conf/train.yaml``; every ``trainer.*`` key reaches ``lightning.Trainer``. The run
folder (``paths.run_dir``) receives ``config.yaml``, ``checkpoints/`` (``last.ckpt`` and the best
by ``method.monitor``), ``logs/metrics.csv`` and ``samples/`` pictures per condition.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from md4all.config import conf_dir
from md4all.methods.build import build_module, resolve_checkpoint
from md4all.runs import claim_run_dir

log = logging.getLogger(__name__)


def instantiate_group(group: DictConfig | None) -> list:
    """Instantiate every entry of a ``{name: {_target_: ...}}`` group (loggers, callbacks)."""
    return [instantiate(entry) for entry in (group or {}).values() if entry is not None]


def check_inputs(cfg: DictConfig) -> None:
    """Fail before any work when the config names a file that is missing.

    Raises:
        ValueError: a distillation method without ``method.teacher``.
        FileNotFoundError: naming the config key and the missing path.
    """
    method = cfg.method
    if "teacher" in method.keys():  # `in method` is False for a missing (???) value
        if OmegaConf.is_missing(method, "teacher") or method.teacher is None:
            raise ValueError(
                "this method distils a baseline: set method.teacher=<baseline run folder or "
                ".ckpt> (in the ablation sweep: the A4 row's run folder)"
            )
        try:
            resolve_checkpoint(method.teacher)
        except FileNotFoundError as error:
            raise FileNotFoundError(f"method.teacher={method.teacher}: {error}") from error
    if cfg.get("ckpt_path") and not Path(cfg.ckpt_path).is_file():
        raise FileNotFoundError(f"ckpt_path={cfg.ckpt_path}: no such checkpoint file")
    weights = cfg.model.encoder.get("weights")
    if weights and "://" not in str(weights) and not Path(weights).is_file():
        raise FileNotFoundError(f"model.encoder.weights={weights}: no such file")


def train(cfg: DictConfig) -> L.Trainer:
    """Fit the configured method on the configured dataset; returns the finished trainer."""
    check_inputs(cfg)
    run_dir = claim_run_dir(Path(cfg.paths.run_dir), cfg)
    log.info("run dir: %s", run_dir)
    L.seed_everything(cfg.seed, workers=True)
    datamodule = instantiate(cfg.dataset.datamodule)
    module = build_module(cfg.model, cfg.method)
    loggers = instantiate_group(cfg.get("logger"))
    trainer = instantiate(cfg.trainer, logger=loggers or False,
                          callbacks=instantiate_group(cfg.get("callbacks")))
    trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    if cfg.get("test_after_fit"):
        trainer.test(module, datamodule=datamodule, ckpt_path="best")
    return trainer


@hydra.main(version_base="1.3", config_path=str(conf_dir()), config_name="train")
def main(cfg: DictConfig) -> None:
    """Hydra entry point (also ``md4all-train``)."""
    train(cfg)


if __name__ == "__main__":
    main()
