"""Translation-quality metrics (known values) and the paired evaluation on the tiny world."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from md4all.data.conditions import DAY_CLEAR, NIGHT_CLEAR
from md4all.data.synthetic.paired import (
    PairedRenderer,
    scene_frames,
    translated_key_frames,
    world_config,
)
from md4all.data.synthetic.world import plan_scenes
from md4all.translation.quality import (
    SOURCE_ROW,
    SSIM_C1,
    average,
    channel_stats,
    compare,
    default_condition,
    evaluate_pairs,
    histogram_distance,
    main,
    psnr,
    spread,
    ssim,
)


def _grey(level: int, h: int = 24, w: int = 32) -> np.ndarray:
    return np.full((h, w, 3), level, np.uint8)


def _checker(level: int, k: int, h: int = 24, w: int = 32) -> np.ndarray:
    """``level +- k`` in a checkerboard: a noise of exactly ``k`` grey levels, mean ``level``."""
    sign = np.where((np.arange(h)[:, None] + np.arange(w)[None]) % 2 == 0, 1, -1)
    return np.repeat((level + k * sign)[..., None], 3, axis=2).astype(np.uint8)


def _jpeg(image: np.ndarray, quality: int) -> bytes:
    """The bytes the world's writer stores for ``image`` (PIL, 4:4:4)."""
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality, subsampling=0)
    return buf.getvalue()


class TestPSNR:
    def test_identical_is_inf(self) -> None:
        image = np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8)
        assert psnr(image, image.copy()) == math.inf

    @pytest.mark.parametrize("k", [1, 5, 40])
    def test_brightness_shift(self, k: int) -> None:
        assert psnr(_grey(100 + k), _grey(100)) == pytest.approx(20 * math.log10(255 / k),
                                                                 rel=1e-12)

    def test_known_noise_level(self) -> None:
        assert psnr(_checker(128, 7), _grey(128)) == pytest.approx(20 * math.log10(255 / 7),
                                                                   rel=1e-12)
        rng = np.random.default_rng(1)
        noisy = np.clip(np.rint(128 + rng.normal(0, 10, (64, 64, 3))), 0, 255).astype(np.uint8)
        # Rounding adds variance 1/12 to the noise's 100.
        expected = 10 * math.log10(255**2 / (100 + 1 / 12))
        assert psnr(noisy, _grey(128, 64, 64)) == pytest.approx(expected, abs=0.1)

    def test_bad_input_names_what_was_expected(self) -> None:
        with pytest.raises(ValueError, match=r"expected an \[H,W,3\] uint8 RGB image"):
            psnr(_grey(1).astype(np.float32), _grey(1))
        with pytest.raises(ValueError, match="reference is"):
            psnr(_grey(1), _grey(1, 8, 8))


class TestSSIM:
    def test_identical_is_one(self) -> None:
        image = np.random.default_rng(2).integers(0, 256, (20, 30, 3), dtype=np.uint8)
        assert ssim(image, image.copy()) == pytest.approx(1.0, abs=1e-12)

    def test_brightness_shift_of_a_flat_image_is_the_luminance_term(self) -> None:
        a, b = 90.0, 130.0
        expected = (2 * a * b + SSIM_C1) / (a * a + b * b + SSIM_C1)
        assert ssim(_grey(130), _grey(90)) == pytest.approx(expected, rel=1e-9)

    def test_noise_lowers_it_and_inversion_makes_it_negative(self) -> None:
        texture = np.random.default_rng(3).integers(70, 186, (32, 32, 3), dtype=np.uint8)
        noisy = np.clip(texture.astype(int) + np.random.default_rng(4).integers(-60, 61,
                        texture.shape), 0, 255).astype(np.uint8)
        assert 0.0 < ssim(noisy, texture) < 0.9
        assert ssim((255 - texture).astype(np.uint8), texture) < 0.0

    def test_too_small(self) -> None:
        with pytest.raises(ValueError, match="at least 11x11"):
            ssim(_grey(5, 10, 20), _grey(5, 10, 20))


class TestHistogramAndStatistics:
    def test_identical_is_zero(self) -> None:
        image = np.random.default_rng(5).integers(0, 256, (16, 16, 3), dtype=np.uint8)
        assert histogram_distance(image, image.copy()) == 0.0

    @pytest.mark.parametrize("k", [1, 12, 100])
    def test_brightness_shift_is_k_levels(self, k: int) -> None:
        assert histogram_distance(_grey(50 + k), _grey(50)) == pytest.approx(k, abs=1e-9)
        assert histogram_distance(_grey(50), _grey(50 + k)) == pytest.approx(k, abs=1e-9)

    def test_noise_of_k_levels_moves_k(self) -> None:
        assert histogram_distance(_checker(128, 9), _grey(128)) == pytest.approx(9, abs=1e-9)

    def test_channel_mean_and_std(self) -> None:
        image = _checker(128, 9)
        image[..., 0] = 10
        mean, std = channel_stats(image)
        assert mean == pytest.approx([10, 128, 128], abs=1e-12)
        assert std == pytest.approx([0, 9, 9], abs=1e-12)
        shifted = compare(_grey(60), _grey(50))
        assert shifted["mean"] == pytest.approx([60, 60, 60])
        assert shifted["hist_emd"] == pytest.approx(10)

    def test_average_over_frames(self) -> None:
        rows = [compare(_grey(60), _grey(50)), compare(_grey(50), _grey(50))]
        mean = average(rows)
        assert mean["psnr"] == math.inf and mean["hist_emd"] == pytest.approx(5)
        assert mean["mean"] == pytest.approx([55, 55, 55])


def test_spread_and_default_condition() -> None:
    assert spread(9, 3) == [0, 4, 8]
    assert spread(4, 64) == [0, 1, 2, 3] and spread(5, None) == list(range(5))
    assert len(spread(100, 64)) == 64
    with pytest.raises(ValueError, match="--limit"):
        spread(10, 0)
    assert default_condition("night-forkgan") == NIGHT_CLEAR
    with pytest.raises(ValueError, match="dusk=<condition>"):
        default_condition("dusk")


# ---------------------------------------------------------------- paired truth on the world
def test_a_rerendered_frame_is_what_the_writer_wrote(tiny_world: Path) -> None:
    """A real night scene's frame re-rendered at its pose gives the writer's JPEG bytes, twice;
    a translated day-clear frame re-renders to its stored day-clear and night-translation files."""
    config = world_config(tiny_world)
    frames = scene_frames(tiny_world, config)
    night = next(s for s in plan_scenes(config) if s.condition == NIGHT_CLEAR)
    renderer = PairedRenderer(config)
    dataroot = tiny_world / "trainval"
    for frame in (frames[night.name][0], frames[night.name][-1]):
        image = renderer.render(frame, NIGHT_CLEAR)
        assert np.array_equal(image, renderer.render(frame, NIGHT_CLEAR))
        assert _jpeg(image, config.jpeg_quality) == (dataroot / frame.filename).read_bytes()
    key = translated_key_frames(tiny_world, config)[-1]
    assert key.scene.condition == DAY_CLEAR and key.filename.startswith("samples/")
    day = renderer.render(key, DAY_CLEAR)
    stored = dataroot / key.filename
    assert _jpeg(day, config.jpeg_quality) == stored.read_bytes()
    assert psnr(np.asarray(Image.open(stored)), day) > 35.0  # up to the JPEG error
    translated = dataroot / "translated" / "night" / key.filename
    assert _jpeg(renderer.translate(key, "night"), config.jpeg_quality) == translated.read_bytes()


def test_the_renderers_translation_beats_the_source_against_the_truth(tiny_world: Path) -> None:
    result = evaluate_pairs(tiny_world, limit=3, progress=False)
    assert result["frames"] == 3 and set(result["conditions"]) == {"night-clear", "day-rain"}
    night = result["conditions"]["night-clear"]
    source, translated = night["rows"][SOURCE_ROW], night["rows"]["night"]
    assert translated["psnr"] > source["psnr"] + 3.0
    assert translated["hist_emd"] < 0.5 * source["hist_emd"]
    assert np.mean(translated["mean"]) < 0.5 * np.mean(source["mean"])  # night is dark
    truth = night["truth"]["mean"]
    assert abs(np.mean(translated["mean"]) - np.mean(truth)) < abs(
        np.mean(source["mean"]) - np.mean(truth))


def test_the_cli_writes_the_table_and_refuses_to_overwrite(
        tiny_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "quality.md"
    grid = tmp_path / "quality.png"
    args = ["--world", str(tiny_world), "--translation", "night", "--limit", "1",
            "--no-progress", "--out", str(out), "--grid", str(grid)]
    assert main(args) == 0
    picture = np.asarray(Image.open(grid))  # 4 frames x (source, night-clear truth, night)
    assert picture.shape[0] >= 4 * 64 and picture.shape[1] >= 3 * 128
    table = out.read_text()
    assert table in capsys.readouterr().out
    assert "| night-clear | night |" in table and f"| night-clear | {SOURCE_ROW} |" in table
    numbers = json.loads(out.with_suffix(".json").read_text())
    assert numbers["frames"] == 1 and "day-rain" not in numbers["conditions"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{out} exists; refusing to overwrite" in err
    assert out.read_text() == table
    out.unlink()
    out.with_suffix(".json").unlink()
    assert main(args) == 2  # the picture is never overwritten either
    assert "--grid" in capsys.readouterr().err and not out.exists()
    assert main(["--world", str(tiny_world), "--translation", "night-nosuch", "--limit", "1",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "translated/night-nosuch: no such translation folder" in err


def test_frames_some_translation_lacks_are_left_out(tiny_world: Path, tmp_path: Path) -> None:
    """md4all.translate skips static frames: only frames every translation has are scored."""
    import shutil

    world = shutil.copytree(tiny_world, tmp_path / "world")
    config = world_config(world)
    keys = translated_key_frames(world, config)
    night = world / "trainval" / "translated" / "night"
    partial = world / "trainval" / "translated" / "night-partial"
    for frame in keys[::2]:
        (partial / frame.filename).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(night / frame.filename, partial / frame.filename)
    both = evaluate_pairs(world, [("night", NIGHT_CLEAR), ("night-partial", NIGHT_CLEAR)],
                          limit=None, progress=False)
    assert both["frames"] == len(keys[::2]) < len(keys)
    rows = both["conditions"][NIGHT_CLEAR]["rows"]
    assert rows["night"] == rows["night-partial"]  # the same files on the same frames
    assert evaluate_pairs(world, [("night", NIGHT_CLEAR)], limit=None,
                          progress=False)["frames"] == len(keys)
    for frame in keys[::2]:
        (partial / frame.filename).unlink()
    with pytest.raises(ValueError, match="no day-clear training key frame has a translation"):
        evaluate_pairs(world, [("night-partial", NIGHT_CLEAR)], progress=False)
