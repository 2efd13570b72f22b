"""Helpers shared by test modules (importable as ``helpers``: ``pythonpath`` in pyproject.toml)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

import torch


def run_module(module: str, *args: str, cwd: Path, timeout: float = 600,
               env: Mapping[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``python -m module *args`` in ``cwd`` with its output captured as text.

    Runs single-threaded (``OMP_NUM_THREADS=1``) with W&B offline; ``env`` adds or replaces
    variables of this process's environment.
    """
    full_env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline", **(env or {})}
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=full_env,
                          capture_output=True, text=True, timeout=timeout)


def randomize_batchnorm_statistics(module: torch.nn.Module) -> None:
    """Non-trivial BatchNorm running statistics (mean ~N(0, 0.1), var ~U(0.5, 1.5)) in place,
    so that folding them into convolutions is exercised."""
    with torch.no_grad():
        for name, tensor in module.state_dict().items():
            if name.endswith("running_mean"):
                tensor.normal_(0.0, 0.1)
            elif name.endswith("running_var"):
                tensor.uniform_(0.5, 1.5)
