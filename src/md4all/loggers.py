"""Logger factories for the ``logger/`` config group."""

from __future__ import annotations

import os
from pathlib import Path

from lightning.pytorch.loggers import WandbLogger


def wandb_has_credentials() -> bool:
    """Whether wandb can log online: an API key in the environment or from ``wandb login``."""
    if os.environ.get("WANDB_MODE") in ("offline", "disabled"):
        return False
    if os.environ.get("WANDB_API_KEY"):
        return True
    import wandb

    try:
        return bool(wandb.Api().api_key)
    except wandb.errors.UsageError:  # no key configured
        return False


def wandb_logger(project: str, save_dir: str | Path, name: str | None = None,
                 offline: bool | None = None) -> WandbLogger:
    """A Weights & Biases logger; ``offline=None`` means offline unless credentials exist."""
    if offline is None:
        offline = not wandb_has_credentials()
    return WandbLogger(project=project, save_dir=str(save_dir), name=name, offline=offline)
