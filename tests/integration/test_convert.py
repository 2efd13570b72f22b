"""md4all.convert: the authors' Lightning 1.9 checkpoints (spec §11.1) -> md4all checkpoints.

The fixtures write checkpoints in the authors' layout: their key names and nesting, a yacs-like
``config.config.CfgNode`` pickled in ``hyper_parameters["cfg"]``, Lightning 1.9's other entries.
"""

from __future__ import annotations

import copy
import json
import logging
import sys
import types
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from helpers import randomize_batchnorm_statistics, run_module
from md4all.config import conf_dir
from md4all.convert import (
    ConversionError,
    convert,
    convert_state_dict,
    normalizer_config,
    read_authors_checkpoint,
)
from md4all.convert import main as convert_main
from md4all.deploy.model import ExportError, load_depth_net
from md4all.methods.build import build_module, load_module, read_checkpoint
from md4all.models.normalization import InputNormalizer

FAST = ["dataset.world.preset=tiny", "data.num_workers=0",
        "data.batch_size=2", "trainer.enable_progress_bar=false"]
DAY, NIGHT = (0.4066, 0.2178), (0.1089, 0.1105)


def _authors_cfg(mode: str, supervised: float) -> dict:
    """The keys of their config that conversion reads (plus a few it ignores)."""
    return {
        "EXPERIMENT_NAME": "train-md4allDDa-nuscenes" if supervised else "train-baseline",
        "DATASET": {
            "NAME": "nuscenes", "VERSION": "full", "SCALES": [0, 1, 2, 3],
            "AUGMENTATION": {
                "RESIZE": {"HEIGHT": 64, "WIDTH": 128},
                "HORIZONTAL_FLIP_PROBABILITY": 0.5,
                "NORMALIZE": {"MODE": mode, "DATASET": {"MEAN": 0.45, "STD": 0.225},
                              "DAYTIME": {"DAY": {"MEAN": DAY[0], "STD": DAY[1]},
                                          "NIGHT": {"MEAN": NIGHT[0], "STD": NIGHT[1]}}},
            },
        },
        "MODEL": {
            "DEPTH": {"ENCODER": {"VERSION": "resnet-18", "PRETRAINED": True},
                      "MIN_DEPTH": 0.1, "MAX_DEPTH": 80.0},
            "POSE": {"ROTATION_MODE": "euler", "TEMPORAL_ORDERING": False,
                     "ENCODER": {"VERSION": "resnet-18", "PRETRAINED": True,
                                 "NUM_INPUT_IMAGES": 2},
                     "DECODER": {"NUM_INPUT_FEATURES": 1, "NUM_FRAMES_TO_PREDICT_FOR": 2}},
        },
        "LOSS": {"PHOTOMETRIC": {"WEIGHT": 0.0 if supervised else 1.0, "SSIM": {"WEIGHT": 0.85},
                                 "AUTOMASK": True, "PADDING_MODE": "zeros"},
                 "SMOOTHNESS_WEIGHT": 0.0 if supervised else 1e-3,
                 "VELOCITY_WEIGHT": 0.0 if supervised else 0.02,
                 "SUPERVISED": {"WEIGHT": supervised, "METHOD": "abs_rel"}},
        "OPTIMIZER": {"DEPTH_LR": 2e-4, "POSE_LR": 2e-4, "WEIGHT_DECAY": 0.0, "STEP_SIZE": 5,
                      "GAMMA": 0.5},
        "EVALUATION": {"DEPTH": {"MIN_DEPTH": 0.1, "MAX_DEPTH": 80.0}},
    }


def _yacs_like_class(trap: list[str] | None = None) -> type:
    """A stand-in for their ``config.config.CfgNode`` (a yacs dict subclass with flag attrs).

    With ``trap``, every construction or state restore is recorded (loading must do neither).
    """

    class CfgNode(dict):
        def __init__(self, init: dict | None = None) -> None:
            super().__init__()
            for key, value in (init or {}).items():
                self[key] = CfgNode(value) if isinstance(value, dict) else value
            self.__dict__["__immutable__"] = False
            self.__dict__["__deprecated_keys__"] = set()
            self.__dict__["__renamed_keys__"] = {}
            self.__dict__["__new_allowed__"] = False

        def __getattr__(self, name: str) -> object:
            if name in self:
                return self[name]
            raise AttributeError(name)

    if trap is not None:
        def __new__(cls, *args, **kwargs):  # noqa: N807
            trap.append("CfgNode.__new__")
            return dict.__new__(cls)

        def __setstate__(self, state):  # noqa: N807
            trap.append("CfgNode.__setstate__")

        CfgNode.__new__ = __new__
        CfgNode.__setstate__ = __setstate__
    CfgNode.__module__ = "config.config"
    CfgNode.__qualname__ = "CfgNode"
    return CfgNode


def plant(path: str) -> None:
    Path(path).write_text("executed")


class _Planted:
    """Pickles as a call of ``md4all_test_plant.plant(path)``: loading must never run it."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (sys.modules["md4all_test_plant"].plant, (self.path,))


@contextmanager
def _fake_modules(cfg_class: type, with_plant: bool) -> Iterator[None]:
    package, module = types.ModuleType("config"), types.ModuleType("config.config")
    module.CfgNode = cfg_class
    package.config = module
    mods = {"config": package, "config.config": module}
    if with_plant:
        planted = types.ModuleType("md4all_test_plant")
        planted.plant = plant
        plant.__module__ = "md4all_test_plant"
        mods["md4all_test_plant"] = planted
    saved = {name: sys.modules.get(name) for name in mods}
    sys.modules.update(mods)
    try:
        yield
    finally:
        for name, old in saved.items():
            if old is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old


def _source_module(seed: int = 0) -> torch.nn.Module:
    """Our baseline (ResNet-18 depth + pose) with random weights and BatchNorm statistics."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["dataset=nuscenes", "weights=none", "paths.root_dir=.",
                                          "paths.run_dir=."])
    torch.manual_seed(seed)
    module = build_module(cfg.model, cfg.method)
    randomize_batchnorm_statistics(module, num_batches_tracked=7)
    return module.eval()


def _authors_checkpoint(path: Path, module: torch.nn.Module, mode: str, dd: bool,
                        planted: Path | None = None) -> Path:
    """Write ``module``'s weights in the authors' layout (DD: + teacher) with their config."""
    state = {}
    for key, value in module.state_dict().items():
        state[key.replace("depth_net.", "depth_model.", 1).replace("pose_net.", "pose_model.", 1)
              ] = value.clone()
    if dd:
        for key, value in module.depth_net.state_dict().items():
            state[f"loss.supervised_loss.teacher_net.{key}"] = value.clone() + 1
    cfg_class = _yacs_like_class()
    hyper = {"cfg": cfg_class(_authors_cfg(mode, 1.0 if dd else 0.0)), "is_train": True}
    if planted is not None:
        hyper["planted"] = _Planted(planted)
    checkpoint = {
        "epoch": 19, "global_step": 34360, "pytorch-lightning_version": "1.9.0",
        "state_dict": state,
        "loops": {"fit_loop": {"state_dict": {},
                               "epoch_loop.state_dict": {"_batches_that_stepped": 34360}}},
        "callbacks": {"ModelCheckpoint{'monitor': 'metrics_night/everything/abs_rel_pp'}": {
            "best_model_score": torch.tensor(0.19), "best_model_path": "/mnt/x.ckpt"}},
        "optimizer_states": [], "lr_schedulers": [], "hparams_name": "kwargs",
        "hyper_parameters": hyper,
    }
    with _fake_modules(cfg_class, with_plant=planted is not None):
        torch.save(checkpoint, path)
    return path


def _reference_depth_net(module: torch.nn.Module, mode: str) -> torch.nn.Module:
    net = copy.deepcopy(module.depth_net).eval()
    if mode == "Daytime":
        net.normalizer = InputNormalizer("daytime", day_stats=DAY, night_stats=NIGHT)
    return net


@pytest.fixture(scope="module")
def source() -> torch.nn.Module:
    return _source_module()


@pytest.mark.parametrize(("mode", "dd"), [("Dataset", False), ("Daytime", True)])
def test_converted_weights_give_the_source_outputs(tmp_path: Path, source: torch.nn.Module,
                                                   mode: str, dd: bool,
                                                   caplog: pytest.LogCaptureFixture) -> None:
    src = _authors_checkpoint(tmp_path / "authors.ckpt", source, mode, dd)
    with caplog.at_level(logging.INFO, logger="md4all.convert"):
        summary = convert(src, tmp_path / "ours.ckpt")
    assert "restricted unpickler" not in caplog.text  # torch's weights_only loader sufficed
    assert summary["method"] == ("dd" if dd else "baseline")
    if dd:  # the teacher and the (untrained) DD pose net are dropped and reported
        assert summary["dropped_tensors"]["loss.supervised_loss.teacher_net."] > 0
        assert summary["dropped_tensors"]["pose_model."] > 0
    checkpoint = read_checkpoint(tmp_path / "ours.ckpt")  # weights_only loadable
    assert checkpoint["md4all"]["input_size"] == [64, 128]
    assert checkpoint["md4all"]["converted_from"] == str(src)
    module = load_module(tmp_path / "ours.ckpt").eval()
    assert type(module).__name__ == ("DayDistillation" if dd else "SelfSupervised")
    reference = _reference_depth_net(source, mode)
    image = torch.rand(2, 3, 64, 128, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        for conditions in (["day-clear", "night-rain"], ["night-clear", "day-rain"]):
            for ours, theirs in zip(module.depth_net(image, conditions),
                                    reference(image, conditions), strict=True):
                assert torch.equal(ours, theirs)
    if not dd:
        assert torch.equal(module.pose_net.encoder.encoder.conv1.weight,
                           source.pose_net.encoder.encoder.conv1.weight)
        assert module.pose_net.rotation_mode == "euler"


def test_loading_executes_no_pickled_code(tmp_path: Path, source: torch.nn.Module,
                                          caplog: pytest.LogCaptureFixture) -> None:
    marker = tmp_path / "planted.txt"
    src = _authors_checkpoint(tmp_path / "authors.ckpt", source, "Dataset", False, marker)
    trap: list[str] = []
    # Even with the authors' classes and the planted function importable, nothing of them runs.
    with _fake_modules(_yacs_like_class(trap), with_plant=True), caplog.at_level(logging.INFO):
        checkpoint = read_authors_checkpoint(src)
    assert "restricted unpickler" in caplog.text  # the planted global is not torch-allow-listed
    assert not marker.exists() and trap == []
    cfg = checkpoint["hyper_parameters"]["cfg"]
    assert type(cfg) is dict and cfg["MODEL"]["DEPTH"]["ENCODER"]["VERSION"] == "resnet-18"
    assert "not loaded: md4all_test_plant.plant" in repr(checkpoint["hyper_parameters"]["planted"])
    assert torch.equal(checkpoint["state_dict"]["depth_model.encoder.encoder.conv1.weight"],
                       source.depth_net.encoder.encoder.conv1.weight)
    convert(src, tmp_path / "ours.ckpt")
    assert not marker.exists()


def test_refuses_to_overwrite_and_to_convert_twice(tmp_path: Path, source: torch.nn.Module) -> None:
    src = _authors_checkpoint(tmp_path / "authors.ckpt", source, "Dataset", False)
    dst = tmp_path / "ours.ckpt"
    dst.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        convert(src, dst)
    assert dst.read_bytes() == b"precious"
    with pytest.raises(ExportError, match="convert it first"):  # predict / export hint
        load_depth_net(src)
    convert(src, tmp_path / "ours2.ckpt")
    with pytest.raises(ConversionError, match="already an md4all checkpoint"):
        convert(tmp_path / "ours2.ckpt", tmp_path / "ours3.ckpt")


def test_unknown_keys_and_configs_are_named() -> None:
    with pytest.raises(ConversionError, match="not the authors'"):
        convert_state_dict({"depth_model.a": torch.zeros(1), "mystery.b": torch.zeros(1)}, True)
    with pytest.raises(ConversionError, match="MODE='Weird'"):
        normalizer_config({"DATASET": {"AUGMENTATION": {"NORMALIZE": {"MODE": "Weird"}}}})
    image = normalizer_config({"DATASET": {"AUGMENTATION": {"NORMALIZE": {"MODE": "Image"}}}})
    assert image["mode"] == "batch"  # their "Image" mode: one mean/std over the whole batch


def _evaluate(checkpoint: Path, run_dir: Path, world: Path) -> dict:
    out = run_module("md4all.evaluate", f"checkpoint={checkpoint}", "profile=official",
                     "dataset=synthetic", *FAST, f"paths.data_dir={world.parents[1]}", "split=val",
                     f"hydra.run.dir={run_dir}", cwd=run_dir.parent)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    return json.loads((run_dir / "metrics.json").read_text())


@pytest.fixture(scope="module")
def converted_dd(source: torch.nn.Module, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An authors' DD checkpoint converted by the CLI (which then refuses to overwrite it)."""
    folder = tmp_path_factory.mktemp("convert-cli")
    src = _authors_checkpoint(folder / "authors.ckpt", source, "Daytime", True)
    dst = folder / "ours.ckpt"
    out = run_module("md4all.convert", str(src), str(dst), cwd=folder)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    assert "method dd" in out.stdout and "dropped:" in out.stdout
    assert "profile=official" in out.stdout
    before = dst.read_bytes()
    assert convert_main([str(src), str(dst)]) == 2  # refuses to overwrite
    assert dst.read_bytes() == before
    return dst


def test_evaluate_entry_point_on_a_converted_checkpoint(converted_dd: Path,
                                                        tiny_world: Path) -> None:
    metrics = _evaluate(converted_dd, converted_dd.parent / "eval-converted", tiny_world)
    for group in ("day-clear", "night", "day-rain", "all"):
        assert 0.0 < metrics[f"{group}/abs_rel"] < 10.0


@pytest.mark.slow
def test_converted_metrics_equal_native_metrics(converted_dd: Path, source: torch.nn.Module,
                                                tiny_world: Path) -> None:
    """The same weights saved as an md4all DD checkpoint from our own configs evaluate alike."""
    from md4all.convert import write_checkpoint

    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["dataset=nuscenes", "weights=none", "method=dd",
                                          "teacher=null",
                                          "paths.root_dir=.", "paths.run_dir=."])
    cfg.model.normalizer.day_stats = list(DAY)
    cfg.model.normalizer.night_stats = list(NIGHT)
    native = build_module(OmegaConf.to_container(cfg.model, resolve=True), cfg.method)
    native.depth_net.load_state_dict(source.depth_net.state_dict())
    write_checkpoint(native, converted_dd.parent / "native.ckpt")
    folder = converted_dd.parent
    converted = _evaluate(converted_dd, folder / "eval-converted-2", tiny_world)
    assert converted == _evaluate(folder / "native.ckpt", folder / "eval-native", tiny_world)
