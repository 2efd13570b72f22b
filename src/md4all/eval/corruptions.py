"""Image corruptions of the robust-depth benchmarks (ImageNet-C's definitions as KITTI-C, the
RoboDepth benchmark, uses them, plus RoboDepth's own dark, colour quantisation and ISO noise).

Each corruption maps an RGB image ``[H,W,3]`` float in [0, 1] and a severity 1-5 to an image of
the same shape, drawing its randomness from the ``numpy.random.Generator`` it is given, so that
a benchmark seeds every (image, corruption, severity) on its own (:func:`corruption_seed`).
The parameters per severity are the published ones (Hendrycks & Dietterich 2019, ImageNet-C;
Kong et al. 2023, RoboDepth); the implementations are md4all's own, for any image size. Issue
22 lists 18 corruptions; this module holds the ones written so far (:data:`CORRUPTIONS`), each
with a known-value test (tests/unit/eval/test_corruptions.py). Frost blends the benchmark's
frost photographs, which md4all does not ship (:func:`frost_folder`). Not yet: the evaluation
over them (issue 22).
Outputs are float; the benchmark stores 8-bit PNGs (a difference below 1/255).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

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


#: ImageNet-C's zoom blur: the zoom factors averaged with the image.
ZOOM_FACTORS = (np.arange(1, 1.11, 0.01), np.arange(1, 1.16, 0.01), np.arange(1, 1.21, 0.02),
                np.arange(1, 1.26, 0.02), np.arange(1, 1.31, 0.03))
#: ImageNet-C's motion blur: (radius, sigma) of the one-sided Gaussian trail (2 radius + 1 taps).
MOTION = ((10, 3), (15, 5), (15, 8), (15, 12), (20, 15))
#: ImageNet-C's glass blur: (Gaussian sigma, largest pixel displacement, shuffling passes).
GLASS = ((0.7, 1, 2), (0.9, 2, 1), (1, 2, 3), (1.1, 3, 2), (1.5, 4, 2))
#: ImageNet-C's fog: (the fractal's strength, its wibble decay).
FOG = ((1.5, 2), (2.0, 2), (2.5, 1.7), (2.5, 1.5), (3.0, 1.4))
#: ImageNet-C's snow: (flake mean, flake sigma, zoom, threshold, blur radius, blur sigma, the
#: image's weight against its whitened copy).
SNOW = ((0.1, 0.3, 3, 0.5, 10, 4, 0.8), (0.2, 0.3, 2, 0.5, 12, 4, 0.7),
        (0.55, 0.3, 4, 0.9, 12, 8, 0.7), (0.55, 0.3, 4.5, 0.85, 12, 8, 0.65),
        (0.55, 0.3, 2.5, 0.85, 12, 12, 0.55))
#: The elastic transform of imagecorruptions (any image size): the displacement field's gain;
#: its smoothing sigma is 1 % of each side, its raw amplitude 0.5 % of the height.
ELASTIC_ALPHA = (250 * 0.05, 250 * 0.065, 250 * 0.085, 250 * 0.1, 250 * 0.12)


def clipped_zoom(x: np.ndarray, factor: float) -> np.ndarray:
    """The centre ``1/factor`` of ``x`` ``[H,W,C]`` enlarged by ``factor`` (bilinear), cut to
    ``[H,W]`` from its top-left (as the benchmark's helper)."""
    height, width = x.shape[:2]
    crop_h, crop_w = int(np.ceil(height / factor)), int(np.ceil(width / factor))
    top, left = (height - crop_h) // 2, (width - crop_w) // 2
    zoomed = ndimage.zoom(x[top:top + crop_h, left:left + crop_w], (factor, factor, 1), order=1)
    return zoomed[:height, :width]


def zoom_blur(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """The mean of the image and its :func:`clipped_zoom` at every factor."""
    factors = _level(ZOOM_FACTORS, severity)
    total = x.copy()
    for factor in factors:
        total += clipped_zoom(x, float(factor))
    return np.clip(total / (len(factors) + 1), 0.0, 1.0)


def _shifted(x: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``x`` moved by ``(dx, dy)`` pixels, the uncovered border repeating the edge."""
    height, width = x.shape[:2]
    rows = np.clip(np.arange(height) - dy, 0, height - 1)
    cols = np.clip(np.arange(width) - dx, 0, width - 1)
    return x[rows][:, cols]


def trail_blur(x: np.ndarray, radius: int, sigma: float, angle: float) -> np.ndarray:
    """A one-sided motion trail: the weighted sum of ``x`` moved by 0 ... 2 radius pixels
    along ``angle`` (degrees), weights ``exp(-i^2 / 2 sigma^2)`` normalised (the benchmark's
    replacement of ImageMagick's motion blur)."""
    taps = 2 * radius + 1
    weights = np.exp(-np.arange(taps) ** 2 / (2.0 * sigma**2))
    weights /= weights.sum()
    sin, cos = np.sin(np.deg2rad(angle)), np.cos(np.deg2rad(angle))
    out = np.zeros_like(x)
    for i, weight in enumerate(weights):
        dy, dx = -int(np.ceil(i * sin - 0.5)), -int(np.ceil(i * cos - 0.5))
        if abs(dy) >= x.shape[0] or abs(dx) >= x.shape[1]:
            break  # the trail left the image
        out += weight * _shifted(x, dx, dy)
    return out


def motion_blur(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """:func:`trail_blur` at a random angle in [-45, 45] degrees."""
    radius, sigma = _level(MOTION, severity)
    return np.clip(trail_blur(x, radius, sigma, rng.uniform(-45, 45)), 0.0, 1.0)


def _gaussian(x: np.ndarray, sigma: float) -> np.ndarray:
    """Spatial Gaussian smoothing of ``[H,W,C]`` (edge values repeated, 4 sigma)."""
    return ndimage.gaussian_filter(x, sigma=(sigma, sigma, 0), mode="nearest", truncate=4.0)


def glass_blur(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Gaussian blur, the 8-bit image's pixels swapped with a random neighbour up to
    ``delta`` away (bottom-right to top-left, ``passes`` times), Gaussian blur again."""
    sigma, delta, passes = _level(GLASS, severity)
    pixels = np.clip(_gaussian(x, sigma) * 255, 0, 255).astype(np.uint8)
    height, width = pixels.shape[:2]
    for _ in range(passes):
        rows, cols = range(height - delta, delta, -1), range(width - delta, delta, -1)
        offsets = rng.integers(-delta, delta, size=(len(rows), len(cols), 2))
        for i, h in enumerate(rows):
            for j, w in enumerate(cols):
                dx, dy = offsets[i, j]
                other = (h + dy, w + dx)
                pixels[h, w], pixels[other] = pixels[other].copy(), pixels[h, w].copy()
    return np.clip(_gaussian(pixels / 255.0, sigma), 0.0, 1.0)


def plasma_fractal(size: int, decay: float, rng: np.random.Generator) -> np.ndarray:
    """A ``[size, size]`` diamond-square height map in [0, 1] (``size`` a power of two): each
    step sets the midpoints to their neighbours' mean plus uniform noise whose amplitude
    shrinks by ``decay`` per level (amplitude 100 * U(-100, 100) at the first)."""
    if size < 2 or size & (size - 1):
        raise ValueError(f"size must be a power of two >= 2, got {size}")
    grid = np.zeros((size, size))
    step, wibble = size, 100.0

    def noisy_mean(total: np.ndarray) -> np.ndarray:
        return total / 4 + wibble * rng.uniform(-wibble, wibble, total.shape)

    while step >= 2:
        half = step // 2
        corners = grid[0:size:step, 0:size:step]
        square = corners + np.roll(corners, -1, axis=0)
        square = square + np.roll(square, -1, axis=1)
        grid[half:size:step, half:size:step] = noisy_mean(square)
        centres = grid[half:size:step, half:size:step]
        corners = grid[0:size:step, 0:size:step]
        left = centres + np.roll(centres, 1, axis=0) + corners + np.roll(corners, -1, axis=1)
        grid[0:size:step, half:size:step] = noisy_mean(left)
        top = centres + np.roll(centres, 1, axis=1) + corners + np.roll(corners, -1, axis=0)
        grid[half:size:step, 0:size:step] = noisy_mean(top)
        step //= 2
        wibble /= decay
    grid -= grid.min()
    return grid / grid.max()


def fog(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """A :func:`plasma_fractal` haze of ``strength`` added, the result rescaled by
    ``max / (max + strength)``."""
    strength, decay = _level(FOG, severity)
    height, width = x.shape[:2]
    size = 1 << max(1, (max(height, width) - 1).bit_length())
    haze = plasma_fractal(size, decay, rng)[:height, :width, None]
    top = x.max()
    return np.clip((x + strength * haze) * top / (top + strength), 0.0, 1.0)


def snow(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Flakes (thresholded, zoomed Gaussian noise, streaked by :func:`trail_blur` at -135 ...
    -45 degrees, 8-bit) over the image blended with its whitened grey, the streaks added twice
    (the second copy turned 180 degrees)."""
    mean, spread, zoom, threshold, radius, sigma, keep = _level(SNOW, severity)
    height, width = x.shape[:2]
    flakes = clipped_zoom(rng.normal(mean, spread, (height, width))[..., None], zoom)
    flakes[flakes < threshold] = 0
    flakes = np.clip(flakes[..., 0], 0, 1)
    flakes = trail_blur(flakes[..., None], radius, sigma, rng.uniform(-135, -45))
    flakes = np.rint(flakes * 255) / 255
    grey = cv2.cvtColor(x.astype(np.float32), cv2.COLOR_RGB2GRAY)[..., None].astype(np.float64)
    x = keep * x + (1 - keep) * np.maximum(x, grey * 1.5 + 0.5)
    return np.clip(x + flakes + np.rot90(flakes, k=2), 0.0, 1.0)


def elastic_transform(x: np.ndarray, severity: int, rng: np.random.Generator) -> np.ndarray:
    """Every pixel read from a smoothly displaced position (bilinear, mirrored borders): the
    displacements uniform noise of amplitude 0.5 % of the height, smoothed by a Gaussian of
    1 % of each side (3 sigma) and scaled by ``alpha``."""
    alpha = _level(ELASTIC_ALPHA, severity)
    height, width = x.shape[:2]
    sigma = (height * 0.01, width * 0.01)
    amplitude = height * 0.005
    dx, dy = (ndimage.gaussian_filter(rng.uniform(-amplitude, amplitude, (height, width)),
                                      sigma, mode="reflect", truncate=3) * alpha
              for _ in range(2))
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    coordinates = np.stack([yy + dy, xx + dx])
    channels = [ndimage.map_coordinates(x[..., c], coordinates, order=1, mode="reflect")
                for c in range(x.shape[-1])]
    return np.clip(np.stack(channels, axis=-1), 0.0, 1.0)


#: ImageNet-C's frost: (the image's weight, the frost photograph's weight).
FROST = ((1.0, 0.4), (0.8, 0.6), (0.7, 0.7), (0.65, 0.7), (0.6, 0.75))
#: The benchmark's frost photographs (the first five are drawn from, as in the reference).
FROST_FILES = ("frost1.png", "frost2.png", "frost3.png", "frost4.jpg", "frost5.jpg",
               "frost6.jpg")
FROST_ENV = "MD4ALL_FROST_DIR"


def frost_folder() -> Path:
    """Where the frost photographs are: ``$MD4ALL_FROST_DIR``, else the ``frost/`` folder of an
    installed ``imagecorruptions`` (found, never imported: it needs ``pkg_resources``)."""
    if os.environ.get(FROST_ENV):
        return Path(os.environ[FROST_ENV]).expanduser()
    spec = importlib.util.find_spec("imagecorruptions")
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations))) / "frost"
    raise FileNotFoundError(
        "frost blends the benchmark's frost photographs, which md4all does not ship: "
        f"`pip install imagecorruptions --no-deps` (only its frost/ folder is read) or set "
        f"{FROST_ENV} to a folder with {', '.join(FROST_FILES[:5])}")


def frost(x: np.ndarray, severity: int, rng: np.random.Generator,
          folder: Path | None = None) -> np.ndarray:
    """``w_image * x + w_frost * F``: ``F`` one of the first five frost photographs, scaled
    (bicubic) to 1.1x the smallest size that covers the image, cropped at a random place."""
    image_weight, frost_weight = _level(FROST, severity)
    folder = folder or frost_folder()
    path = folder / FROST_FILES[int(rng.integers(5))]
    photo = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if photo is None:
        raise FileNotFoundError(f"{path}: not a readable frost photograph ({FROST_ENV})")
    height, width = x.shape[:2]
    scale = 1.1 * max(1.0, height / photo.shape[0], width / photo.shape[1])
    photo = cv2.resize(photo, (int(np.ceil(photo.shape[1] * scale)),
                               int(np.ceil(photo.shape[0] * scale))),
                       interpolation=cv2.INTER_CUBIC)
    top = int(rng.integers(0, photo.shape[0] - height))
    left = int(rng.integers(0, photo.shape[1] - width))
    crop = photo[top:top + height, left:left + width, ::-1].astype(np.float64) / 255.0
    return np.clip(image_weight * x + frost_weight * crop, 0.0, 1.0)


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
    "zoom_blur": zoom_blur,
    "motion_blur": motion_blur,
    "glass_blur": glass_blur,
    "fog": fog,
    "snow": snow,
    "elastic_transform": elastic_transform,
    "frost": frost,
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
