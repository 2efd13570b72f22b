"""The wandb logger stays offline without credentials."""

from __future__ import annotations

from pathlib import Path

import pytest

from md4all.loggers import wandb_has_credentials, wandb_logger


def test_offline_without_credentials(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "netrc"))
    assert not wandb_has_credentials()
    logger = wandb_logger("md4all-test", tmp_path, name="t")
    assert logger._offline  # noqa: SLF001 - Lightning keeps the mode private


def test_explicit_key_or_mode(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    assert wandb_has_credentials()
    monkeypatch.setenv("WANDB_MODE", "offline")
    assert not wandb_has_credentials()
