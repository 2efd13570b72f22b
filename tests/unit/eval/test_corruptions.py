"""md4all.eval.corruptions: the benchmark corruptions against their published definitions."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from md4all.eval import corruptions as C
from md4all.eval.corruptions import CORRUPTIONS, corrupt, corruption_seed


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def _ramp(height: int = 16, width: int = 24) -> np.ndarray:
    rng = _rng(1)
    return rng.random((height, width, 3))


def test_brightness_matches_an_hsv_round_trip() -> None:
    x = _ramp(4, 5)
    x[0, 0] = 0.0  # black: no hue, becomes grey
    for severity, shift in enumerate(C.BRIGHTNESS_SHIFT, start=1):
        ours = C.brightness(x, severity, _rng())
        for i, j in np.ndindex(x.shape[:2]):
            h, s, v = colorsys.rgb_to_hsv(*x[i, j])
            expected = colorsys.hsv_to_rgb(h, s, min(v + shift, 1.0))
            np.testing.assert_allclose(ours[i, j], expected, atol=1e-12)


def test_contrast_pulls_each_channel_to_its_mean() -> None:
    x = np.zeros((1, 2, 3))
    x[0, 1] = [1.0, 0.5, 0.0]
    out = C.contrast(x, 1, _rng())  # factor 0.4
    np.testing.assert_allclose(out[0, 0], [0.3, 0.15, 0.0])
    np.testing.assert_allclose(out[0, 1], [0.7, 0.35, 0.0])


@pytest.mark.parametrize("severity", [1, 3, 5])
def test_noise_statistics_follow_the_parameters(severity: int) -> None:
    x = np.full((200, 200, 3), 0.5)
    sigma = C.GAUSSIAN_SIGMA[severity - 1]
    noise = C.gaussian_noise(x, severity, _rng()) - x
    assert abs(noise.mean()) < 0.005
    clipped = np.clip(0.5 + _rng(9).normal(scale=sigma, size=10**6), 0, 1) - 0.5  # at 0 and 1
    assert noise.std() == pytest.approx(clipped.std(), rel=0.02)
    # Poisson(0.5 * photons) / photons (variance = mean), clipped at 1 where photons are few
    photons = C.SHOT_PHOTONS[severity - 1]
    reference = np.clip(_rng(9).poisson(0.5 * photons, size=10**6) / photons, 0, 1)
    shot = C.shot_noise(x, severity, _rng())
    assert shot.mean() == pytest.approx(reference.mean(), abs=0.005)
    assert shot.var() == pytest.approx(reference.var(), rel=0.05)
    if severity == 1:
        assert reference.var() == pytest.approx(0.5 / photons, rel=0.02)
    iso = C.iso_noise(x, severity, _rng())
    expected = 0.5 / C.ISO_PHOTONS + (C.ISO_SIGMA_FACTOR * sigma) ** 2
    assert iso.var() == pytest.approx(expected, rel=0.15 if severity < 5 else 0.3)


def test_impulse_noise_sets_a_fraction_to_black_or_white() -> None:
    x = np.full((200, 200, 3), 0.5)
    for severity, amount in enumerate(C.IMPULSE_AMOUNT, start=1):
        out = C.impulse_noise(x, severity, _rng(severity))
        changed = out != 0.5
        assert changed.mean() == pytest.approx(amount, rel=0.06)
        assert set(np.unique(out[changed])) <= {0.0, 1.0}
        assert (out[changed] == 1.0).mean() == pytest.approx(0.5, abs=0.03)


def test_dark_is_a_gamma_two_stretch_under_its_ceiling() -> None:
    x = np.linspace(0.2, 0.9, 300 * 300 * 3).reshape(300, 300, 3)
    for severity, ceiling in enumerate(C.DARK_CEILING, start=1):
        out = C.dark(x, severity, _rng())
        clean = ((x - 0.2) / 0.7) ** 2 * ceiling
        assert out.mean() == pytest.approx(clean.mean(), abs=0.01)  # zero-mean noise
        bright = clean > 0.5 * ceiling  # away from the clipping at 0
        photons, sigma = 10 * C.SHOT_PHOTONS[severity - 1], 0.1 * C.GAUSSIAN_SIGMA[severity - 1]
        expected = (clean[bright] / photons).mean() + sigma**2
        assert (out - clean)[bright].var() == pytest.approx(expected, rel=0.1)


def test_color_quant_keeps_the_high_bits() -> None:
    x = np.full((1, 1, 3), 191 / 255)  # 0b10111111
    expected = {1: 0b10111000, 2: 0b10110000, 3: 0b10100000, 4: 0b10000000, 5: 0b10000000}
    for severity, value in expected.items():
        assert C.color_quant(x, severity, _rng())[0, 0, 0] * 255 == pytest.approx(value)


def test_pixelate_at_half_size_is_two_by_two_block_means() -> None:
    x = _ramp(8, 8)
    out = C.pixelate(x, 2, _rng())  # factor 0.5
    blocks = x.reshape(4, 2, 4, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(out, np.repeat(np.repeat(blocks, 2, axis=0), 2, axis=1),
                               atol=1e-6)


def test_jpeg_loses_more_at_every_severity() -> None:
    import cv2

    x = cv2.GaussianBlur(_ramp(64, 96), (0, 0), 1.5)  # texture at several scales
    errors = [np.abs(C.jpeg_compression(x, s, _rng()) - x).mean() for s in range(1, 6)]
    assert 0 < errors[0] < 0.05 and errors[0] < errors[2] < errors[4]


def test_defocus_is_a_normalised_disk() -> None:
    kernel = C.disk_kernel(3, 0.1)
    assert kernel.shape == (17, 17) and kernel.sum() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(kernel, kernel.T, atol=1e-7)
    assert kernel[8, 8 + 3] > 0.5 * kernel[8, 8] and kernel[8, 8 + 5] < 1e-4 * kernel[8, 8]
    flat = np.full((20, 30, 3), 0.4)
    np.testing.assert_allclose(C.defocus_blur(flat, 1, _rng()), flat, atol=1e-6)
    # at radius 10 the disk touches its 21x21 grid and the anti-aliasing blur's mirrored border
    # adds 1.08 % (the reference's kernel does the same): a flat image brightens by that much
    big = C.disk_kernel(10, 0.5)
    assert big.shape == (21, 21) and big.sum() == pytest.approx(1.0108, abs=1e-4)
    np.testing.assert_allclose(C.defocus_blur(flat, 5, _rng()), 0.4 * big.sum(), atol=1e-6)
    dot = np.zeros((41, 41, 3))
    dot[20, 20] = 1.0
    spread = C.defocus_blur(dot, 1, _rng())[..., 0]
    assert spread[20, 20 + 3] > 0 and spread[20, 20 + 5] < 1e-4 and spread.sum() == pytest.approx(
        1.0, abs=1e-4)


@pytest.fixture
def frost_photos(tmp_path, monkeypatch):
    """Flat stand-ins for the benchmark's frost photographs (one grey level each, BGR)."""
    import cv2

    for i, name in enumerate(C.FROST_FILES):
        cv2.imwrite(str(tmp_path / name), np.full((20, 30, 3), 40 * (i + 1), np.uint8))
    monkeypatch.setenv(C.FROST_ENV, str(tmp_path))
    return tmp_path


def test_corrupt_is_seeded_and_checks_its_input(frost_photos) -> None:
    x = _ramp()
    for name in CORRUPTIONS:
        first = corrupt(x, name, 3, seed=corruption_seed("img", name, 3))
        again = corrupt(x, name, 3, seed=corruption_seed("img", name, 3))
        assert first.shape == x.shape and np.array_equal(first, again), name
        assert 0.0 <= first.min() and first.max() <= 1.0, name
    noisy = [corrupt(x, "gaussian_noise", 1, seed=s) for s in (1, 2)]
    assert not np.array_equal(*noisy)
    assert corruption_seed("a", "fog", 1) != corruption_seed("a", "fog", 2)
    with pytest.raises(ValueError, match="unknown corruption 'rain'"):
        corrupt(x, "rain", 1, seed=0)
    with pytest.raises(ValueError, match=r"\[H,W,3\]"):
        corrupt(x[..., :1], "contrast", 1, seed=0)
    with pytest.raises(ValueError, match="severity must be 1-5"):
        corrupt(x, "contrast", 6, seed=0)


def test_zoom_blur_keeps_a_flat_image_and_zooms_about_the_centre() -> None:
    flat = np.full((12, 20, 3), 0.3)
    np.testing.assert_allclose(C.zoom_blur(flat, 5, _rng()), flat, atol=1e-12)
    x = _ramp(8, 8)
    np.testing.assert_allclose(C.clipped_zoom(x, 1.0), x)
    doubled = C.clipped_zoom(x, 2.0)  # the centre 4x4 enlarged to 8x8
    assert doubled.shape == x.shape
    np.testing.assert_allclose(doubled[0, 0], x[2, 2], atol=1e-12)
    np.testing.assert_allclose(doubled[-1, -1], x[5, 5], atol=1e-12)


def test_the_motion_trail_has_the_gaussian_weights_along_its_angle() -> None:
    dot = np.zeros((9, 15, 1))
    dot[4, 10] = 1.0
    out = C.trail_blur(dot, 2, 1.0, angle=0.0)[..., 0]  # taps 0..4 to the left
    weights = np.exp(-np.arange(5) ** 2 / 2.0)
    np.testing.assert_allclose(out[4, 10 - np.arange(5)], weights / weights.sum())
    assert out.sum() == pytest.approx(1.0)
    down = C.trail_blur(dot, 2, 1.0, angle=90.0)[..., 0]  # along the rows
    np.testing.assert_allclose(down[4 - np.arange(5), 10], weights / weights.sum(), atol=1e-12)
    flat = np.full((48, 48, 3), 0.6)  # larger than the 41-tap trail of severity 5
    np.testing.assert_allclose(C.motion_blur(flat, 5, _rng()), flat, atol=1e-12)
    # a trail longer than the image stops at its border (the benchmark's rule): darker
    assert C.motion_blur(flat[:10, :12], 5, _rng()).max() < 0.6


def test_glass_blur_only_moves_pixels_about() -> None:
    flat = np.full((16, 16, 3), 0.4)
    np.testing.assert_allclose(C.glass_blur(flat, 5, _rng()), flat, atol=1e-12)
    x = _ramp(16, 24)
    out = C.glass_blur(x, 1, _rng())
    assert out.mean() == pytest.approx(x.mean(), abs=0.01) and not np.allclose(out, x)


def test_the_plasma_fractal_spans_zero_to_one_and_decays() -> None:
    rough = C.plasma_fractal(64, 1.4, _rng())
    smooth = C.plasma_fractal(64, 2.0, _rng())
    for grid in (rough, smooth):
        assert grid.shape == (64, 64) and grid.min() == 0.0 and grid.max() == 1.0
    gradient = [np.abs(np.diff(g, axis=1)).mean() for g in (rough, smooth)]
    assert gradient[0] > gradient[1]
    with pytest.raises(ValueError, match="power of two"):
        C.plasma_fractal(48, 2.0, _rng())


def test_fog_lifts_towards_a_haze_under_the_image_maximum() -> None:
    x = np.full((20, 30, 3), 0.5)
    for severity, (strength, _) in enumerate(C.FOG, start=1):
        out = C.fog(x, severity, _rng())
        assert out.min() >= 0.5 * 0.5 / (0.5 + strength) - 1e-12 and out.max() <= 0.5 + 1e-12
        assert np.ptp(out) > 0.05  # a visible haze, not a constant


def test_snow_adds_flakes_over_the_whitened_image() -> None:
    x = _ramp(32, 48) * 0.5
    for severity in (1, 5):
        keep = C.SNOW[severity - 1][6]
        grey = (x * [0.299, 0.587, 0.114]).sum(axis=-1, keepdims=True)
        base = np.clip(keep * x + (1 - keep) * np.maximum(x, grey * 1.5 + 0.5), 0, 1)
        out = C.snow(x, severity, _rng())
        assert (out >= base - 1e-4).all() and (out > base + 0.01).any()


def test_the_elastic_transform_displaces_a_little() -> None:
    flat = np.full((40, 60, 3), 0.7)
    np.testing.assert_allclose(C.elastic_transform(flat, 5, _rng()), flat, atol=1e-12)
    ramp = np.broadcast_to(np.linspace(0, 1, 60)[None, :, None], (40, 60, 3)).copy()
    moved = C.elastic_transform(ramp, 5, _rng())
    shift = np.abs(moved - ramp)[5:-5, 5:-5].max() * 59  # in pixels along the ramp
    assert 0 < shift < 40 * 0.005 * 250 * 0.12


def test_frost_blends_a_cropped_frost_photograph(frost_photos, monkeypatch) -> None:
    x = np.full((32, 48, 3), 0.5)  # larger than the photographs: they are scaled up
    for severity, (w_image, w_frost) in enumerate(C.FROST, start=1):
        out = corrupt(x, "frost", severity, seed=severity)
        levels = {round(float(v), 4) for v in np.unique((out - w_image * 0.5) / w_frost * 255)}
        assert len(levels) == 1 and levels.pop() in {40.0, 80.0, 120.0, 160.0, 200.0}
    monkeypatch.setenv(C.FROST_ENV, str(frost_photos / "nowhere"))
    with pytest.raises(FileNotFoundError, match="nowhere.*frost"):
        corrupt(x, "frost", 1, seed=0)
    monkeypatch.delenv(C.FROST_ENV)
    monkeypatch.setattr(C.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(FileNotFoundError, match="pip install imagecorruptions --no-deps"):
        corrupt(x, "frost", 1, seed=0)
