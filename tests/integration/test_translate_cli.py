"""python -m md4all.translate: layout, resuming, atomic writes, determinism, the manifest."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import DictConfig

from fixtures.robotcar import make_tiny_robotcar
from helpers import run_module
from md4all.config import conf_dir
from md4all.data.mixing import ConditionMixer
from md4all.data.nuscenes import NuScenesDepth
from md4all.data.robotcar.prepare import prepare
from md4all.data.transforms import resize_image
from md4all.io import read_image
from md4all.translate import translate
from md4all.translation.batch import MANIFEST, frame_filenames, translate_split
from md4all.translation.translators import Translator

CAM = Path("samples") / "CAM_FRONT"


@pytest.fixture
def world(tiny_world: Path, tmp_path: Path) -> Path:
    """A private copy of the session's tiny synthetic world (``<data_dir>/synthetic/tiny-seed0``)."""
    copy = tmp_path / "data" / "synthetic" / tiny_world.name
    shutil.copytree(tiny_world, copy)
    return copy


def config(world: Path, *overrides: str) -> DictConfig:
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose("translate", overrides=[
            "dataset=synthetic", "dataset.world.preset=tiny", f"paths.data_dir={world.parents[1]}",
            f"paths.root_dir={world.parents[2]}", "translate.num_workers=0",
            "translate.progress=false", *overrides])


def train_key_frames(world: Path) -> list[str]:
    dataset = NuScenesDepth(world, split="train", conditions=["day-clear"], frame_ids=[0, -1, 1],
                            cache_dir=world.parent / "cache")
    return sorted(r["filenames"]["0"] for r in dataset.samples)


def images_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*.jpg"))}


class Identity(Translator):
    """Returns its input: shows exactly what the pipeline feeds a translator."""

    target = "identity"

    def translate(self, images: torch.Tensor, seeds: Sequence[int] | None = None) -> torch.Tensor:
        return images

    def describe(self) -> dict:
        return {"kind": "test-identity"}


def test_writes_every_easy_training_key_frame_in_the_md4all_layout(world: Path) -> None:
    manifest = translate(config(world, "translator=image_night", "translate.name=night-image",
                                "translate.num_workers=2", "translate.batch_size=3"))
    folder = world / "trainval" / "translated" / "night-image"
    expected = train_key_frames(world)
    assert sorted(images_of(folder)) == expected and len(expected) == 5
    assert all(name.startswith(f"{CAM}/") for name in expected)
    assert all(read_image(folder / n).shape == (64, 128, 3) for n in expected)
    assert manifest["files"] == expected and manifest["complete"]
    assert manifest["size"] == [64, 128] and manifest["translator"]["class"] == "ImageNight"
    assert json.loads((folder / MANIFEST).read_text())["files"] == expected
    # The condition mixer finds them where training reads them.
    mixer = ConditionMixer(["night-image"], x=1.0)
    image, label = mixer.translated_input(world / "trainval", expected[0], "night-image", "day-clear")
    assert image.shape == (64, 128, 3) and label == "night-image-translated"


def test_rerun_skips_existing_outputs(world: Path) -> None:
    cfg = config(world, "translator=image_rain", "translate.name=rain-image")
    translate(cfg)
    folder = world / "trainval" / "translated" / "rain-image"
    removed = folder / train_key_frames(world)[2]
    removed.unlink()
    stamps = {p: p.stat().st_mtime_ns for p in folder.rglob("*.jpg")}
    manifest = translate(cfg)
    assert manifest["counts"]["written"] == 1 and manifest["counts"]["skipped_existing"] == 4
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items()) and removed.is_file()
    assert len(manifest["runs"]) == 2 and manifest["counts"]["files"] == 5


def test_context_frames_too(world: Path) -> None:
    manifest = translate(config(world, "translator=image_night", "translate.name=night-all",
                                "translate.frames=all"))
    names = manifest["files"]
    assert any(n.startswith("sweeps/CAM_FRONT/") for n in names)
    assert set(train_key_frames(world)) < set(names) and len(names) == len(set(names))


def test_a_killed_write_leaves_no_partial_file(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = config(world, "translator=image_night", "translate.name=night-killed",
                 "translate.batch_size=1")
    real_fdopen, jpegs = os.fdopen, {"n": 0}

    class KilledOnThirdImage:
        """A file whose third JPEG write stops half-way, as a killed process would."""

        def __init__(self, file) -> None:
            self.file = file

        def __enter__(self) -> KilledOnThirdImage:
            return self

        def __exit__(self, *exc: object) -> None:
            self.file.close()

        def write(self, data: bytes) -> int:
            if data[:2] == b"\xff\xd8":
                jpegs["n"] += 1
                if jpegs["n"] == 3:
                    self.file.write(data[: len(data) // 2])
                    self.file.flush()
                    raise KeyboardInterrupt("killed mid-write")
            return self.file.write(data)

    def fdopen(fd: int, *args, **kwargs) -> KilledOnThirdImage:
        return KilledOnThirdImage(real_fdopen(fd, *args, **kwargs))

    monkeypatch.setattr(os, "fdopen", fdopen)
    with pytest.raises(KeyboardInterrupt):
        translate(cfg)
    monkeypatch.undo()
    folder = world / "trainval" / "translated" / "night-killed"
    leftovers = [p.name for p in folder.rglob("*") if p.is_file()]
    assert sorted(leftovers) == sorted([*(Path(n).name for n in images_of(folder)), MANIFEST])
    assert len(images_of(folder)) == 2 and not any(n.endswith(".tmp") for n in leftovers)
    partial = json.loads((folder / MANIFEST).read_text())
    assert not partial["complete"] and len(partial["files"]) == 2
    manifest = translate(cfg)  # resumes
    assert manifest["complete"] and manifest["counts"]["written"] == 3
    assert all(read_image(folder / n).shape == (64, 128, 3) for n in manifest["files"])


def test_deterministic_mode_gives_identical_outputs(world: Path, tiny_checkpoint: Path) -> None:
    assert not torch.are_deterministic_algorithms_enabled()
    common = [f"translate.checkpoint={tiny_checkpoint}", "translate.noise=true",
              "translate.deterministic=true"]
    first = translate(config(world, *common, "translate.name=night-gan1", "translate.batch_size=4"))
    second = translate(config(world, *common, "translate.name=night-gan2", "translate.batch_size=1"))
    root = world / "trainval" / "translated"
    assert images_of(root / "night-gan1") == images_of(root / "night-gan2")
    assert len(first["files"]) == 5 and first["identity"] == second["identity"]
    checkpoint = first["translator"]["checkpoint"]
    assert checkpoint["path"] == str(tiny_checkpoint) and len(checkpoint["sha256"]) == 64
    other = translate(config(world, *common, "translate.name=night-gan3", "seed=1"))
    assert images_of(root / "night-gan3") != images_of(root / "night-gan1")  # the noise is on
    assert other["seed"] == 1
    assert not torch.are_deterministic_algorithms_enabled()  # the global state is restored


def test_refuses_a_folder_of_another_translator(world: Path) -> None:
    translate(config(world, "translator=image_night", "translate.name=shared"))
    with pytest.raises(FileExistsError, match="another translator"):
        translate(config(world, "translator=image_rain", "translate.name=shared"))
    manifest = translate(config(world, "translator=image_rain", "translate.name=shared",
                                "translate.overwrite=true"))
    assert manifest["translator"]["class"] == "ImageRain" and manifest["counts"]["written"] == 5


def test_existing_untracked_translations_are_kept_unclaimed(world: Path,
                                                            tiny_checkpoint: Path) -> None:
    night = world / "trainval" / "translated" / "night"  # the world's own translations
    before = images_of(night)
    manifest = translate(config(world, f"translate.checkpoint={tiny_checkpoint}"))
    assert manifest["name"] == "night"  # from the checkpoint's recorded target
    assert manifest["counts"]["written"] == 0 and images_of(night) == before
    assert not (night / MANIFEST).exists()


def test_gan_without_checkpoint_is_refused(world: Path) -> None:
    with pytest.raises(ValueError, match="translate.checkpoint"):
        translate(config(world, "translator=forkgan"))


def test_robotcar_crop_resize_and_layout(tmp_path: Path) -> None:
    root = make_tiny_robotcar(tmp_path / "robotcar").root
    prepare(root)
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("translate", overrides=["dataset=robotcar", f"dataset.root={root}",
                                              f"paths.data_dir={tmp_path}",
                                              "dataset.height=64", "dataset.width=128"])
    factory = instantiate(cfg.data).factories["train"]
    manifest = translate_split(factory, Identity(), "identity", 64, 128, num_workers=0,
                               progress=False)
    assert frame_filenames(factory(), 0) is not None  # reruns skip without reading images
    again = translate_split(factory, Identity(), "identity", 64, 128, num_workers=0,
                            progress=False)
    assert again["counts"]["written"] == 0 and again["files"] == manifest["files"]
    files = manifest["files"]
    assert files and all(f.startswith("2014-12-09-13-21-02/stereo/left_rgb/") for f in files)
    for name in files:
        raw = read_image(root / name)  # 160x120 prepared RGB; the bonnet is the bottom 20 %
        expected = resize_image(np.ascontiguousarray(raw[:96]), 64, 128)
        written = read_image(root / "translated" / "identity" / name)
        assert written.shape == (64, 128, 3) and np.array_equal(written, expected)


@pytest.mark.slow
def test_the_entry_point_runs(world: Path) -> None:
    out = run_module(
        "md4all.translate", "dataset=synthetic", "dataset.world.preset=tiny",
        f"paths.data_dir={world.parents[1]}", "translator=image_rain", "translate.name=rain-cli",
        f"hydra.run.dir={world.parents[2] / 'run'}", cwd=world.parents[2], timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert len(images_of(world / "trainval" / "translated" / "rain-cli")) == 5
