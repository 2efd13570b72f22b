"""Image corruptions of the robust-depth benchmarks (ImageNet-C's definitions as KITTI-C, the
RoboDepth benchmark, uses them, plus RoboDepth's own dark, colour quantisation and ISO noise).

Each corruption maps an RGB image ``[H,W,3]`` float in [0, 1] and a severity 1-5 to an image of
the same shape, drawing its randomness from the ``numpy.random.Generator`` it is given, so that
a benchmark seeds every (image, corruption, severity) on its own (:func:`corruption_seed`).
The parameters per severity are the published ones (Hendrycks & Dietterich 2019, ImageNet-C;
Kong et al. 2023, RoboDepth); the implementations are md4all's own, for any image size. Issue
22 lists 18 corruptions; this module holds the ones written so far (:data:`CORRUPTIONS`), each
with a known-value test (tests/unit/eval/test_corruptions.py). Not yet: fog, frost, snow,
motion, glass and zoom blur, elastic transform; and the evaluation over them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import cv2
import numpy as np

Corruption = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]

#: ImageNet-C's noise levels (the standard deviation of Gaussian noise, images in [0, 1]).
GAUSSIAN_SIGMA = (0.08, 0.12, 0.18, 0.26, 0.38)
#: ImageNet-C's shot noise: photons per unit intensity.
SHOT_PHOTONS = (60, 25, 12, 5, 3)
#: ImageNet-C's impulse noise: the fraction of values set to 0 or 1.
IMPULSE_AMOUNT = (0.03, 0.06, 0.09, 0.17, 0.27)
BRIGHTNESS_SHIFT = (0.1, 0.2, 0.3, 0.4, 0.5)
CONTRAST_FACTOR = (0.4, 0.3, 0.2, 0.1, 0.05)
PIXELATE_FACTOR = (0.6, 0.5, 0.4, 0.3, 0.25)
JPEG_QUALITY = (25, 18, 15, 10, 7)
#: ImageNet-C's defocus blur: (disk radius in pixels, the anti-aliasing Gaussian's sigma).
DEFOCUS = ((3, 0.1), (4, 0.5), (6, 0.5), (8, 0.5), (10, 0.5))
#: RoboDepth's dark: the brightest value after a gamma-2 stretch; then shot and Gaussian noise
#: at a tenth of ImageNet-C's (10x the photons, 0.1x the sigma).
DARK_CEILING = (0.60, 0.50, 0.40, 0.30, 0.20)
#: RoboDepth's ISO noise: shot noise at 25 photons, then Gaussian noise at 0.7x ImageNet-C's.
ISO_PHOTONS = 25
ISO_SIGMA_FACTOR = 0.7


def _level(table: tuple, severity: int):
    if severity not in (1, 2, 3, 4, 5):
        raise ValueError(f"severity must be 1-5, got {severity}")
    return table[severity - 1]


def gaussian_noise(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """``x + N(0, sigma)``, clipped."""
    sigma = _level(GAUSSIAN_SIGMA, severity)
    return np.clip(x + rng.normal(scale=sigma, size=x.shape), 0.0, 1.0)


def _shot(x: np.ndarray, photons: float, rng: np.random.Generator) -> np.ndarray:
    return np.clip(rng.poisson(x * photons) / photons, 0.0, 1.0)


def shot_noise(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """``Poisson(x * photons) / photons``, clipped."""
    return _shot(x, _level(SHOT_PHOTONS, severity), rng)


def impulse_noise(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Salt and pepper: a fraction ``amount`` of the values (each channel on its own) set to
    0 or 1 with equal chance."""
    amount = _level(IMPULSE_AMOUNT, severity)
    hit = rng.random(x.shape) < amount
    salt = rng.random(x.shape) < 0.5
    return np.where(hit, salt.astype(x.dtype), x)


def iso_noise(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """RoboDepth's ISO noise: shot noise (25 photons), then Gaussian noise of 0.7x ImageNet-C's
    sigma, clipped."""
    sigma = ISO_SIGMA_FACTOR * _level(GAUSSIAN_SIGMA, severity)
    x = _shot(x, ISO_PHOTONS, rng)
    return np.clip(x + rng.normal(scale=sigma, size=x.shape), 0.0, 1.0)


def dark(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """RoboDepth's low light: ``((x - min) / (max - min))^2 * ceiling``, then shot noise at 10x
    ImageNet-C's photons and Gaussian noise at 0.1x its sigma, clipped."""
    ceiling = _level(DARK_CEILING, severity)
    low, high = float(x.min()), float(x.max())
    scaled = ((x - low) / max(high - low, 1e-12)) ** 2 * ceiling
    noisy = _shot(scaled, 10 * SHOT_PHOTONS[severity - 1], rng)
    sigma = 0.1 * GAUSSIAN_SIGMA[severity - 1]
    return np.clip(noisy + rng.normal(scale=sigma, size=x.shape), 0.0, 1.0)


def brightness(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """HSV value ``V + shift`` (clipped) at the same hue and saturation: every pixel's RGB
    scaled by ``V' / V``; a black pixel (no hue) becomes grey ``V'``."""
    shift = _level(BRIGHTNESS_SHIFT, severity)
    value = x.max(axis=-1, keepdims=True)
    brighter = np.clip(value + shift, 0.0, 1.0)
    ratio = np.divide(brighter, value, out=np.zeros_like(value), where=value > 0)
    return np.where(value > 0, x * ratio, brighter)


def contrast(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Each channel pulled towards its image mean: ``(x - mean) * factor + mean``."""
    factor = _level(CONTRAST_FACTOR, severity)
    means = x.mean(axis=(0, 1), keepdims=True)
    return np.clip((x - means) * factor + means, 0.0, 1.0)


def color_quant(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """RoboDepth's colour quantisation: the 8-bit image posterised to ``6 - severity`` bits
    per channel (5 ... 1: the low bits cleared)."""
    bits = 6 - _level((1, 2, 3, 4, 5), severity)
    mask = np.uint8((0xFF << (8 - bits)) & 0xFF)
    return (_to_uint8(x) & mask).astype(np.float64) / 255.0


def _to_uint8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)


def pixelate(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Area-downsampled to ``factor`` of the size, then back up by pixel replication."""
    factor = _level(PIXELATE_FACTOR, severity)
    height, width = x.shape[:2]
    small = cv2.resize(x, (max(1, int(width * factor)), max(1, int(height * factor))),
                       interpolation=cv2.INTER_AREA)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_NEAREST)


def jpeg_compression(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """The 8-bit image JPEG-encoded at ``quality`` (libjpeg through OpenCV) and decoded."""
    quality = _level(JPEG_QUALITY, severity)
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(_to_uint8(x), cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV could not JPEG-encode the image")
    decoded = cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return decoded.astype(np.float64) / 255.0


def disk_kernel(radius: int, alias_sigma: float) -> np.ndarray:
    """ImageNet-C's defocus kernel: a disk of ``radius`` on a grid of at least 17x17, summing
    to one, smoothed by a Gaussian of ``alias_sigma`` (3x3 window, 5x5 above radius 8)."""
    half = max(8, radius)
    axis = np.arange(-half, half + 1)
    xx, yy = np.meshgrid(axis, axis)
    disk = (xx**2 + yy**2 <= radius**2).astype(np.float32)
    disk /= disk.sum()
    window = (3, 3) if radius <= 8 else (5, 5)
    return cv2.GaussianBlur(disk, window, sigmaX=alias_sigma)


def defocus_blur(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Each channel convolved with :func:`disk_kernel` (mirrored borders), clipped."""
    radius, alias_sigma = _level(DEFOCUS, severity)
    kernel = disk_kernel(radius, alias_sigma)
    blurred = cv2.filter2D(x.astype(np.float32), -1, kernel, borderType=cv2.BORDER_REFLECT_101)
    return np.clip(blurred.astype(np.float64), 0.0, 1.0)


#: The corruptions written so far, by the benchmark's names.
CORRUPTIONS: dict[str, Corruption] = {
    "brightness": brightness,
    "dark": dark,
    "contrast": contrast,
    "defocus_blur": defocus_blur,
    "color_quant": color_quant,
    "gaussian_noise": gaussian_noise,
    "impulse_noise": impulse_noise,
    "shot_noise": shot_noise,
    "iso_noise": iso_noise,
    "pixelate": pixelate,
    "jpeg_compression": jpeg_compression,
}


def corruption_seed(image_id: str, name: str, severity: int, base: int = 0) -> int:
    """A seed per (image, corruption, severity): the same corrupted image in every run, on
    every machine, whatever the order the benchmark visits them in."""
    digest = hashlib.sha256(f"{base}|{image_id}|{name}|{severity}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def corrupt(image: np.ndarray, name: str, severity: int, seed: int) -> np.ndarray:
    """``image`` ``[H,W,3]`` in [0, 1] corrupted by ``name`` at ``severity``, seeded."""
    if name not in CORRUPTIONS:
        raise ValueError(f"unknown corruption {name!r}: one of {sorted(CORRUPTIONS)}")
    if image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(f"image must be [H,W,3], got {list(image.shape)}")
    x = np.asarray(image, dtype=np.float64)
    return CORRUPTIONS[name](x, severity, np.random.default_rng(seed))
