"""Logger factories for the ``logger/`` config group."""

from __future__ import annotations

import os
from pathlib import Path

from lightning.pytorch.loggers import WandbLogger


def wandb_logger(project: str, save_dir: str | Path, name: str | None = None,
                 offline: bool | None = None) -> WandbLogger:
    """A Weights & Biases logger; offline unless an API key is configured (``offline=None``)."""
    if offline is None:
        import wandb

        offline = os.environ.get("WANDB_MODE") == "offline" or not wandb.Api().api_key  # type: ignore[attr-defined]
    return WandbLogger(project=project, save_dir=str(save_dir), name=name, offline=offline)
