"""``python -m md4all.data check``: the preflight report on the nuScenes, RobotCar and synthetic
fixtures, complete and with files deleted or truncated (md4all.check)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from fixtures.nuscenes import SceneSpec, make_tiny_nuscenes
from fixtures.robotcar import make_tiny_robotcar
from md4all.data.__main__ import main
from md4all.data.robotcar.formats import DAY_SCENE, NIGHT_SCENE
from md4all.data.robotcar.prepare import depth_dir, filter_path, prepare, rgb_relpath
from md4all.io import write_image_atomic

H, W = 64, 128  # network size (multiples of 32); translations are stored at it
SAMPLES = 4  # key frames per fixture scene
# Train scenes: two dynamic day-clear, one static day-clear, one night (not a train condition).
TRAIN = [SceneSpec("scene-a", "Sunny street, parked cars", 5.0),
         SceneSpec("scene-b", "Busy intersection", 4.0, calibration=1),
         SceneSpec("scene-s", "Ego static, waiting", 0.0),
         SceneSpec("scene-n", "Night, quiet street", 6.0)]
VAL = [SceneSpec("scene-v", "Peds crossing", 4.0), SceneSpec("scene-r", "Night, rain", 5.0)]
LABELS = {"scene-a": "day-clear", "scene-b": "day-clear", "scene-s": "day-clear",
          "scene-n": "night-clear", "scene-v": "day-clear", "scene-r": "night-rain"}


class Evil:
    """A pickled object that ``torch.load(weights_only=True)`` must refuse."""


def _check(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    code = main(["check", *args])
    return code, capsys.readouterr().out


def _row(report: str, *first: str) -> list[str]:
    """The cells of the Markdown table row starting with the cells ``first``."""
    for line in report.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[: len(first)] == list(first):
            return cells
    raise AssertionError(f"no row {first} in the report:\n{report}")


def _nuscenes(root: Path) -> dict[str, Any]:
    """trainval (train/val splits) and test in md4all's parent layout, with translations."""
    fx = make_tiny_nuscenes(root / "trainval", version="trainval", scenes=TRAIN + VAL,
                            samples_per_scene=SAMPLES, sweeps_between=1, n_clutter=20,
                            splits={"train": [s.name for s in TRAIN], "val": [s.name for s in VAL]})
    make_tiny_nuscenes(root / "test", version="test", scenes=[SceneSpec("scene-t", "x", 5.0)],
                       samples_per_scene=SAMPLES, sweeps_between=1, n_clutter=20,
                       splits={"test": ["scene-t"]})
    rng = np.random.default_rng(0)
    for sample in fx["samples"].values():
        if sample["scene"] in ("scene-a", "scene-b", "scene-s"):
            for condition in ("night", "rain"):
                write_image_atomic(root / "trainval" / "translated" / condition
                                   / sample["filename"],
                                   rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
    return fx


def _per_condition(fx: dict[str, Any], scenes: list[str]) -> dict[str, int]:
    """Key frames per condition of ``scenes`` (val/test keep every key frame)."""
    counts: dict[str, int] = {}
    for sample in fx["samples"].values():
        if sample["scene"] in scenes:
            label = LABELS[sample["scene"]]
            counts[label] = counts.get(label, 0) + 1
    return counts


def _nus_args(root: Path, *more: str) -> list[str]:
    return ["dataset=nuscenes", f"dataset.root={root}", f"dataset.height={H}",
            f"dataset.width={W}", f"paths.data_dir={root.parent / 'data'}",
            f"paths.output_dir={root.parent / 'outputs'}", "model.encoder.weights=null", *more]


@pytest.fixture(scope="module")
def nus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    root = tmp_path_factory.mktemp("check") / "nuscenes"
    return root, _nuscenes(root)


def test_nuscenes_complete_counts_and_checkpoints(nus: tuple[Path, dict[str, Any]],
                                                  tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    root, fx = nus
    day_train = [s for s in fx["samples"].values()
                 if s["scene"] in ("scene-a", "scene-b", "scene-s")]
    speed = {name: scene["speed"] for name, scene in fx["scenes"].items()}
    train = sum(1 for s in day_train
                if s["prev_filename"] and s["next_filename"] and speed[s["scene"]] >= 0.5)
    val = _per_condition(fx, [s.name for s in VAL])
    teacher, weights = tmp_path / "teacher.ckpt", tmp_path / "resnet.pth"
    torch.save({"state_dict": {"w": torch.zeros(2), "b": torch.zeros(1)}}, teacher)
    torch.save({"conv.weight": torch.zeros(3)}, weights)
    code, report = _check(capsys, *_nus_args(root, "ablation=A14", f"teacher={teacher}",
                                             f"model.encoder.weights={weights}"))
    assert code == 0, report
    assert report.rstrip().endswith("ready: the run can start")
    assert _row(report, "train", "**all**")[2:] == [str(train), "15,129"]
    assert _row(report, "val", "day-clear")[2:] == [str(val["day-clear"]), "4,449"]
    assert _row(report, "val", "night-rain")[2] == str(val["night-rain"])
    assert _row(report, "val", "night")[2:] == [str(val["night-rain"]), "602"]
    assert f"{train} train key frames x 2" in report and "paper: 30,258 items, 1,892 steps" in report
    assert _row(report, "train", "speed")[2:] == [str(len(day_train) - train), "0"]
    assert _row(report, "train", "key image")[2:] == [str(train), "0", "0"]
    assert _row(report, "train", "context frame")[2:] == [str(2 * train), "0", "0"]
    for condition in ("night", "rain"):  # method=dd mixes every translation of the dataset
        assert _row(report, "train", f"translation {condition}")[2:] == [str(train), "0", "0"]
    assert _row(report, "val", "depth GT")[2:] == [str(sum(val.values())), "0", "0"]
    assert _row(report, "test", "key image")[2] == str(SAMPLES)
    assert "13/13" in _row(report, "v1.0-trainval (train, val)")[2]
    assert f"loadable: `{teacher}` (2 tensors)" in _row(report, "teacher")[2]
    assert "loadable: 1 tensors" in _row(report, "encoder ImageNet weights")[2]


def test_sample_limits_the_files_read(nus: tuple[Path, dict[str, Any]],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    root, _ = nus
    code, report = _check(capsys, *_nus_args(root), "--sample", "1")
    assert code == 0, report
    assert "**Sampled:** the files of 1 random items per split" in report
    for split in ("train", "val", "test"):
        assert _row(report, split, "key image")[2] == "1"
    assert _row(report, "train", "context frame")[2] == "2"


def test_pickled_teacher_and_missing_teacher_are_problems(
        nus: tuple[Path, dict[str, Any]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    root, _ = nus
    teacher = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "hook": Evil()}, teacher)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))  # an empty hub cache
    url = "https://example.invalid/models/resnet18-f37072fd.pth"
    code, report = _check(capsys, *_nus_args(root, "ablation=A14", f"teacher={teacher}",
                                             f"model.encoder.weights={url}"), "--sample", "1")
    assert code == 1
    assert "**not loadable**" in _row(report, "teacher")[2] and "weights_only" in report
    assert f"the run downloads it from {url}" in _row(report, "encoder ImageNet weights")[2]
    assert report.rstrip().endswith("NOT ready: 1 problems")
    code, report = _check(capsys, *_nus_args(root, "ablation=A14"), "--sample", "1")
    assert code == 1 and "method.teacher is not set" in report


def test_out_file_is_written_and_never_overwritten(nus: tuple[Path, dict[str, Any]],
                                                   tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    root, _ = nus
    out = tmp_path / "report.md"
    code, report = _check(capsys, *_nus_args(root), "--sample", "1", "--out", str(out))
    assert code == 0 and out.read_text() == report
    assert main(["check", *_nus_args(root), "--out", str(out)]) == 2
    assert f"md4all.data: error: --out {out} exists" in capsys.readouterr().err
    assert out.read_text() == report


def _lidar_filename(dataroot: Path, token: str) -> str:
    records = json.loads((dataroot / "v1.0-trainval" / "sample_data.json").read_text())
    return next(r["filename"] for r in records if r["token"] == token)


def test_nuscenes_missing_and_truncated_files(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "nuscenes"
    fx = _nuscenes(root)
    data = root / "trainval"
    by_scene = {(s["scene"], s["index"]): s for s in fx["samples"].values()}
    key = data / by_scene[("scene-a", 1)]["filename"]
    sweep = data / by_scene[("scene-b", 1)]["prev_filename"]
    lidar = data / _lidar_filename(data, by_scene[("scene-v", 0)]["lidar_token"])
    truncated = data / by_scene[("scene-r", 2)]["filename"]
    translation = data / "translated" / "night" / by_scene[("scene-a", 2)]["filename"]
    for path in (key, sweep, lidar, translation):
        path.unlink()
    truncated.write_bytes(truncated.read_bytes()[: truncated.stat().st_size // 2])
    code, report = _check(capsys, *_nus_args(root, "mixing=night"))
    assert code == 1
    problems = report.split("## Problems")[1].split("## Warnings")[0]
    assert f"train, key image: 1 missing: `{key}`" in problems
    assert f"train, context frame: 1 missing: `{sweep}`" in problems
    assert f"val, depth GT: 1 missing: `{lidar}`" in problems
    assert f"train, translation night: 1 missing: `{translation}`" in problems
    assert f"val, key image: 1 undecodable: `{truncated}` (truncated JPEG" in problems
    assert report.rstrip().endswith("NOT ready: 5 problems")
    # mixing.on_missing=skip: the run survives a missing translation, so it is only a warning
    code, report = _check(capsys, *_nus_args(root, "mixing=night", "mixing.on_missing=skip"))
    assert code == 1 and report.rstrip().endswith("NOT ready: 4 problems")
    warnings = report.split("## Warnings")[1]
    assert "translation night: 1 missing (`mixing.on_missing=skip`" in warnings
    assert str(translation) in warnings


def test_robotcar_complete_then_broken(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    info = make_tiny_robotcar(tmp_path / "robotcar", net_size=(H, W))
    root = info.root
    prepare(root, [DAY_SCENE, NIGHT_SCENE], workers=1)
    args = ["dataset=robotcar", f"dataset.root={root}", f"dataset.height={H}",
            f"dataset.width={W}", "mixing=night", f"paths.data_dir={tmp_path / 'data'}",
            f"paths.output_dir={tmp_path / 'out'}", "model.encoder.weights=null"]
    lines = [line.split() for line in
             (root / "splits" / f"{DAY_SCENE}_train_stride_1.txt").read_text().splitlines()]
    skipped = set(filter_path(root, False, False).read_text().split())
    train = [line for line in lines if line[1] not in skipped]
    val = len((root / "splits" / f"{DAY_SCENE}_val_stride_1.txt").read_text().splitlines())
    code, report = _check(capsys, *args)
    assert code == 0, report
    assert _row(report, "train", "**all**")[2:] == [str(len(train)), "16,563"]
    assert _row(report, "train", f"`{filter_path(root, False, False)}`")[2] == str(
        len(lines) - len(train))
    assert _row(report, "val", "day-clear")[2] == str(val)
    assert _row(report, "test", "**all**")[3] == "1,411"
    assert _row(report, "train", "translation night")[2:] == [str(len(train)), "0", "0"]
    assert _row(report, "val", "depth GT")[2] == str(2 * val)
    # a context frame that is no key frame, a val depth cloud, a truncated val key image
    first = int(train[0][0])
    context = root / rgb_relpath(DAY_SCENE, first)
    val_key = int((root / "splits" / f"{DAY_SCENE}_val_stride_1.txt").read_text().split()[1])
    depth = depth_dir(root, DAY_SCENE, False) / f"{val_key}.pcd.bin"
    image = root / rgb_relpath(NIGHT_SCENE, info.frames[NIGHT_SCENE][3])
    assert str(first) not in {line[1] for line in lines}
    context.unlink()
    depth.unlink()
    image.write_bytes(image.read_bytes()[:200])
    code, report = _check(capsys, *args)
    assert code == 1
    problems = report.split("## Problems")[1]
    assert f"train, context frame: 1 missing: `{context}`" in problems
    assert f"val, depth GT: 1 missing: `{depth}`" in problems
    assert f"val, key image: 1 undecodable: `{image}` (truncated PNG" in problems
    assert report.rstrip().endswith("NOT ready: 3 problems")


def test_synthetic_world_counts_and_absent_world(tiny_world: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    counts = json.loads((tiny_world / "world.json").read_text())["counts"]["by_split_condition"]
    base = ["dataset=synthetic", "dataset.world.preset=tiny", f"paths.data_dir={tmp_path}",
            f"paths.output_dir={tmp_path / 'out'}"]
    code, report = _check(capsys, *base, f"dataset.root={tiny_world}", "mixing=night_rain")
    assert code == 0, report
    assert "synthetic world (preset tiny) complete" in report
    for split in ("val", "test"):
        for condition in ("day-clear", "day-rain", "night-clear", "night-rain"):
            expected = counts[f"{split}/{condition}"]["key_frames"]
            assert _row(report, split, condition)[2] == str(expected)
    train = int(_row(report, "train", "**all**")[2])
    dropped = [int(c) for c in _row(report, "train", "speed")[2:]]
    assert train > 0 and train + sum(dropped) == counts["train/day-clear"]["key_frames"]
    assert _row(report, "train", "translation rain")[2:] == [str(train), "0", "0"]
    code, report = _check(capsys, *base, f"dataset.root={tmp_path / 'none'}")
    assert code == 0 and "the synthetic world is not generated yet" in report
    assert "## Key frames" not in report and not (tmp_path / "none").exists()


def test_imagenet_files_are_checked_per_family(nus: tuple[Path, dict[str, Any]], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """The default real-data weights: the used URL not cached is a warning (the run downloads
    it); a local file named for the other family is checked against that family (a problem)."""
    from md4all.models.resnet import ResNetEncoder

    root, _ = nus
    resnet = tmp_path / "resnet18.pth"
    torch.save(ResNetEncoder(18).encoder.state_dict(), resnet)
    args = [a for a in _nus_args(root) if a != "model.encoder.weights=null"]
    code, report = _check(capsys, *args, "--sample", "1")
    assert code == 0, report
    used = _row(report, "encoder ImageNet weights")
    assert used[1].startswith("`weights.resnet18=https://") and "the run downloads" in used[2]
    swapped_file = tmp_path / "b5.pth"  # a ResNet file named for the EfficientNet family
    swapped_file.write_bytes(resnet.read_bytes())
    code, report = _check(capsys, *args, f"weights.resnet18={resnet}",
                          f"weights.efficientnet_b5_ap={swapped_file}", "--sample", "1")
    assert code == 1 and report.rstrip().endswith("NOT ready: 1 problems")
    assert "fits the resnet18 encoder" in _row(report, "encoder ImageNet weights")[2]
    swapped = _row(report, "efficientnet_b5_ap ImageNet weights (not used)")
    assert "**not loadable**" in swapped[2] and "tf_efficientnet_b5_ap-9e82fae8.pth" in swapped[2]
