"""Crash-safe checkpoint files: atomic writes and loads that never execute pickled code.

Lightning's ``TorchCheckpointIO`` (2.6) serialises a checkpoint in memory and lets fsspec write
it to a temporary file in the *system* temp folder, then ``shutil.move``s it over the target.
When that folder is on another file system (node-local ``/tmp`` and shared storage on a
cluster) the move is a copy into ``last.ckpt`` itself: a job killed during the copy leaves a
truncated ``last.ckpt``, and nothing is fsynced. :class:`AtomicCheckpointIO` writes into a
temporary file *in the checkpoint's folder*, fsyncs it, ``os.replace``s it over the target (one
atomic rename on POSIX and Windows) and fsyncs the folder: a reader sees the old checkpoint or
the new one, never a part. It also loads with ``torch.load(weights_only=True)`` unless the
caller asks otherwise, so ``trainer.fit(ckpt_path=...)`` never unpickles code, whatever the
installed torch's default.

Wired in through ``conf/trainer/default.yaml`` (``trainer.plugins``).
:func:`validate_checkpoint` is the matching pre-flight check for config keys naming files.
"""

from __future__ import annotations

import glob
import logging
import os
import secrets
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import fsspec
import torch
from fsspec.implementations.local import LocalFileSystem
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from typing_extensions import override

log = logging.getLogger(__name__)

TMP_SUFFIX = ".tmp"
_TOKEN_HEX = 12  # random hex digits in a temporary file's name
# What ``trainer.fit(ckpt_path=...)`` restores from a checkpoint: the weights, the optimiser and
# the loop progress. A weights-only file (ModelCheckpoint(save_weights_only=True), an exported
# state dict) lacks the last two.
RESUME_KEYS = ("state_dict", "optimizer_states", "loops")


def temp_path_pattern(path: str | Path) -> str:
    """The glob pattern of the temporary files :class:`AtomicCheckpointIO` writes for ``path``
    (``.<name>.<12 hex digits>.tmp``; it matches no other target's)."""
    return glob.escape(f".{Path(path).name}.") + "[0-9a-f]" * _TOKEN_HEX + TMP_SUFFIX


def _create_temp(target: Path) -> tuple[int, Path]:
    """A new, exclusively created temporary file next to ``target`` (mode 0666 & ~umask, as
    ``open`` would make it; ``tempfile.mkstemp`` would make checkpoints private: 0600)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = target.parent / f".{target.name}.{secrets.token_hex(_TOKEN_HEX // 2)}{TMP_SUFFIX}"
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue


def _local_path(path: str | Path) -> Path | None:
    """``path`` as a local file path (``file://`` URLs included), or None for remote storage."""
    fs, local = fsspec.core.url_to_fs(str(path))
    return Path(local) if isinstance(fs, LocalFileSystem) else None


def _fsync_dir(folder: Path) -> None:
    """Make a rename inside ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` with atomic, fsynced saves and ``weights_only=True`` loads.

    A save writes ``.<name>.<random hex>.tmp`` next to the target and renames it over the target,
    so the previous checkpoint stays intact until the new one is complete. The temporary file of
    a save that raises is removed; one left by a killed process is removed by the next
    successful save of the same target. Remote (fsspec) paths fall back to Lightning's writer.

    Args:
        fsync: flush the file and the folder to disk before and after the rename (a checkpoint
            survives a power cut, not only a killed process).
    """

    def __init__(self, fsync: bool = True) -> None:
        super().__init__()
        self.fsync = fsync

    @override
    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | Path, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None:
            raise TypeError(
                f"{type(self).__name__}.save_checkpoint does not support storage_options"
            )
        target = _local_path(path)
        if target is None:
            super().save_checkpoint(checkpoint, path)
            return
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = _create_temp(target)
        try:
            with os.fdopen(fd, "wb") as f:
                torch.save(checkpoint, f)
                if self.fsync:
                    f.flush()
                    os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        if self.fsync:
            _fsync_dir(target.parent)
        for stale in target.parent.glob(temp_path_pattern(target)):
            stale.unlink(missing_ok=True)  # left by a save that was killed
            log.info("removed the partial checkpoint %s of an interrupted save", stale)

    @override
    def load_checkpoint(
        self,
        path: str | Path,
        map_location: Callable | None = lambda storage, loc: storage,
        weights_only: bool | None = None,
    ) -> dict[str, Any]:
        """Load ``path`` (``weights_only=True`` unless ``False`` is passed explicitly).

        Raises:
            FileNotFoundError: no file at ``path``.
            ValueError: naming ``path``: the file holds pickled objects other than tensors and
                plain containers (e.g. code), or it is truncated or not a checkpoint.
        """
        weights_only = True if weights_only is None else weights_only
        try:
            return super().load_checkpoint(path, map_location=map_location,
                                           weights_only=weights_only)
        except FileNotFoundError:
            raise
        except Exception as error:  # noqa: BLE001 - re-raised with the file named
            raise ValueError(
                f"cannot load checkpoint {path} (weights_only={weights_only}): "
                f"{type(error).__name__}: {error}"
            ) from error


def validate_checkpoint(
    path: str | Path, key: str, require: Sequence[str] = ()
) -> dict[str, Any]:
    """Check, before any work, that the file a config key names is a safe, complete checkpoint.

    The file is read with ``torch.load(weights_only=True)`` (memory-mapped where the format
    allows, so tensors are not read), so pickled code is refused, never run.

    Args:
        path: the file.
        key: the config key naming it, for the error messages (e.g. ``ckpt_path``).
        require: top-level entries the checkpoint must hold (:data:`RESUME_KEYS` for a resume).

    Returns:
        The loaded (memory-mapped) checkpoint.

    Raises:
        FileNotFoundError: ``path`` is not a file.
        ValueError: the file cannot be loaded safely, is not a dict or lacks a required entry.
    """
    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"{key}={path}: no such checkpoint file")
    try:
        try:
            checkpoint = torch.load(file, map_location="cpu", weights_only=True, mmap=True)
        except RuntimeError as error:
            if "mmap" not in str(error):  # a legacy (non-zip) file cannot be memory-mapped
                raise
            checkpoint = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - re-raised with the key and file named
        raise ValueError(
            f"{key}={path}: not a checkpoint that loads safely with torch.load(weights_only="
            f"True) (truncated, not a checkpoint, or it holds pickled code): "
            f"{type(error).__name__}: {error}"
        ) from error
    if not isinstance(checkpoint, dict):
        raise ValueError(f"{key}={path}: holds a {type(checkpoint).__name__}, expected a dict")
    missing = [name for name in require if name not in checkpoint]
    if missing:
        raise ValueError(
            f"{key}={path}: the checkpoint has no {missing} (it holds {sorted(checkpoint)}); "
            "resuming needs a full Lightning checkpoint such as checkpoints/last.ckpt"
        )
    return checkpoint
