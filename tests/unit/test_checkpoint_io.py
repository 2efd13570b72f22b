"""Atomic checkpoint writes: an interrupted or killed save never corrupts the last checkpoint."""

from __future__ import annotations

import io
import os
import signal
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from md4all.checkpoint_io import (
    RESUME_KEYS,
    AtomicCheckpointIO,
    temp_path_pattern,
    validate_checkpoint,
)
from md4all.config import conf_dir
from md4all.methods.build import load_module
from md4all.train import train


def _checkpoint(value: float) -> dict:
    return {"state_dict": {"w": torch.full((64, 64), value)}, "global_step": int(value)}


def _temps(path: Path) -> list[Path]:
    return sorted(path.parent.glob(temp_path_pattern(path)))


def _half_writer(real_save):  # noqa: ANN001, ANN202 - a torch.save stand-in
    """A ``torch.save`` that writes half of the real bytes, then fails like a full disk."""

    def save(obj: object, f: io.BufferedWriter, *args: object, **kwargs: object) -> None:
        buffer = io.BytesIO()
        real_save(obj, buffer)
        f.write(buffer.getvalue()[: len(buffer.getvalue()) // 2])
        f.flush()
        raise OSError(28, "No space left on device")

    return save


def test_save_load_round_trip_leaves_no_temp_file(tmp_path: Path) -> None:
    path = tmp_path / "new" / "folder" / "last.ckpt"
    io_ = AtomicCheckpointIO()
    io_.save_checkpoint(_checkpoint(1.0), path)
    io_.save_checkpoint(_checkpoint(2.0), path)
    assert torch.equal(io_.load_checkpoint(path)["state_dict"]["w"], torch.full((64, 64), 2.0))
    assert _temps(path) == [] and sorted(p.name for p in path.parent.iterdir()) == ["last.ckpt"]


def test_interrupted_save_keeps_the_previous_checkpoint(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "last.ckpt"
    io_ = AtomicCheckpointIO()
    io_.save_checkpoint(_checkpoint(1.0), path)
    before = path.read_bytes()
    monkeypatch.setattr(torch, "save", _half_writer(torch.save))
    with pytest.raises(OSError, match="No space left"):
        io_.save_checkpoint(_checkpoint(2.0), path)
    monkeypatch.undo()
    assert path.read_bytes() == before and _temps(path) == []  # old file intact, temp removed
    assert io_.load_checkpoint(path)["global_step"] == 1
    io_.save_checkpoint(_checkpoint(3.0), path)
    assert io_.load_checkpoint(path)["global_step"] == 3


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_killed_save_keeps_the_previous_checkpoint_and_the_next_save_cleans_up(
    tmp_path: Path,
) -> None:
    path = tmp_path / "last.ckpt"
    io_ = AtomicCheckpointIO()
    io_.save_checkpoint(_checkpoint(1.0), path)
    before = path.read_bytes()
    ready_r, ready_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: half a checkpoint on disk, then SIGKILLed mid-save
        try:
            os.close(ready_r)
            real_save = torch.save

            def slow_save(obj: object, f: io.BufferedWriter, *a: object, **k: object) -> None:
                buffer = io.BytesIO()
                real_save(obj, buffer)
                f.write(buffer.getvalue()[:1000])
                f.flush()
                os.write(ready_w, b"1")
                signal.pause()

            torch.save = slow_save
            io_.save_checkpoint(_checkpoint(2.0), path)
        finally:
            os._exit(1)
    os.close(ready_w)
    assert os.read(ready_r, 1) == b"1"
    os.kill(pid, signal.SIGKILL)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
    assert path.read_bytes() == before and len(_temps(path)) == 1  # the partial file is aside
    assert io_.load_checkpoint(path)["global_step"] == 1
    io_.save_checkpoint(_checkpoint(3.0), path)
    assert io_.load_checkpoint(path)["global_step"] == 3 and _temps(path) == []


def test_cleanup_touches_only_this_targets_temp_files(tmp_path: Path) -> None:
    path = tmp_path / "best-[step=2].ckpt"  # glob characters in the name
    AtomicCheckpointIO().save_checkpoint(_checkpoint(1.0), path)
    others = [tmp_path / ".best-x].ckpt.0123456789ab.tmp",        # another target's
              tmp_path / ".best-[step=2].ckpt.bak.0123456789ab.tmp",  # best-[step=2].ckpt.bak's
              tmp_path / ".best-[step=2].ckpt.notours.tmp"]
    stale = tmp_path / ".best-[step=2].ckpt.0123456789ab.tmp"
    for file in [*others, stale]:
        file.write_bytes(b"partial")
    AtomicCheckpointIO().save_checkpoint(_checkpoint(2.0), path)
    assert all(file.exists() for file in others) and not stale.exists()


def test_checkpoint_permissions_follow_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        AtomicCheckpointIO().save_checkpoint(_checkpoint(1.0), tmp_path / "last.ckpt")
    finally:
        os.umask(old)
    assert (tmp_path / "last.ckpt").stat().st_mode & 0o777 == 0o644  # not private (0600)


def test_remote_paths_use_lightnings_writer() -> None:
    io_ = AtomicCheckpointIO()
    io_.save_checkpoint(_checkpoint(4.0), "memory://md4all-test/last.ckpt")
    assert io_.load_checkpoint("memory://md4all-test/last.ckpt")["global_step"] == 4


def test_storage_options_are_refused(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="storage_options"):
        AtomicCheckpointIO().save_checkpoint(_checkpoint(1.0), tmp_path / "x.ckpt", {"a": 1})


def test_load_of_a_truncated_checkpoint_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "last.ckpt"
    AtomicCheckpointIO().save_checkpoint(_checkpoint(1.0), path)
    path.write_bytes(path.read_bytes()[:500])
    with pytest.raises(ValueError, match=str(path)):
        AtomicCheckpointIO().load_checkpoint(path)
    with pytest.raises(ValueError, match=f"ckpt_path={path}"):
        validate_checkpoint(path, "ckpt_path")
    with pytest.raises(FileNotFoundError, match="not-there"):
        AtomicCheckpointIO().load_checkpoint(tmp_path / "not-there.ckpt")


def test_validate_checkpoint_names_what_a_resume_lacks(tmp_path: Path) -> None:
    path = tmp_path / "weights.pth"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, path)
    with pytest.raises(ValueError, match=r"ckpt_path=.*weights.pth.*optimizer_states"):
        validate_checkpoint(path, "ckpt_path", RESUME_KEYS)
    assert "state_dict" in validate_checkpoint(path, "model.encoder.weights")
    torch.save([torch.zeros(2)], path)
    with pytest.raises(ValueError, match="holds a list"):
        validate_checkpoint(path, "ckpt_path")
    with pytest.raises(FileNotFoundError, match="teacher=.*nope"):
        validate_checkpoint(tmp_path / "nope", "method.teacher")


def _compose(config: str, *overrides: str):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(config, overrides=list(overrides))


@pytest.mark.parametrize(("config", "trainer"), [("train", "default"), ("evaluate", "default"),
                                                 ("train", "ddp")])
def test_trainers_of_the_entry_points_write_atomically(config: str, trainer: str,
                                                       tmp_path: Path) -> None:
    cfg = _compose(config, f"trainer={trainer}", "trainer.accelerator=cpu",
                   f"paths.run_dir={tmp_path}", f"paths.root_dir={tmp_path}")
    built = instantiate(cfg.trainer, logger=False, callbacks=[])
    assert isinstance(built.strategy.checkpoint_io, AtomicCheckpointIO)


def _tiny_train_cfg(tiny_world: Path, tmp_path: Path, run_dir: Path, *overrides: str):
    return _compose(
        "train", "dataset=synthetic", "dataset.world.preset=tiny",
        f"paths.data_dir={tiny_world.parents[1]}", f"paths.root_dir={tmp_path}",
        f"paths.run_dir={run_dir}", "data.num_workers=0",
        "data.batch_size=2", "trainer.max_steps=2", "trainer.val_check_interval=2",
        "+trainer.limit_val_batches=1", "trainer.enable_progress_bar=false",
        "+trainer.enable_model_summary=false", "callbacks.samples.images_per_condition=0", *overrides)


def test_two_step_training_round_trip(tiny_world: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    trainer = train(_tiny_train_cfg(tiny_world, tmp_path, run_dir))
    assert isinstance(trainer.strategy.checkpoint_io, AtomicCheckpointIO)
    folder = run_dir / "checkpoints"
    assert (folder / "last.ckpt").is_file() and list(folder.glob("best-*.ckpt"))
    assert not [p for p in folder.iterdir() if p.suffix != ".ckpt"]  # no temporary file left
    last = validate_checkpoint(folder / "last.ckpt", "ckpt_path", RESUME_KEYS)
    assert last["global_step"] == 2
    module = load_module(folder / "last.ckpt")
    trained = trainer.lightning_module.state_dict()
    for key, value in module.state_dict().items():
        assert torch.equal(value, trained[key].cpu()), key
    # ... and Lightning's resume reads it back through the plugin (weights_only=True).
    resumed = train(_tiny_train_cfg(tiny_world, tmp_path, tmp_path / "resumed",
                                    "trainer.max_steps=3", f"ckpt_path={folder / 'last.ckpt'}"))
    assert resumed.global_step == 3
