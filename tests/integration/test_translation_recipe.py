"""python -m md4all.translation.recipe end to end on a copy of the tiny world: domain lists,
a tiny ForkGAN, its translations next to the renderer's, the paired quality table; a rerun
keeps everything; (slow) retraining is refused over the old translations unless asked."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from helpers import run_module
from md4all.io import read_image
from md4all.translation.batch import read_manifest


def _recipe(out: Path, data: Path, *extra: str) -> tuple[int, str]:
    result = run_module(
        "md4all.translation.recipe", "--out", str(out), "--job", "forkgan:night",
        "--preset", "tiny", "--batch-size", "2", "--quality-frames", "2",
        "--set", f"paths.data_dir={data}", "--set", "dataset.world.preset=tiny",
        "--train-set", "translate.preview_size=1", *extra, cwd=out.parent)
    return result.returncode, result.stdout + result.stderr


def test_the_recipe_end_to_end(tiny_world: Path, tmp_path: Path) -> None:
    data = tmp_path / "data"
    world = shutil.copytree(tiny_world, data / "synthetic" / "tiny-seed0")
    renderer_night = sorted((world / "trainval" / "translated" / "night").rglob("*.jpg"))
    before = {p: p.read_bytes() for p in renderer_night}
    out = tmp_path / "recipe"
    code, output = _recipe(out, data, "--train-set", "trainer.max_steps=10")
    assert code == 0, output
    day = (out / "domains" / "day-clear.txt").read_text().splitlines()
    night = (out / "domains" / "night.txt").read_text().splitlines()
    assert day and night and not set(day) & set(night)
    assert all("/samples/CAM_FRONT/" in line for line in day + night)
    finished = json.loads((out / "translators.json").read_text())
    assert finished == {"forkgan-night": str(out / "forkgan-night" / "checkpoints" / "last.ckpt")}
    folder = world / "trainval" / "translated" / "night-forkgan"
    manifest = read_manifest(folder)
    assert manifest is not None and manifest["complete"]
    assert len(manifest["files"]) == len(day)   # every listed day-clear key frame, once
    assert {p: p.read_bytes() for p in renderer_night} == before  # the renderer's are untouched
    table = (out / "quality.md").read_text()
    assert "| night-clear | night-forkgan |" in table and "| night-clear | night |" in table
    picture = read_image(out / "quality.png")  # 2 frames: source, truth, renderer, ForkGAN
    assert picture.shape[0] > 2 * 64 and picture.shape[1] > 4 * 128

    # A rerun trains nothing, re-translates nothing and keeps the table.
    stamps = {p: p.stat().st_mtime_ns for p in folder.rglob("*.jpg")}
    code, output = _recipe(out, data, "--train-set", "trainer.max_steps=10")
    assert code == 0, output
    assert not (out / "forkgan-night-attempt2").exists()
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*.jpg")} == stamps
    assert (out / "quality.md").read_text() == table


@pytest.mark.slow
def test_retrained_translators_do_not_overwrite_translations_unless_asked(
        tiny_world: Path, tmp_path: Path) -> None:
    data = tmp_path / "data"
    world = shutil.copytree(tiny_world, data / "synthetic" / "tiny-seed0")
    code, output = _recipe(tmp_path / "recipe", data, "--train-set", "trainer.max_steps=5",
                           "--quality-frames", "0")
    assert code == 0, output
    folder = world / "trainval" / "translated" / "night-forkgan"
    manifest = read_manifest(folder)
    stamps = {p: p.stat().st_mtime_ns for p in folder.rglob("*.jpg")}
    # Retrained (a second recipe folder): another generator, refused over the old folder ...
    other = tmp_path / "recipe2"
    code, output = _recipe(other, data, "--train-set", "trainer.max_steps=5",
                           "--quality-frames", "0")
    assert code == 2 and "translating with forkgan-night failed" in output
    assert "translate-night-forkgan.log" in output
    assert "holds translations by another translator" in (
        other / "logs" / "translate-night-forkgan.log").read_text()
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*.jpg")} == stamps
    # ... unless asked.
    code, output = _recipe(other, data, "--train-set", "trainer.max_steps=5",
                           "--quality-frames", "0", "--overwrite-translations")
    assert code == 0, output
    assert read_manifest(folder)["identity"] != manifest["identity"]
