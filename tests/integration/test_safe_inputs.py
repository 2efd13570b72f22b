"""Safe and clear inputs: pickled code is refused unrun, corrupt files and missing paths are named.

The crafted files are real md4all checkpoints / state dicts with one extra entry whose unpickling
runs code (it writes a marker file); the first test proves the payload is live. Every other test
asserts the error names the file and the marker was never written.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from torch.utils.data import DataLoader

from fixtures.robotcar import make_tiny_robotcar
from md4all.checkpoint_io import AtomicCheckpointIO, validate_checkpoint
from md4all.config import conf_dir
from md4all.data.robotcar import prepare as robotcar_prepare
from md4all.methods.build import build_module, load_module
from md4all.models.weights import load_state_dict_source
from md4all.train import train

TINY = ["dataset=synthetic", "dataset.world.preset=tiny", "data.num_workers=0",
        "data.batch_size=2", "data.eval_batch_size=2",
        "trainer.max_steps=2", "trainer.val_check_interval=2", "+trainer.limit_val_batches=1",
        "trainer.enable_progress_bar=false", "+trainer.enable_model_summary=false",
        "callbacks.samples.images_per_condition=0"]


class RunsCode:
    """Unpickling this runs ``exec``: it writes ``marker`` (what an attacker's file would do)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return exec, (f"open({str(self.marker)!r}, 'w').write('code ran')",)


def _craft(path: Path, content: dict, marker: Path) -> Path:
    torch.save({**content, "payload": RunsCode(marker)}, path)
    return path


def _compose(config: str, *overrides: str):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(config, overrides=list(overrides))


def _train_cfg(data_dir: Path, run_dir: Path, *overrides: str):
    return _compose("train", *TINY, f"paths.data_dir={data_dir}", f"paths.root_dir={run_dir.parent}",
                    f"paths.run_dir={run_dir}", *overrides)


@pytest.fixture(scope="module")
def trained(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-step baseline run folder (its last.ckpt is the base of the crafted checkpoints)."""
    run_dir = tmp_path_factory.mktemp("safe") / "baseline"
    train(_train_cfg(tiny_world.parents[1], run_dir))
    return run_dir


@pytest.fixture()
def marker(tmp_path: Path) -> Path:
    path = tmp_path / "CODE_RAN"
    yield path
    assert not path.exists(), "a crafted file's pickled code was executed"


@pytest.fixture()
def evil_ckpt(trained: Path, tmp_path: Path, marker: Path) -> Path:
    """``trained``'s last.ckpt plus code that runs on unpickling."""
    real = torch.load(trained / "checkpoints" / "last.ckpt", weights_only=True)
    return _craft(tmp_path / "evil.ckpt", real, marker)


@pytest.fixture()
def evil_weights(tmp_path: Path, marker: Path) -> Path:
    """An encoder state dict (small model) plus code that runs on unpickling."""
    cfg = _compose("train", "dataset=synthetic")
    encoder = instantiate(cfg.model.depth_net.encoder, weights=None)
    return _craft(tmp_path / "resnet.pth", encoder.state_dict(), marker)


def test_the_payload_is_live(tmp_path: Path) -> None:
    """Control: loaded without weights_only, the crafted file does run its code."""
    ran = tmp_path / "ran-on-purpose"
    path = _craft(tmp_path / "control.ckpt", {"state_dict": {}}, ran)
    torch.load(path, weights_only=False)
    assert ran.read_text() == "code ran"


def test_load_module_refuses_pickled_code(evil_ckpt: Path, trained: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=str(evil_ckpt)):
        load_module(evil_ckpt)
    run = tmp_path / "run"  # the same file as a run folder's last.ckpt
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(evil_ckpt, run / "checkpoints" / "last.ckpt")
    with pytest.raises(ValueError, match=str(run / "checkpoints" / "last.ckpt")):
        load_module(run)


def test_evaluate_refuses_pickled_code(evil_ckpt: Path, tiny_world: Path, tmp_path: Path) -> None:
    from md4all.evaluate import evaluate

    cfg = _compose("evaluate", f"checkpoint={evil_ckpt}", *TINY[:5],
                   f"paths.data_dir={tiny_world.parents[1]}", f"paths.root_dir={tmp_path}",
                   f"paths.run_dir={tmp_path / 'eval'}")
    with pytest.raises(ValueError, match=str(evil_ckpt)):
        evaluate(cfg)


def test_encoder_weights_refuse_pickled_code(evil_weights: Path, tiny_world: Path,
                                             tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=str(evil_weights)):
        load_state_dict_source(evil_weights)
    cfg = _train_cfg(tiny_world.parents[1], tmp_path / "run", f"model.encoder.weights={evil_weights}")
    with pytest.raises(Exception, match=str(evil_weights)):  # Hydra's InstantiationException
        build_module(cfg.model, cfg.method)
    with pytest.raises(Exception, match=str(evil_weights)):
        train(cfg)


def test_resume_refuses_pickled_code(evil_ckpt: Path, tiny_world: Path, tmp_path: Path) -> None:
    cfg = _train_cfg(tiny_world.parents[1], tmp_path / "run", "trainer.max_steps=3",
                     f"ckpt_path={evil_ckpt}")
    with pytest.raises(ValueError, match=str(evil_ckpt)):
        train(cfg)


def test_teacher_refuses_pickled_code(evil_ckpt: Path, tiny_world: Path, tmp_path: Path) -> None:
    cfg = _train_cfg(tiny_world.parents[1], tmp_path / "run", "ablation=A14",
                     f"teacher={evil_ckpt}")
    with pytest.raises(ValueError, match=str(evil_ckpt)):
        train(cfg)


def test_lightnings_own_resume_load_is_safe_with_our_plugin(
    evil_ckpt: Path, tiny_world: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past md4all's pre-flight checks, trainer.fit(ckpt_path=...) loads through the trainer's
    CheckpointIO: weights_only=True even where torch's default is not (torch < 2.6, or
    TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD=1, under which Lightning's own plugin runs the code)."""
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    ran = tmp_path / "ran-with-lightnings-default"
    _craft(tmp_path / "control.ckpt", {"state_dict": {}}, ran)
    TorchCheckpointIO().load_checkpoint(tmp_path / "control.ckpt")
    assert ran.exists()  # the environment really flips the default
    cfg = _train_cfg(tiny_world.parents[1], tmp_path / "run", "trainer.max_steps=3")
    datamodule = instantiate(cfg.data)
    module = build_module(cfg.model, cfg.method)
    trainer = instantiate(cfg.trainer, logger=False, callbacks=[])
    with pytest.raises(ValueError, match=str(evil_ckpt)):
        trainer.fit(module, datamodule=datamodule, ckpt_path=evil_ckpt)
    with pytest.raises(ValueError, match=str(evil_ckpt)):
        AtomicCheckpointIO().load_checkpoint(evil_ckpt)
    with pytest.raises(ValueError, match=f"ckpt_path={evil_ckpt}"):
        validate_checkpoint(evil_ckpt, "ckpt_path")


# ------------------------------------------------------------------ fail before the run folder
@pytest.mark.parametrize(("key", "extra"), [("ckpt_path", []),
                                            ("model.encoder.weights", []),
                                            ("teacher", ["ablation=A14"])])
def test_a_missing_file_fails_before_the_run_folder(key: str, extra: list[str], tiny_world: Path,
                                                    tmp_path: Path) -> None:
    missing = tmp_path / "no-such-file.ckpt"
    run_dir = tmp_path / "run"
    cfg = _train_cfg(tiny_world.parents[1], run_dir, *extra, f"{key}={missing}")
    with pytest.raises(FileNotFoundError, match=f"{key}={missing}"):
        train(cfg)
    assert not run_dir.exists()


def test_a_missing_data_dir_fails_before_the_run_folder(tmp_path: Path) -> None:
    missing = tmp_path / "no-such-data"
    run_dir = tmp_path / "run"
    cfg = _compose("train", "dataset=nuscenes", "weights=none", f"paths.data_dir={missing}",
                   f"paths.root_dir={tmp_path}", f"paths.run_dir={run_dir}")
    with pytest.raises(Exception, match=str(missing / "nuscenes")):
        train(cfg)
    assert not run_dir.exists()


@pytest.mark.parametrize("key", ["ckpt_path", "teacher"])
def test_an_unsafe_checkpoint_fails_before_the_run_folder(key: str, evil_ckpt: Path,
                                                          tiny_world: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    extra = ["ablation=A14"] if key == "teacher" else []
    cfg = _train_cfg(tiny_world.parents[1], run_dir, *extra, f"{key}={evil_ckpt}")
    with pytest.raises(ValueError, match=f"{key}={evil_ckpt}"):
        train(cfg)
    assert not run_dir.exists()


def test_a_weights_file_as_ckpt_path_is_named_before_the_run_folder(
    trained: Path, tiny_world: Path, tmp_path: Path
) -> None:
    weights = tmp_path / "weights.ckpt"
    real = torch.load(trained / "checkpoints" / "last.ckpt", weights_only=True)
    torch.save({"state_dict": real["state_dict"]}, weights)
    run_dir = tmp_path / "run"
    cfg = _train_cfg(tiny_world.parents[1], run_dir, f"ckpt_path={weights}")
    with pytest.raises(ValueError, match="optimizer_states"):
        train(cfg)
    assert not run_dir.exists()


# ------------------------------------------------------------------------- corrupt data files
@pytest.fixture()
def world_copy(tiny_world: Path, tmp_path: Path) -> Path:
    """A private copy of the tiny world: its ``paths.data_dir``."""
    data_dir = tmp_path / "data"
    shutil.copytree(tiny_world, data_dir / tiny_world.parent.name / tiny_world.name)
    return data_dir


def _datamodule(data_dir: Path, *overrides: str):
    cfg = _compose("train", *TINY, f"paths.data_dir={data_dir}", f"paths.root_dir={data_dir}",
                   "paths.run_dir=unused", *overrides)
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    return datamodule


def _truncate(path: Path, keep: float = 0.5) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


def _drain(loader: DataLoader) -> None:
    for _ in loader:
        pass


@pytest.mark.parametrize("num_workers", [0, 1])
def test_truncated_key_frame_jpeg_is_named(world_copy: Path, num_workers: int) -> None:
    datamodule = _datamodule(world_copy, f"data.num_workers={num_workers}")
    val = datamodule.dataset("val")
    path = _truncate(val.dataroot / val.samples[0]["filenames"]["0"])
    with pytest.raises(Exception, match="truncated JPEG") as error:
        _drain(datamodule.val_dataloader())
    assert str(path) in str(error.value)


def test_truncated_context_frame_jpeg_is_named_in_training(world_copy: Path,
                                                           tmp_path: Path) -> None:
    datamodule = _datamodule(world_copy)
    train_set = datamodule.dataset("train")  # every previous frame: whichever batch comes first
    paths = {train_set.dataroot / r["filenames"]["-1"] for r in train_set.samples}
    paths -= {train_set.dataroot / r["filenames"]["0"] for r in train_set.samples}
    for path in paths:
        _truncate(path, keep=0.9)
    with pytest.raises(Exception, match="truncated JPEG") as error:
        train(_train_cfg(world_copy, tmp_path / "run"))
    assert any(str(path) in str(error.value) for path in paths)


def test_truncated_lidar_is_named(world_copy: Path) -> None:
    datamodule = _datamodule(world_copy)
    val = datamodule.dataset("val")
    record = next(r for r in val.samples if r["lidar"] is not None)
    path = val.dataroot / record["lidar"]["filename"]
    path.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(Exception, match="not a multiple of 20") as error:
        _drain(datamodule.val_dataloader())
    assert str(path) in str(error.value)


def test_truncated_translation_is_named_even_when_missing_ones_are_skipped(
    world_copy: Path,
) -> None:
    datamodule = _datamodule(world_copy, "mixing=night", "mixing.x=1.0", "mixing.on_missing=skip")
    train_set = datamodule.dataset("train")
    paths = [train_set.translated_path(i, "night") for i in range(len(train_set))]
    for path in paths:
        _truncate(path)
    with pytest.raises(Exception, match="truncated JPEG") as error:
        _drain(datamodule.train_dataloader())
    assert any(str(path) in str(error.value) for path in paths)


@pytest.fixture()
def robotcar(tmp_path: Path) -> Path:
    root = make_tiny_robotcar(tmp_path / "robotcar").root
    robotcar_prepare.prepare(root)
    return root


def _robotcar_datamodule(root: Path):
    cfg = _compose("train", "dataset=robotcar", f"dataset.root={root}", "dataset.height=64",
                   "dataset.width=128", "data.num_workers=0",
                   "data.eval_batch_size=2", f"paths.root_dir={root}",
                   "paths.run_dir=unused")
    return instantiate(cfg.data)


def test_truncated_png_is_named(robotcar: Path) -> None:
    datamodule = _robotcar_datamodule(robotcar)
    val = datamodule.dataset("val")
    sample = val.samples[0]
    path = _truncate(val.root / robotcar_prepare.rgb_relpath(sample["scene"], sample["frames"][0]))
    with pytest.raises(Exception, match="truncated PNG") as error:
        _drain(datamodule.val_dataloader())
    assert str(path) in str(error.value)


def test_truncated_robotcar_depth_cloud_is_named(robotcar: Path) -> None:
    datamodule = _robotcar_datamodule(robotcar)
    val = datamodule.dataset("val")
    sample = val.samples[0]
    folder = robotcar_prepare.depth_dir(val.root, sample["scene"], val.sdk_interpolation)
    path = folder / f"{sample['frames'][0]}.pcd.bin"
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(Exception) as error:
        _drain(datamodule.val_dataloader())
    assert str(path) in str(error.value)
