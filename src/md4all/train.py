"""Training entry point: ``python -m md4all.train method=baseline dataset=synthetic``.

Composes ``conf/train.yaml``; ``trainer.*`` is exactly ``lightning.Trainer``'s keys (md4all's
own switches: ``run.*``). The run
folder (``paths.run_dir``) receives ``config.yaml``, ``checkpoints/`` (``last.ckpt`` and the best
by ``method.monitor``), ``logs/metrics.csv`` and ``samples/`` pictures per condition.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from md4all.checkpoint_io import RESUME_KEYS, validate_checkpoint
from md4all.cli import hydra_entry_point
from md4all.data.conditions import groups_of
from md4all.methods.build import build_module
from md4all.methods.teacher import check_teacher
from md4all.models.pretrained import check_encoder_weights
from md4all.models.weights import is_url
from md4all.runs import claim_run_dir, is_launched_rank, set_train_depth_gt
from md4all.speed import choose_speed, first_training_batch, recorded_speed

log = logging.getLogger(__name__)


def instantiate_group(group: DictConfig | None) -> list:
    """Instantiate every entry of a ``{name: {_target_: ...}}`` group (loggers, callbacks)."""
    return [instantiate(entry) for entry in (group or {}).values() if entry is not None]


def check_inputs(cfg: DictConfig) -> None:
    """Fail before any work when the config names a file that is missing or unsafe.

    Checkpoint files are read with ``torch.load(weights_only=True)`` (memory-mapped): pickled
    code is refused, never run.

    Raises:
        ValueError: a distillation method without ``method.teacher``; a named file that does
            not load safely, or a ``ckpt_path`` that cannot resume a run (names key and file).
        FileNotFoundError: naming the config key and the missing path.
        WeightsError: an ImageNet file that cannot be downloaded (offline) or does not fit its
            encoder family (:func:`md4all.models.pretrained.check_encoder_weights`).
    """
    check_teacher(cfg.method)
    if cfg.get("ckpt_path"):
        validate_checkpoint(cfg.ckpt_path, "ckpt_path", require=RESUME_KEYS)
    families = OmegaConf.to_container(cfg.weights, resolve=True) if "weights" in cfg else {}
    used = cfg.model.encoder.get("weights")
    check_encoder_weights(families, used)
    if used and not is_url(str(used)) and used not in families.values():
        validate_checkpoint(used, "model.encoder.weights")


def warn_without_translations(cfg: DictConfig) -> None:
    """Say so when md4all-DD would distil on the easy inputs only (``method=dd``, no mixing)."""
    if cfg.method._target_.endswith(".DayDistillation") and not cfg.mixing.conditions:
        log.warning("method=dd with mixing=none distils on the easy inputs only; md4all-DD as "
                    "the paper trains it is a paper row (ablation=A14 on nuScenes, "
                    "ablation=robotcar_DD on RobotCar) or add mixing=dataset "
                    "model.normalizer.mode=daytime")


def set_velocity_supervision(cfg: DictConfig, train_reader: Any) -> DictConfig:
    """Without GT poses in the training split (your own recordings without speeds) the velocity
    term has nothing to learn from: set ``method.loss.velocity_weight`` to 0 (in place; depth
    is then up to scale, evaluate it median-scaled) and say so. Returns ``cfg``."""
    loss = cfg.method.get("loss")
    if loss is None or not loss.get("velocity_weight") or train_reader.provides_pose_gt:
        return cfg
    log.warning("the training split has no speeds (no speed.csv or GPS track): training "
                "without velocity supervision (method.loss.velocity_weight=0), depth up to "
                "scale; read the median-scaled (pp_med) evaluation")
    cfg.method.loss.velocity_weight = 0.0
    return cfg


def set_monitor_group(cfg: DictConfig, val_reader: Any) -> DictConfig:
    """A best-checkpoint monitor ``val/<group>/<metric>`` whose group has no validation item
    (md4all-DD's ``val/night`` on a dataset or split without night) would stop the run at its
    first validation: monitor ``val/all/<metric>`` instead (in place) and say so."""
    monitor = cfg.method.get("monitor")
    if not monitor or monitor.count("/") != 2 or val_reader is None:
        return cfg
    _, group, metric = monitor.split("/")
    present = {g for c in set(val_reader.conditions_of_items()) for g in groups_of(c)}
    if group not in present:
        fallback = f"val/all/{metric}"
        log.warning("method.monitor=%s: the validation split has no %r item (its groups: %s); "
                    "monitoring %s instead", monitor, group, ", ".join(sorted(present)) or "none",
                    fallback)
        cfg.method.monitor = fallback
    return cfg


def train(cfg: DictConfig) -> L.Trainer:
    """Fit the configured method on the configured dataset; returns the finished trainer."""
    check_inputs(cfg)
    L.seed_everything(cfg.seed, workers=True)
    datamodule = instantiate(set_train_depth_gt(cfg).data)
    warn_without_translations(cfg)
    # Index the data now (Lightning's own prepare_data/setup calls reuse it): a missing or
    # wrongly laid out dataset fails here, before the run folder is claimed.
    datamodule.prepare_data()
    datamodule.setup("fit")
    set_velocity_supervision(cfg, datamodule.dataset("train"))
    val = datamodule.dataset("val") if datamodule.factories.get("val") is not None else None
    set_monitor_group(cfg, val)
    module = build_module(cfg.model, cfg.method)
    run_dir = Path(cfg.paths.run_dir)
    if not is_launched_rank():  # rank 0 claims the folder before it launches the others
        run_dir = claim_run_dir(run_dir, cfg)
    log.info("run dir: %s", run_dir)
    loggers = instantiate_group(cfg.get("logger"))
    trainer = instantiate(cfg.trainer, logger=loggers or False,
                          callbacks=instantiate_group(cfg.get("callbacks")))
    module.skip_nonfinite = bool(cfg.run.skip_nonfinite)
    speed = choose_speed(cfg.run.channels_last, cfg.run.compile, module,
                         lambda: first_training_batch(datamodule), trainer.strategy.root_device,
                         resumed=recorded_speed(cfg.get("ckpt_path")))
    module.speed = speed
    module.channels_last = speed.channels_last
    if speed.compile:
        module.compile_for_training()
    trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    if cfg.get("test_after_fit"):
        trainer.test(module, datamodule=datamodule, ckpt_path="best")
    return trainer


@hydra_entry_point("md4all.train", "train")
def main(cfg: DictConfig) -> None:
    """Hydra entry point (also ``md4all-train``)."""
    train(cfg)


if __name__ == "__main__":
    sys.exit(main())
