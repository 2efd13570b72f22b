"""File I/O for datasets: images, LiDAR point clouds and JSON, with errors that name the file.

``cv2.imread`` silently returns a partly grey image for a truncated JPEG (libjpeg only prints
"Premature end of JPEG file"), so :func:`read_image` reads the bytes itself, checks the end
marker of JPEG (``FF D9``) and PNG (``IEND`` chunk) files, and decodes with ``cv2.imdecode``.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

JPEG_MAGIC = b"\xff\xd8"
JPEG_EOI = b"\xff\xd9"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"IEND\xaeB`\x82"  # chunk type + its fixed CRC; always the last 8 bytes of a PNG
LIDAR_COLUMNS = 5  # nuScenes .pcd.bin: x, y, z, intensity, ring index (float32 each)


class ImageReadError(OSError):
    """An image file is missing, unreadable, truncated or not decodable."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"cannot read image {self.path}: {reason}")


class PointCloudReadError(OSError):
    """A LiDAR point-cloud file is missing or has an invalid size."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"cannot read point cloud {self.path}: {reason}")


class VideoReadError(OSError):
    """OpenCV cannot open a video file (the message names it)."""


def video_header(path: str | Path) -> tuple[int | None, float | None]:
    """OpenCV's frame count and fps of a video (``CAP_PROP_FRAME_COUNT`` / ``CAP_PROP_FPS``;
    None when the container does not say).

    Raises:
        VideoReadError: OpenCV cannot open the file.
    """
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise VideoReadError(f"{path}: OpenCV cannot open this video (expected an mp4 / "
                                 "mov / mkv / avi file its FFmpeg can decode)")
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(capture.get(cv2.CAP_PROP_FPS))
    finally:
        capture.release()
    return (count if count > 0 else None), (fps if math.isfinite(fps) and fps > 0 else None)


def _truncation_reason(data: bytes) -> str | None:
    """Why ``data`` looks truncated (JPEG without EOI, PNG without IEND), else None."""
    if data.startswith(JPEG_MAGIC):
        # Some encoders pad after EOI; 0xFFD9 cannot occur inside entropy-coded data.
        if not data.rstrip(b"\x00\r\n\t ").endswith(JPEG_EOI):
            return "truncated JPEG (no end-of-image marker FF D9 at the end of the file)"
    elif data.startswith(PNG_MAGIC):
        if not data.endswith(PNG_IEND):
            return "truncated PNG (no IEND chunk at the end of the file)"
    return None


def read_bytes(path: Path, error: Callable[[Path, str], OSError]) -> bytes:
    """The bytes of ``path``; a missing or unreadable file raises ``error(path, reason)``."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise error(path, "file does not exist") from None
    except OSError as err:
        raise error(path, f"{type(err).__name__}: {err.strerror or err}") from err


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as RGB.

    Returns:
        ``[H,W,3]`` uint8 RGB (grey images are expanded to three channels).

    Raises:
        ImageReadError: the file is missing, unreadable, empty, truncated or not decodable.
    """
    path = Path(path)
    data = read_bytes(path, ImageReadError)
    if not data:
        raise ImageReadError(path, "file is empty")
    reason = _truncation_reason(data)
    if reason is not None:
        raise ImageReadError(path, reason)
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ImageReadError(path, f"OpenCV cannot decode it ({len(data)} bytes)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_CREATE_MODE = _umask_mode()


def write_bytes_atomic(path: str | Path, data: bytes, *, overwrite: bool = True) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename,
    so a reader (or a killed writer) never sees a partial file.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
    """
    path = Path(path)
    if not overwrite and path.exists():
        raise FileExistsError(f"{path} exists; refusing to overwrite (pass overwrite=True)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _CREATE_MODE)  # mkstemp makes 0600; a normal file follows the umask
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_image_atomic(path: str | Path, rgb: np.ndarray, jpeg_quality: int = 95) -> None:
    """Write an ``[H,W,3]`` uint8 RGB image atomically; the format follows the suffix."""
    path = Path(path)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(
            f"{path}: expected an [H,W,3] uint8 RGB image, got {rgb.dtype} {rgb.shape}"
        )
    params = (
        [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if path.suffix.lower() in (".jpg", ".jpeg") else []
    )
    ok, buf = cv2.imencode(path.suffix, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"{path}: OpenCV cannot encode an image with suffix {path.suffix!r}")
    write_bytes_atomic(path, buf.tobytes())


def read_lidar_bin(path: str | Path) -> np.ndarray:
    """Read a nuScenes ``.pcd.bin`` point cloud.

    Returns:
        ``[N,5]`` float32: x, y, z (metres, sensor frame), intensity, ring index.

    Raises:
        PointCloudReadError: the file is missing or its size is not a multiple of 20 bytes.
    """
    path = Path(path)
    record = LIDAR_COLUMNS * 4
    data = read_bytes(path, PointCloudReadError)
    if len(data) % record:
        raise PointCloudReadError(
            path,
            f"size {len(data)} bytes is not a multiple of {record} "
            f"({LIDAR_COLUMNS} float32 per point); truncated or not a nuScenes .pcd.bin",
        )
    return np.frombuffer(data, dtype=np.float32).reshape(-1, LIDAR_COLUMNS).copy()


def write_lidar_bin(path: str | Path, points: np.ndarray) -> None:
    """Write ``[N,5]`` points as a nuScenes ``.pcd.bin`` (float32, row-major), atomically."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != LIDAR_COLUMNS:
        raise ValueError(f"{path}: expected [N,{LIDAR_COLUMNS}] points, got {points.shape}")
    write_bytes_atomic(Path(path), np.ascontiguousarray(points, dtype=np.float32).tobytes())


def write_npy_atomic(path: str | Path, array: np.ndarray) -> None:
    """Save ``array`` as ``.npy`` (no pickles) to ``path`` atomically."""
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(array), allow_pickle=False)
    write_bytes_atomic(Path(path), buffer.getvalue())


def write_json_atomic(path: str | Path, obj: Any, indent: int | None = None) -> None:
    """Serialise ``obj`` as JSON to ``path`` atomically (temporary file + rename)."""
    write_bytes_atomic(Path(path), json.dumps(obj, indent=indent).encode("utf-8"))
