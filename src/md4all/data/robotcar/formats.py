"""Readers of the Oxford RobotCar on-disk formats (formats spec A.2-A.8, A.11).

Every reader raises an error that names the file and what was expected:
:class:`RobotCarLayoutError` for a missing file, :class:`RobotCarFormatError` for malformed
content and :class:`ScanReadError` for a corrupt or truncated LMS scan.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from md4all.io import read_bytes

DAY_SCENE = "2014-12-09-13-21-02"
NIGHT_SCENE = "2014-12-16-18-44-24"
CAMERA_DIR = "stereo/left"
CAMERA_MODEL = "stereo_wide_left"  # the SDK's model for stereo/left (A.11.1)
LIDAR = "lms_front"
VO_FILE = "vo/vo.csv"
VO_HEADER = "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw"


class RobotCarLayoutError(FileNotFoundError):
    """A file or folder of the RobotCar layout is missing."""


class RobotCarFormatError(ValueError):
    """A RobotCar file exists but does not have the expected format."""


class ScanReadError(OSError):
    """An LMS scan file is unreadable, truncated or not a multiple of 3 float64 values."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"cannot read LMS scan {self.path}: {reason}")


def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RobotCarLayoutError(f"missing {what}: {path} does not exist") from None


def read_timestamps(path: str | Path) -> np.ndarray:
    """``<sensor>.timestamps`` (A.3): the first token of each line.

    Returns:
        ``[N]`` int64 timestamps in microseconds, in file order (must be ascending).
    """
    path = Path(path)
    text = _read_text(path, "timestamps file ('<timestamp> <chunk>' per line)")
    stamps = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        try:
            stamps.append(int(fields[0]))
        except ValueError:
            raise RobotCarFormatError(
                f"{path}:{number}: expected '<timestamp> <chunk>', got {line!r}"
            ) from None
    out = np.asarray(stamps, dtype=np.int64)
    if out.size > 1 and np.any(np.diff(out) <= 0):
        raise RobotCarFormatError(f"{path}: timestamps are not strictly ascending")
    return out


@dataclass(frozen=True)
class VisualOdometry:
    """The rows of ``vo/vo.csv`` (A.4): relative poses keyed by their source timestamp.

    Attributes:
        source: ``[N]`` int64 source timestamps (µs).
        destination: ``[N]`` int64 destination timestamps (µs).
        components: ``[N,6]`` float64 ``x y z roll pitch yaw`` (metres, radians).
        path: the file read.
    """

    source: np.ndarray
    destination: np.ndarray
    components: np.ndarray
    path: Path


def read_vo(path: str | Path) -> VisualOdometry:
    """Parse ``vo/vo.csv``: the header line, then 8 comma-separated columns per row."""
    path = Path(path)
    text = _read_text(path, f"visual odometry file (header '{VO_HEADER}')")
    lines = text.splitlines()
    if not lines or lines[0].strip().replace(" ", "") != VO_HEADER:
        got = lines[0] if lines else "an empty file"
        raise RobotCarFormatError(f"{path}: expected the header {VO_HEADER!r}, got {got!r}")
    source, destination, components = [], [], []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(",")
        try:
            if len(fields) != 8:
                raise ValueError
            source.append(int(fields[0]))
            destination.append(int(fields[1]))
            components.append([float(x) for x in fields[2:]])
        except ValueError:
            raise RobotCarFormatError(
                f"{path}:{number}: expected 8 comma-separated values "
                f"(2 int timestamps, x y z roll pitch yaw), got {line!r}"
            ) from None
    src = np.asarray(source, dtype=np.int64)
    if src.size == 0:
        raise RobotCarFormatError(f"{path}: no VO rows after the header")
    if np.any(np.diff(src) <= 0):
        raise RobotCarFormatError(f"{path}: source timestamps are not strictly ascending")
    return VisualOdometry(src, np.asarray(destination, dtype=np.int64),
                          np.asarray(components, dtype=np.float64).reshape(-1, 6), path)


def read_extrinsics(path: str | Path) -> np.ndarray:
    """``extrinsics/<sensor>.txt`` (A.6): the first line, ``x y z roll pitch yaw``.

    Returns:
        ``[6]`` float64.
    """
    path = Path(path)
    text = _read_text(path, "extrinsics file (one line 'x y z roll pitch yaw')")
    first = text.splitlines()[0] if text.strip() else ""
    try:
        values = [float(x) for x in first.split()]
        if len(values) != 6:
            raise ValueError
    except ValueError:
        raise RobotCarFormatError(
            f"{path}: expected 6 numbers 'x y z roll pitch yaw' on the first line, got {first!r}"
        ) from None
    return np.asarray(values, dtype=np.float64)


@dataclass(frozen=True)
class CameraModel:
    """An SDK camera model (A.11.2-A.11.3).

    Attributes:
        fx, fy, cx, cy: pinhole intrinsics of the undistorted image (pixels).
        G_camera_image: ``[4,4]`` image frame (x right, y down, z optical) -> camera x-forward.
        lut: ``[H*W,2]`` float64 ``(u, v)`` source position per undistorted pixel, or ``None``.
        name: the model name, e.g. ``stereo_wide_left``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    G_camera_image: np.ndarray
    lut: np.ndarray | None
    name: str

    def intrinsic(self) -> np.ndarray:
        """``[4,4]`` float64 camera matrix."""
        K = np.eye(4)
        K[0, 0], K[1, 1], K[0, 2], K[1, 2] = self.fx, self.fy, self.cx, self.cy
        return K


def read_camera_model(models_dir: str | Path, name: str = CAMERA_MODEL,
                      with_lut: bool = True) -> CameraModel:
    """``models/<name>.txt`` (line 1 ``fx fy cx cy``, lines 2-5 G_camera_image) and its LUT."""
    models_dir = Path(models_dir)
    path = models_dir / f"{name}.txt"
    text = _read_text(path, "camera model ('fx fy cx cy' then a 4x4 G_camera_image)")
    rows = [line.split() for line in text.splitlines() if line.strip()]
    try:
        if len(rows) < 5 or len(rows[0]) != 4 or any(len(r) != 4 for r in rows[1:5]):
            raise ValueError
        fx, fy, cx, cy = (float(x) for x in rows[0])
        G = np.asarray([[float(x) for x in r] for r in rows[1:5]], dtype=np.float64)
    except ValueError:
        raise RobotCarFormatError(
            f"{path}: expected 5 lines of 4 numbers (fx fy cx cy; 4x4 G_camera_image)"
        ) from None
    lut = read_lut(models_dir / f"{name}_distortion_lut.bin") if with_lut else None
    return CameraModel(fx, fy, cx, cy, G, lut, name)


def read_lut(path: str | Path) -> np.ndarray:
    """``<model>_distortion_lut.bin``: float64, all u values then all v values (A.11.3).

    Returns:
        ``[H*W,2]`` float64 columns ``(u, v)``.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise RobotCarLayoutError(
            f"missing distortion LUT: {path} does not exist (float64 u-plane then v-plane)"
        ) from None
    if not data or len(data) % 16:
        raise RobotCarFormatError(
            f"{path}: size {len(data)} bytes is not a positive multiple of 16 "
            "(2 float64 per pixel)"
        )
    return np.frombuffer(data, dtype="<f8").reshape(2, -1).T.copy()


def read_lms_scan(path: str | Path) -> np.ndarray:
    """An LMS-151 ``<t>.bin`` scan (A.8.1): little-endian float64 triplets ``x y R``.

    Returns:
        ``[3,N]`` float64 rows x (m), y (m), reflectance, in the sensor's scan plane.

    Raises:
        ScanReadError: the file is missing, unreadable, empty or not 24-byte aligned.
    """
    path = Path(path)
    data = read_bytes(path, ScanReadError)
    if not data or len(data) % 24:
        raise ScanReadError(
            path, f"size {len(data)} bytes is not a positive multiple of 24 (x y R float64)"
        )
    return np.frombuffer(data, dtype="<f8").reshape(-1, 3).T.copy()


def read_split_file(path: str | Path, triplets: bool) -> list[tuple[int, ...]]:
    """A split file of the authors' format (spec §3.3).

    Args:
        triplets: train/val lines ``prev key next``; else test lines whose first field is the key
            (stripped, unlike the authors' code, Q15).

    Returns:
        ``(prev, key, next)`` or ``(key,)`` tuples of int timestamps, in file order.
    """
    path = Path(path)
    text = _read_text(path, "split file" + (" ('prev key next' per line)" if triplets else ""))
    out: list[tuple[int, ...]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        try:
            if triplets and len(fields) != 3:
                raise ValueError
            out.append(tuple(int(f) for f in (fields if triplets else fields[:1])))
        except ValueError:
            expected = "'prev key next' timestamps" if triplets else "a timestamp"
            raise RobotCarFormatError(f"{path}:{number}: expected {expected}, got {line!r}") \
                from None
    return out


def split_path(root: str | Path, scene: str, mode: str) -> Path:
    """``<root>/splits/<scene>_{train_stride_1,val_stride_1,test}.txt``."""
    name = {"train": "train_stride_1", "val": "val_stride_1", "test": "test"}[mode]
    return Path(root) / "splits" / f"{scene}_{name}.txt"
