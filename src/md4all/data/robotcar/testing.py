"""A tiny Oxford RobotCar tree in the exact on-disk formats, for tests.

:func:`make_tiny_robotcar` writes both md4all scenes with raw GBRG Bayer PNGs (downscaled to
160x120 with a matching camera model), ``models/stereo_wide_left.txt`` and its float64 LUT,
``extrinsics/{stereo,lms_front}.txt`` (SDK values), ``vo/vo.csv``, ``lms_front/<t>.bin`` scans
with ``lms_front.timestamps``, ``stereo.timestamps`` and the authors' split files. Planted in the
day scene's training frames (indices into its frame list, see :class:`TinyRobotCar`): one
over-exposed frame, one brightness jump, one static frame (zero VO motion) and one frame whose
bonnet rows alone are bright (filtered only when the means cover the full image, Q13).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from md4all.data.io import write_image_atomic
from md4all.data.robotcar.formats import DAY_SCENE, NIGHT_SCENE, VO_HEADER

STEREO_PERIOD_US = 62_500  # 16 Hz
LMS_PERIOD_US = 20_000  # 50 Hz
START_US = {DAY_SCENE: 1_418_132_504_537_582, NIGHT_SCENE: 1_418_755_465_000_000}
LMS_FRONT = (1.7589, 0.2268, 1.0411, -0.0437, -1.4572, 0.0356)
P_IMAGE_TO_CAMERA = ((0, 0, 1, 0), (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 0, 1))


@dataclass
class TinyRobotCar:
    """What was written: timestamps per scene and the planted frame indices (day scene)."""

    root: Path
    size: tuple[int, int]  # (H, W)
    intrinsics: tuple[float, float, float, float]
    frames: dict[str, list[int]] = field(default_factory=dict)
    overexposed: int = 5
    jump: int = 9
    static: int = 12
    bonnet: int = 2
    step_m: float = 0.5  # forward VO motion per frame


def bayer_gbrg(rgb: np.ndarray) -> np.ndarray:
    """``[H,W,3]`` uint8 RGB -> ``[H,W]`` GBRG mosaic (row 0 = G B, row 1 = R G)."""
    mosaic = rgb[..., 1].copy()
    mosaic[0::2, 1::2] = rgb[0::2, 1::2, 2]
    mosaic[1::2, 0::2] = rgb[1::2, 0::2, 0]
    return mosaic


def write_bayer_png(path: Path, mosaic: np.ndarray) -> None:
    """Write a single-channel 8-bit PNG (the raw RobotCar image format)."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", mosaic)
    if not ok:
        raise ValueError(f"cannot encode {path}")
    path.write_bytes(buf.tobytes())


def write_camera_model(models: Path, size: tuple[int, int],
                       intrinsics: tuple[float, float, float, float],
                       lut_shift: tuple[float, float] = (0.0, 0.0)) -> None:
    """``stereo_wide_left.txt`` and a LUT mapping pixel (col, row) to (col + du, row + dv)."""
    models.mkdir(parents=True, exist_ok=True)
    lines = [" ".join(f"{v:.6f}" for v in intrinsics)]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in P_IMAGE_TO_CAMERA]
    (models / "stereo_wide_left.txt").write_text("\n".join(lines) + "\n")
    height, width = size
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    lut = np.concatenate([(cols + lut_shift[0]).ravel(), (rows + lut_shift[1]).ravel()])
    (models / "stereo_wide_left_distortion_lut.bin").write_bytes(lut.astype("<f8").tobytes())


def _frame_rgb(rng: np.random.Generator, size: tuple[int, int], level: float) -> np.ndarray:
    height, width = size
    base = np.array([1.0, 0.95, 0.85]) * level * 255.0
    texture = rng.uniform(-8.0, 8.0, size=(height, width, 1))
    gradient = np.linspace(-10.0, 10.0, width)[None, :, None]
    return np.clip(base + texture + gradient, 0, 255).astype(np.uint8)


def _scan(count: int = 28, radius: float = 3.0) -> np.ndarray:
    """``[N,3]`` x y R points of one LMS scan over its 270 degree field of view."""
    angles = np.radians(np.linspace(-135.0, 135.0, count))
    return np.stack([radius * np.cos(angles), radius * np.sin(angles),
                     np.full(count, 1000.0)], axis=1)


def make_tiny_robotcar(root: str | Path, frames: int = 16, size: tuple[int, int] = (120, 160),
                       net_size: tuple[int, int] = (64, 128), seed: int = 0) -> TinyRobotCar:
    """Write the tiny tree under ``root`` (see the module docstring) and describe it."""
    root = Path(root)
    intrinsics = (100.0, 100.0, size[1] / 2, size[0] / 2)
    info = TinyRobotCar(root, size, intrinsics)
    rng = np.random.default_rng(seed)
    write_camera_model(root / "models", size, intrinsics)
    ext = root / "extrinsics"
    ext.mkdir(parents=True, exist_ok=True)
    (ext / "stereo.txt").write_text("0 0 0 0 0 0\n")
    (ext / "lms_front.txt").write_text(" ".join(str(v) for v in LMS_FRONT) + "\n")
    splits = root / "splits"
    splits.mkdir(parents=True, exist_ok=True)
    for scene, night in ((DAY_SCENE, False), (NIGHT_SCENE, True)):
        scene_dir = root / scene
        stamps = [START_US[scene] + i * STEREO_PERIOD_US for i in range(frames)]
        info.frames[scene] = stamps
        (scene_dir / "stereo").mkdir(parents=True, exist_ok=True)
        (scene_dir / "stereo.timestamps").write_text("".join(f"{t} 1\n" for t in stamps))
        for i, t in enumerate(stamps):
            level = 0.15 if night else 0.4
            if not night and i == info.jump:
                level += 0.1
            rgb = _frame_rgb(rng, size, 0.95 if (not night and i == info.overexposed) else level)
            if not night and i == info.bonnet:
                rgb[int(round(size[0] * 0.8)):] = 250
            write_bayer_png(scene_dir / "stereo" / "left" / f"{t}.png", bayer_gbrg(rgb))
        vo_rows = [VO_HEADER]
        for i, t in enumerate(stamps):
            step = 0.0 if (not night and i == info.static) else info.step_m
            previous = t - STEREO_PERIOD_US
            vo_rows.append(f"{t},{previous},{step},0.0,0.0,0.0,0.0,{0.002 * math.sin(i)}")
        (scene_dir / "vo").mkdir(parents=True, exist_ok=True)
        (scene_dir / "vo" / "vo.csv").write_text("\n".join(vo_rows) + "\n")
        lms = scene_dir / "lms_front"
        lms.mkdir(parents=True, exist_ok=True)
        scan_stamps = list(range(stamps[0] + 7_000, stamps[-1], LMS_PERIOD_US))
        for t in scan_stamps:
            (lms / f"{t}.bin").write_bytes(_scan().astype("<f8").tobytes())
        (scene_dir / "lms_front.timestamps").write_text("".join(f"{t} 1\n" for t in scan_stamps))
        triplets = [(stamps[k - 1], stamps[k], stamps[k + 1]) for k in range(1, frames - 1)]
        if not night:
            _write_lines(splits / f"{scene}_train_stride_1.txt", triplets)
            for k in range(1, frames - 1):
                translated = _frame_rgb(rng, net_size, 0.12)
                write_image_atomic(root / "translated" / "night" / scene / "stereo" / "left_rgb"
                                   / f"{stamps[k]}.png", translated)
        _write_lines(splits / f"{scene}_val_stride_1.txt", triplets[1:5])
        (splits / f"{scene}_test.txt").write_text("".join(f"{stamps[k]}\n" for k in (3, 6)))
    return info


def _write_lines(path: Path, lines: list[tuple[int, int, int]]) -> None:
    path.write_text("".join(" ".join(str(t) for t in line) + "\n" for line in lines))
