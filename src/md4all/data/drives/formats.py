"""The on-disk formats of a user's own recordings (``dataset=drives``, issue 17).

A root holds one folder per recording: a video file (decoded with OpenCV) or ``frames/`` with
png / jpg images, optional ``timestamps.txt``, ``calib.yaml``, ``depth/`` and ``drives.yaml``
at the root (the README's "Your own drives" section has the full layout). Everything here only
reads: md4all never writes into the user's recordings. Every bad input raises
:class:`DrivesFormatError` with one line naming the file and what was expected.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from md4all.data.conditions import DENSE_CONDITIONS, FRAME_CONDITIONS
from md4all.io import ImageReadError, VideoReadError, read_image
from md4all.io import video_header as read_video_header

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi")
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
FRAMES_FOLDER = "frames"
TIMESTAMPS_FILE = "timestamps.txt"
CALIB_FILE = "calib.yaml"
DRIVES_FILE = "drives.yaml"
CONDITIONS = tuple(dict.fromkeys(FRAME_CONDITIONS + DENSE_CONDITIONS))
SPLITS = ("train", "val", "test")
ABSOLUTE_AFTER = 1e8  # seconds: a time above this is UNIX time, below it relative
CAMERA_MODELS = {"pinhole": (0,), "radtan": (4, 5), "fisheye": (4,)}  # allowed distortion lengths
ON_CORRUPT = ("skip", "error")
# frame-name integer stems: (lower bound, seconds per unit), checked in order
_STEM_UNITS = ((1e17, 1e-9), (1e14, 1e-6), (1e11, 1e-3))
_ISO_TIME = re.compile(r"^(\d{4})-(\d{2})-(\d{2})[T ](\d{2}):(\d{2}):(\d{2})(\.\d+)?"
                       r"(Z|[+-]\d{2}:?\d{2})?$")


class DrivesFormatError(ValueError):
    """A file of a user's recordings is missing or does not hold what is expected."""


def parse_utc(text: str, where: str) -> float:
    """UNIX seconds of an ISO 8601 time (``2026-05-01T18:30:00.25Z``; no zone = UTC).

    ``where`` names the file (and key) for the error.
    """
    match = _ISO_TIME.match(text.strip())
    if match is None:
        raise DrivesFormatError(f"{where}: expected an ISO 8601 UTC time such as "
                                f"'2026-05-01T18:30:00Z', got {text!r}")
    year, month, day, hour, minute, second = (int(g) for g in match.groups()[:6])
    try:
        moment = datetime(year, month, day, hour, minute, second, tzinfo=timezone.utc)
    except ValueError as err:
        raise DrivesFormatError(f"{where}: {text!r} is not a valid time ({err})") from None
    seconds = moment.timestamp() + float(match.group(7) or 0.0)
    zone = match.group(8)
    if zone and zone != "Z":
        sign = 1 if zone[0] == "+" else -1
        digits = zone[1:].replace(":", "")
        seconds -= sign * (int(digits[:2]) * 3600 + int(digits[2:]) * 60)
    return seconds


# --------------------------------------------------------------------------- recordings
@dataclass(frozen=True)
class Recording:
    """One recording folder.

    ``times``: ``[N]`` float64 seconds, one per frame (UNIX seconds when ``absolute``), or None
    when unknown (a video without ``timestamps.txt`` or drives.yaml ``start``: use index / fps).
    ``fps``: the container's rate for a video; for frames 1 / the median frame interval.
    """

    name: str
    folder: Path
    video: Path | None
    frames: tuple[Path, ...]
    times: np.ndarray | None
    fps: float | None
    absolute: bool

    @property
    def num_frames(self) -> int:
        """Frames of the recording (a video's count from its header or its timestamps)."""
        if self.video is None:
            return len(self.frames)
        if self.times is not None:
            return len(self.times)
        count = video_frame_count(self.video)
        if count is None:
            raise DrivesFormatError(f"{self.video}: OpenCV reports no frame count; add "
                                    f"{TIMESTAMPS_FILE} with one time per frame")
        return count


def _natural_key(path: Path) -> list[Any]:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def _stem_time(path: Path) -> float:
    """Seconds encoded in a frame's stem (integer ns / us / ms, or float seconds)."""
    stem = path.stem
    if re.fullmatch(r"\d+", stem):
        value = int(stem)
        for bound, unit in _STEM_UNITS:
            if value >= bound:
                return value * unit
        if value >= ABSOLUTE_AFTER:
            return float(value)  # whole UNIX seconds
    elif re.fullmatch(r"\d+\.\d*", stem):
        return float(stem)
    raise DrivesFormatError(
        f"{path}: the frame name is not a timestamp (expected an integer in ns, us or ms, or "
        f"float seconds such as 12.300); add {TIMESTAMPS_FILE} to order frames by name")


def read_timestamps(path: Path, count: int | None) -> np.ndarray:
    """``[N]`` float64 seconds of ``timestamps.txt`` (one per line, strictly increasing).

    ``count``: the number of frames the file must list (None: not checked).
    """
    times = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise DrivesFormatError(f"{path}: cannot read it ({err})") from None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            value = float(line)
        except ValueError:
            raise DrivesFormatError(f"{path}:{number}: expected a time in seconds, "
                                    f"got {line.strip()!r}") from None
        if not math.isfinite(value):
            raise DrivesFormatError(f"{path}:{number}: expected a finite time, got {value}")
        if times and value <= times[-1]:
            raise DrivesFormatError(f"{path}:{number}: timestamps go backwards ({value} after "
                                    f"{times[-1]}); expected strictly increasing times")
        times.append(value)
    if count is not None and len(times) != count:
        raise DrivesFormatError(f"{path}: lists {len(times)} times but the recording has "
                                f"{count} frames; expected one time per frame")
    return np.asarray(times, dtype=np.float64)


def video_header(path: Path) -> tuple[int | None, float | None]:
    """:func:`md4all.io.video_header`, a :class:`DrivesFormatError` when OpenCV cannot open it."""
    try:
        return read_video_header(path)
    except VideoReadError as error:
        raise DrivesFormatError(str(error)) from error


def video_frame_count(path: Path) -> int | None:
    """OpenCV's frame count of a video (None when unknown); see :func:`video_header`."""
    return video_header(path)[0]


def _read_recording(folder: Path, start: float | None) -> Recording:
    videos = sorted(p for p in folder.iterdir()
                    if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
    frames_dir = folder / FRAMES_FOLDER
    stamps = folder / TIMESTAMPS_FILE
    if len(videos) > 1:
        raise DrivesFormatError(f"{folder}: holds {len(videos)} videos "
                                f"({', '.join(p.name for p in videos)}); expected exactly one")
    if videos and frames_dir.is_dir():
        raise DrivesFormatError(f"{folder}: holds both a video and {FRAMES_FOLDER}/; expected "
                                f"one of them")
    if videos:
        video = videos[0]
        count, fps = video_header(video)
        times = read_timestamps(stamps, count) if stamps.is_file() else None
        if times is None and start is not None:
            if count is None or fps is None:
                raise DrivesFormatError(f"{video}: OpenCV reports no frame count or fps; add "
                                        f"{TIMESTAMPS_FILE}")
            times = np.arange(count, dtype=np.float64) / fps
        frames: tuple[Path, ...] = ()
    elif frames_dir.is_dir():
        video = None
        files = [p for p in frames_dir.iterdir()
                 if p.is_file() and p.suffix.lower() in FRAME_SUFFIXES]
        if not files:
            raise DrivesFormatError(f"{frames_dir}: no *.png / *.jpg frames")
        if stamps.is_file():
            frames = tuple(sorted(files, key=_natural_key))
            times = read_timestamps(stamps, len(frames))
        else:
            pairs = sorted((_stem_time(p), p) for p in files)
            for (t0, p0), (t1, p1) in zip(pairs, pairs[1:], strict=False):
                if t1 <= t0:
                    raise DrivesFormatError(f"{p1}: same timestamp as {p0.name}; expected one "
                                            f"frame per time")
            frames = tuple(p for _, p in pairs)
            times = np.asarray([t for t, _ in pairs], dtype=np.float64)
        steps = np.diff(times)
        fps = float(1.0 / np.median(steps)) if len(steps) else None
    else:
        raise DrivesFormatError(f"{folder}: no video (*.mp4|*.mov|*.mkv|*.avi) and no "
                                f"{FRAMES_FOLDER}/ folder; expected one of them")
    absolute = times is not None and bool(times[0] > ABSOLUTE_AFTER)
    if times is not None and not absolute and start is not None:
        times, absolute = times + start, True
    return Recording(folder.name, folder, video, frames, times, fps, absolute)


def recording_folders(root: Path) -> list[Path]:
    """The recording folders of ``root`` (every non-hidden sub-folder), sorted by name."""
    if not root.is_dir():
        raise DrivesFormatError(f"{root}: no such folder; expected the drives root with one "
                                f"folder per recording")
    return sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))


def find_recordings(root: Path) -> list[Recording]:
    """Every recording under ``root``, sorted by name.

    Relative times (below 1e8 s) are shifted by the recording's drives.yaml ``start`` (UNIX s
    of time 0) and become absolute; a video without ``timestamps.txt`` but with a ``start``
    gets ``start + index / fps``.
    """
    root = Path(root)
    folders = recording_folders(root)
    if not folders:
        raise DrivesFormatError(f"{root}: no recording folders; expected one folder per "
                                f"recording")
    meta = read_drives_yaml(root)
    return [_read_recording(f, meta.get(f.name, {}).get("start")) for f in folders]


# --------------------------------------------------------------------------- frames
def iter_video_frames(path: Path, on_corrupt: str = "skip", expected: int | None = None
                      ) -> Iterator[tuple[int, np.ndarray | None]]:
    """``(index, [H,W,3] uint8 RGB)`` for every frame of a video, in order.

    A frame that fails to decode yields ``(index, None)`` with ``on_corrupt="skip"`` and raises
    with ``"error"``. ``expected``: the frame count to check against (default the header's
    ``CAP_PROP_FRAME_COUNT``; pass ``len(timestamps)``); missing trailing frames count as
    corrupt and a video with more frames raises. Without any count, decoding stops at the
    first frame that fails.
    """
    if on_corrupt not in ON_CORRUPT:
        raise ValueError(f"on_corrupt must be one of {ON_CORRUPT}, got {on_corrupt!r}")
    count = video_frame_count(path) if expected is None else expected
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise DrivesFormatError(f"{path}: OpenCV cannot open this video")
    try:
        index = 0
        while count is None or index < count:
            ok = capture.grab()
            bgr = capture.retrieve()[1] if ok else None
            if bgr is None:
                if count is None:
                    return
                if on_corrupt == "error":
                    raise DrivesFormatError(f"{path}: frame {index} of {count} cannot be "
                                            f"decoded (on_corrupt=error; 'skip' drops it)")
                yield index, None
            else:
                yield index, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            index += 1
        if count is not None and capture.grab():
            raise DrivesFormatError(f"{path}: decodes more than the {count} frames expected "
                                    f"(frame count or {TIMESTAMPS_FILE}); expected them equal")
    finally:
        capture.release()


def read_frame(path: Path) -> np.ndarray:
    """``[H,W,3]`` uint8 RGB of a frame image (a corrupt or truncated file raises)."""
    try:
        return read_image(path)
    except ImageReadError as err:
        raise DrivesFormatError(f"{path}: {err.reason}; expected a png / jpg frame") from None


# --------------------------------------------------------------------------- calibration
@dataclass(frozen=True)
class Calibration:
    """A camera at its native ``width`` x ``height`` (pixels); ``crop``: (top, bottom, left,
    right) pixels removed; ``distortion``: OpenCV coefficients of ``model`` (empty: pinhole)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: str = "pinhole"
    distortion: tuple[float, ...] = ()
    crop: tuple[int, int, int, int] = (0, 0, 0, 0)

    @property
    def output_size(self) -> tuple[int, int]:
        """(width, height) of the cropped image."""
        top, bottom, left, right = self.crop
        return self.width - left - right, self.height - top - bottom

    def native_K(self) -> np.ndarray:
        """``[3,3]`` float64 intrinsics of the native (distorted, uncropped) image."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def K(self) -> np.ndarray:
        """``[3,3]`` float64 pinhole intrinsics of the cropped (undistorted) image."""
        K = self.native_K()
        K[0, 2] -= self.crop[2]
        K[1, 2] -= self.crop[0]
        return K

    def undistort_maps(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(map_x, map_y)``, each ``[h,w]`` float32 of :attr:`output_size`, for ``cv2.remap``
        of the native image into the cropped pinhole image of :meth:`K`; None for pinhole."""
        if self.model == "pinhole":
            return None
        eye = np.eye(3)
        coeffs = np.asarray(self.distortion, dtype=np.float64)
        if self.model == "fisheye":
            return cv2.fisheye.initUndistortRectifyMap(self.native_K(), coeffs, eye, self.K(),
                                                       self.output_size, cv2.CV_32FC1)
        return cv2.initUndistortRectifyMap(self.native_K(), coeffs, eye, self.K(),
                                           self.output_size, cv2.CV_32FC1)


def _number(path: Path, data: dict, key: str, positive: bool = False) -> float:
    value = data.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DrivesFormatError(f"{path}: key {key!r} must be a number, got {value!r}")
    if positive and value <= 0:
        raise DrivesFormatError(f"{path}: key {key!r} must be positive, got {value}")
    return float(value)


def _crop(path: Path, data: Any, width: int, height: int) -> tuple[int, int, int, int]:
    if data is None:
        return 0, 0, 0, 0
    sides = ("top", "bottom", "left", "right")
    if not isinstance(data, dict) or set(data) - set(sides):
        raise DrivesFormatError(f"{path}: key 'crop' must map some of {sides} to pixels, "
                                f"got {data!r}")
    values = []
    for side in sides:
        value = data.get(side, 0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise DrivesFormatError(f"{path}: key 'crop.{side}' must be a pixel count >= 0, "
                                    f"got {value!r}")
        values.append(value)
    top, bottom, left, right = values
    if top + bottom >= height or left + right >= width:
        raise DrivesFormatError(f"{path}: key 'crop' removes the whole {width}x{height} image")
    return top, bottom, left, right


def read_calibration(folder: Path, hfov_deg: float | None = None,
                     image_size: tuple[int, int] | None = None) -> Calibration:
    """The camera of a recording: ``calib.yaml`` when present, else a pinhole of horizontal
    field of view ``hfov_deg`` centred in ``image_size`` (width, height).

    ``image_size`` (the frames' size), when given, must equal calib.yaml's width and height.
    """
    path = Path(folder) / CALIB_FILE
    if not path.is_file():
        if hfov_deg is None:
            raise DrivesFormatError(f"{path}: missing; expected the camera calibration (fx, "
                                    f"fy, cx, cy), or pass hfov_deg (--hfov DEG) to assume a "
                                    f"pinhole")
        if image_size is None:
            raise ValueError("hfov_deg needs image_size (width, height) of the frames")
        if not 0 < hfov_deg < 180:
            raise DrivesFormatError(f"hfov_deg must be in (0, 180) degrees, got {hfov_deg}")
        width, height = image_size
        focal = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
        return Calibration(width, height, focal, focal, width / 2, height / 2)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise DrivesFormatError(f"{path}: not valid YAML ({err})") from None
    if not isinstance(data, dict):
        raise DrivesFormatError(f"{path}: expected a mapping with width, height, fx, fy, cx, cy")
    known = {"width", "height", "fx", "fy", "cx", "cy", "model", "distortion", "crop"}
    if set(data) - known:
        raise DrivesFormatError(f"{path}: unknown keys {sorted(set(data) - known)}; expected "
                                f"some of {sorted(known)}")
    width, height = (_number(path, data, key, positive=True) for key in ("width", "height"))
    if width != int(width) or height != int(height):
        raise DrivesFormatError(f"{path}: keys 'width' and 'height' must be whole pixels")
    width, height = int(width), int(height)
    if image_size is not None and tuple(image_size) != (width, height):
        raise DrivesFormatError(f"{path}: is for {width}x{height} but the frames are "
                                f"{image_size[0]}x{image_size[1]}; expected the native size")
    fx, fy = (_number(path, data, key, positive=True) for key in ("fx", "fy"))
    cx, cy = (_number(path, data, key) for key in ("cx", "cy"))
    for key, value, limit in (("cx", cx, width), ("cy", cy, height)):
        if not 0 <= value <= limit:
            raise DrivesFormatError(f"{path}: key {key!r} = {value} puts the principal point "
                                    f"outside the {width}x{height} image; expected 0..{limit}")
    model = data.get("model", "pinhole")
    if model not in CAMERA_MODELS:
        raise DrivesFormatError(f"{path}: key 'model' must be one of {sorted(CAMERA_MODELS)}, "
                                f"got {model!r}")
    distortion = data.get("distortion") or []
    if not isinstance(distortion, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in distortion):
        raise DrivesFormatError(f"{path}: key 'distortion' must be a list of numbers")
    if model == "pinhole" and any(distortion):
        raise DrivesFormatError(f"{path}: key 'distortion' is set but 'model' is pinhole; "
                                f"expected model: radtan or fisheye")
    if model == "pinhole":
        distortion = []
    if len(distortion) not in CAMERA_MODELS[model]:
        raise DrivesFormatError(f"{path}: key 'distortion' has {len(distortion)} values; "
                                f"model {model} expects {' or '.join(map(str, CAMERA_MODELS[model]))}")
    if model == "radtan" and len(distortion) == 4:
        distortion = [*distortion, 0.0]  # k3 = 0
    crop = _crop(path, data.get("crop"), width, height)
    return Calibration(width, height, fx, fy, cx, cy, model,
                       tuple(float(v) for v in distortion), crop)


# --------------------------------------------------------------------------- depth, drives.yaml
def read_depth(path: Path) -> np.ndarray:
    """``[H,W]`` float32 metres (0 = no ground truth) of a uint16 mm PNG or a float32 m npy."""
    path = Path(path)
    if path.suffix.lower() == ".png":
        try:
            data = path.read_bytes()
        except OSError as err:
            raise DrivesFormatError(f"{path}: cannot read it ({err})") from None
        depth = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if depth is None or depth.dtype != np.uint16 or depth.ndim != 2:
            got = "undecodable" if depth is None else f"{depth.dtype} {depth.shape}"
            raise DrivesFormatError(f"{path}: expected a one-channel uint16 PNG in mm, got {got}")
        return depth.astype(np.float32) / 1000.0
    if path.suffix.lower() == ".npy":
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise DrivesFormatError(f"{path}: cannot load it ({err})") from None
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise DrivesFormatError(f"{path}: expected a [H,W] float array in metres, got "
                                    f"{depth.dtype} {depth.shape}")
        depth = depth.astype(np.float32)
        if not np.isfinite(depth).all() or (depth < 0).any():
            raise DrivesFormatError(f"{path}: expected finite depths >= 0 m (0 = none)")
        return depth
    raise DrivesFormatError(f"{path}: expected a .png (uint16 mm) or .npy (float32 m) depth")


def read_drives_yaml(root: Path) -> dict[str, dict]:
    """Per recording name: ``condition``, ``split`` and ``start`` (UNIX seconds), each optional.

    No ``drives.yaml`` gives ``{}``; a name that is not a recording folder of ``root`` raises.
    """
    root = Path(root)
    path = root / DRIVES_FILE
    if not path.is_file():
        return {}
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise DrivesFormatError(f"{path}: not valid YAML ({err})") from None
    entries = data.get("recordings") if isinstance(data, dict) else None
    if not isinstance(entries, dict):
        raise DrivesFormatError(f"{path}: expected a mapping 'recordings: {{<name>: "
                                f"{{condition, split, start}}}}'")
    names = {p.name for p in recording_folders(root)}
    unknown = sorted(str(n) for n in entries if str(n) not in names)
    if unknown:
        raise DrivesFormatError(f"{path}: recordings {unknown} have no folder in {root}")
    result: dict[str, dict] = {}
    for name, entry in entries.items():
        where = f"{path}: recordings.{name}"
        if not isinstance(entry, dict) or set(entry) - {"condition", "split", "start"}:
            raise DrivesFormatError(f"{where}: expected a mapping with some of condition, "
                                    f"split, start; got {entry!r}")
        item: dict[str, Any] = {}
        if "condition" in entry:
            if entry["condition"] not in CONDITIONS:
                raise DrivesFormatError(f"{where}.condition must be one of {list(CONDITIONS)}, "
                                        f"got {entry['condition']!r}")
            item["condition"] = entry["condition"]
        if "split" in entry:
            if entry["split"] not in SPLITS:
                raise DrivesFormatError(f"{where}.split must be one of {list(SPLITS)}, "
                                        f"got {entry['split']!r}")
            item["split"] = entry["split"]
        if "start" in entry:
            start = entry["start"]
            if isinstance(start, datetime):  # YAML parses an unquoted ISO time itself
                start = start if start.tzinfo else start.replace(tzinfo=timezone.utc)
                item["start"] = start.timestamp()
            else:
                item["start"] = parse_utc(str(start), f"{where}.start")
        result[str(name)] = item
    return result
