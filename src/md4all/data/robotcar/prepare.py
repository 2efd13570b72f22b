"""``python -m md4all.data robotcar prepare``: RGB, depth GT, pose GT and the train filter.

For each scene (spec §3.2, formats spec A.15), written beside the raw data, never over it:

- ``<scene>/stereo/left_rgb/<t>.png``: the raw GBRG mosaic ``stereo/left/<t>.png`` demosaiced
  and undistorted (``models/stereo_wide_left.txt`` + LUT), 8-bit RGB, for every frame of the
  scene's split files (the authors overwrite ``stereo/left`` and convert every stereo frame);
- ``<scene>/lms_front_synchronized/<vo|vo_interpolated>/time_margin=+-4.0e+06/<t>.pcd.bin``:
  the LMS-front scans of ``t +- 4 s`` in the camera frame at ``t`` (the authors' format: float32
  ``(3,N)`` planar); the reader projects it (round, nearest point per pixel, Q16). ``vo`` holds
  the SDK-faithful clouds (``sdk_interpolation``), ``vo_interpolated`` the corrected ones;
- ``<scene>/poses_synchronized.json`` (SDK) or ``poses_synchronized_interpolated.json``: the
  authors' records ``{"timestamp", "pose_to_prev", "pose_to_next"}`` (T_key^-1 @ T_ref, vehicle
  frame) for every train/val line;
- ``<root>/filter/filter_train_samples*.txt``: train key frames that are static (a VO
  translation norm below ``static_threshold``) or over-exposed / inconsistent (mean RGB >= 0.9,
  or a mean difference to a neighbour > 0.05), with means over the cropped image unless
  ``filter_full_image`` (the authors' channel-slice bug, Q13).

Every output is written atomically and skipped when it exists, so an interrupted run resumes.
"""

from __future__ import annotations

import functools
import json
import logging
import multiprocessing
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from md4all.data.robotcar import camera, formats, laser
from md4all.data.robotcar.poses import PoseTrack, build_se3
from md4all.io import (
    PNG_IEND,
    PNG_MAGIC,
    ImageReadError,
    read_bytes,
    read_image,
    write_bytes_atomic,
    write_image_atomic,
    write_json_atomic,
)

log = logging.getLogger(__name__)

SCENE_MODES = {formats.DAY_SCENE: ("train", "val", "test"), formats.NIGHT_SCENE: ("val", "test")}
RGB_DIR = "stereo/left_rgb"
STATIC_THRESHOLD = 1e-3  # metres (the authors' filter)
OVEREXPOSED_MEAN = 0.9
JUMP_THRESHOLD = 0.05
BadInputError = (ImageReadError, formats.ScanReadError)


# --------------------------------------------------------------------------------------------
# Output names (shared with the reader)
# --------------------------------------------------------------------------------------------


def rgb_relpath(scene: str, t: int) -> str:
    """The prepared RGB image of frame ``t``, relative to the root."""
    return f"{scene}/{RGB_DIR}/{t}.png"


def depth_dir(root: Path, scene: str, sdk_interpolation: bool) -> Path:
    """Folder of the ``<t>.pcd.bin`` depth clouds (the authors' name when SDK-faithful)."""
    source = "vo" if sdk_interpolation else "vo_interpolated"
    return root / scene / "lms_front_synchronized" / source / f"time_margin=+-{4e6:.1e}"


def poses_path(root: Path, scene: str, sdk_interpolation: bool) -> Path:
    """The pose GT JSON (the authors' ``poses_synchronized.json`` when SDK-faithful)."""
    suffix = "" if sdk_interpolation else "_interpolated"
    return root / scene / f"poses_synchronized{suffix}.json"


def filter_path(root: Path, filter_full_image: bool, sdk_interpolation: bool) -> Path:
    """The train filter list (the authors' name with both of their quirks)."""
    if filter_full_image and sdk_interpolation:
        return root / "filter" / "filter_train_samples.txt"
    region = "full" if filter_full_image else "cropped"
    poses = "sdk" if sdk_interpolation else "interpolated"
    return root / "filter" / f"filter_train_samples_{region}_{poses}.txt"


# --------------------------------------------------------------------------------------------
# Atomic writes and raw input
# --------------------------------------------------------------------------------------------


def read_bayer(path: Path) -> np.ndarray:
    """A raw single-channel 8-bit Bayer PNG -> ``[H,W]`` uint8.

    Raises:
        ImageReadError: missing, truncated, undecodable or not single-channel 8-bit.
    """
    data = read_bytes(path, ImageReadError)
    if not data.startswith(PNG_MAGIC):
        raise ImageReadError(path, "not a PNG file")
    if not data.endswith(PNG_IEND):
        raise ImageReadError(path, "truncated PNG (no IEND chunk at the end of the file)")
    raw = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ImageReadError(path, "OpenCV cannot decode it")
    if raw.ndim != 2 or raw.dtype != np.uint8:
        raise ImageReadError(path, f"expected a single-channel 8-bit Bayer mosaic, got "
                                   f"{raw.dtype} {raw.shape}")
    return raw


# --------------------------------------------------------------------------------------------
# Per-scene context (cached per process) and the worker tasks
# --------------------------------------------------------------------------------------------


@dataclass
class SceneContext:
    """Everything a worker needs for one scene."""

    root: Path
    scene: str
    model: formats.CameraModel
    track: PoseTrack
    lidar_timestamps: np.ndarray
    G_vehicle_laser: np.ndarray
    G_camera_vehicle: np.ndarray


@functools.lru_cache(maxsize=4)
def scene_context(root: Path, scene: str, sdk_interpolation: bool) -> SceneContext:
    """Load the camera model, VO, extrinsics and LiDAR timestamps of ``scene``.

    Raises:
        RobotCarLayoutError / RobotCarFormatError: naming the missing or malformed file.
    """
    scene_dir = root / scene
    if not scene_dir.is_dir():
        raise formats.RobotCarLayoutError(
            f"missing scene folder {scene_dir} (expected stereo/left/, stereo.timestamps, "
            f"{formats.LIDAR}/, {formats.LIDAR}.timestamps and {formats.VO_FILE})"
        )
    return SceneContext(
        root=root,
        scene=scene,
        model=formats.read_camera_model(root / "models"),
        track=PoseTrack(formats.read_vo(scene_dir / formats.VO_FILE), sdk=sdk_interpolation),
        lidar_timestamps=formats.read_timestamps(scene_dir / f"{formats.LIDAR}.timestamps"),
        G_vehicle_laser=build_se3(formats.read_extrinsics(
            root / "extrinsics" / f"{formats.LIDAR}.txt")),
        G_camera_vehicle=build_se3(formats.read_extrinsics(root / "extrinsics" / "stereo.txt")),
    )


@dataclass(frozen=True)
class Task:
    """One unit of work: ``kind`` in rgb / depth / mean for frame ``t`` of ``scene``."""

    kind: str
    root: Path
    scene: str
    t: int
    sdk_interpolation: bool
    skip_bad: bool
    full_image: bool = False


@dataclass
class Result:
    """What a task did: ``status`` written / skipped / bad; ``value`` of a mean task."""

    status: str
    message: str = ""
    value: float | None = None


def _rgb(task: Task) -> Result:
    out = task.root / rgb_relpath(task.scene, task.t)
    if out.is_file():
        return Result("skipped")
    context = scene_context(task.root, task.scene, task.sdk_interpolation)
    raw = read_bayer(task.root / task.scene / formats.CAMERA_DIR / f"{task.t}.png")
    write_image_atomic(out, camera.load_rgb(raw, context.model))
    return Result("written")


def _depth(task: Task) -> Result:
    out = depth_dir(task.root, task.scene, task.sdk_interpolation) / f"{task.t}.pcd.bin"
    if out.is_file():
        return Result("skipped")
    context = scene_context(task.root, task.scene, task.sdk_interpolation)
    bad: list[str] = []

    def on_bad(err: formats.ScanReadError) -> None:
        if not task.skip_bad:
            raise err
        bad.append(str(err))

    points = laser.accumulate(task.root / task.scene / formats.LIDAR, context.lidar_timestamps,
                              context.track, context.G_vehicle_laser, context.G_camera_vehicle,
                              task.t, on_bad_scan=on_bad)
    write_bytes_atomic(out, laser.pointcloud_bytes(points))
    return Result("bad" if bad else "written", "; ".join(bad))


def image_mean(rgb: np.ndarray, full_image: bool) -> float:
    """Mean of an ``[H,W,3]`` uint8 image in [0, 1]: over the cropped rows, or all (Q13)."""
    rows = rgb.shape[0] if full_image else camera.crop_height(rgb.shape[0])
    return float(rgb[:rows].astype(np.float64).mean() / 255.0)


def _mean(task: Task) -> Result:
    rgb = read_image(task.root / rgb_relpath(task.scene, task.t))
    return Result("written", value=image_mean(rgb, task.full_image))


_HANDLERS: dict[str, Callable[[Task], Result]] = {"rgb": _rgb, "depth": _depth, "mean": _mean}


def run_task(task: Task) -> tuple[Task, Result]:
    """Run one task; with ``skip_bad`` a corrupt input becomes a ``bad`` result, else it raises."""
    try:
        return task, _HANDLERS[task.kind](task)
    except BadInputError as err:
        if not task.skip_bad:
            raise
        return task, Result("bad", str(err))


class Runner:
    """Runs tasks in a pool of ``workers`` processes (in this one when ``workers <= 1``)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool = multiprocessing.get_context("spawn").Pool(workers) if workers > 1 else None

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()

    def run(self, tasks: Sequence[Task], desc: str) -> list[tuple[Task, Result]]:
        """All results (in completion order), with a tqdm progress bar."""
        if not tasks:
            return []
        if self.pool is None:
            results: Iterable[tuple[Task, Result]] = map(run_task, tasks)
        else:
            chunks = max(1, len(tasks) // (8 * self.workers))
            results = self.pool.imap_unordered(run_task, tasks, chunksize=chunks)
        return list(tqdm(results, total=len(tasks), desc=desc, unit="frame"))


# --------------------------------------------------------------------------------------------
# Splits, poses, filter, driver
# --------------------------------------------------------------------------------------------


def scene_splits(root: Path, scene: str, modes: Sequence[str]) -> dict[str, list[tuple[int, ...]]]:
    """The split lines of ``scene`` for ``modes``, checked against ``stereo.timestamps``."""
    stamps = set(formats.read_timestamps(root / scene / "stereo.timestamps").tolist())
    splits = {}
    for mode in modes:
        path = formats.split_path(root, scene, mode)
        lines = formats.read_split_file(path, triplets=mode != "test")
        for line in lines:
            unknown = [t for t in line if t not in stamps]
            if unknown:
                raise formats.RobotCarFormatError(
                    f"{path}: timestamp {unknown[0]} is not a frame of "
                    f"{root / scene / 'stereo.timestamps'}"
                )
        splits[mode] = lines
    return splits


def pose_records(track: PoseTrack, lines: Iterable[tuple[int, ...]]) -> list[dict[str, Any]]:
    """The authors' pose records: T_key^-1 @ T_prev and T_key^-1 @ T_next per triplet."""
    records = {}
    for prev, key, nxt in lines:
        records[key] = {
            "timestamp": int(key),
            "pose_to_prev": track.relative(prev, key).tolist(),
            "pose_to_next": track.relative(nxt, key).tolist(),
        }
    return list(records.values())


def filtered_keys(lines: Sequence[tuple[int, int, int]], means: dict[int, float],
                  poses: dict[int, dict[str, Any]], static_threshold: float
                  ) -> tuple[list[int], Counter[str]]:
    """Key frames the authors' filter rejects, in line order, and the reasons counted."""
    rejected, reasons = [], Counter()
    for prev, key, nxt in lines:
        record = poses[key]
        moves = [np.linalg.norm(np.asarray(record[k])[:3, 3])
                 for k in ("pose_to_prev", "pose_to_next")]
        if min(moves) < static_threshold:
            reasons["static"] += 1
        elif (means[key] >= OVEREXPOSED_MEAN or abs(means[prev] - means[key]) > JUMP_THRESHOLD
              or abs(means[nxt] - means[key]) > JUMP_THRESHOLD):
            reasons["overexposed"] += 1
        else:
            continue
        rejected.append(key)
    return rejected, reasons


@dataclass
class PrepareReport:
    """Counts per step: written / skipped / bad, and the bad inputs' messages."""

    counts: Counter[str] = field(default_factory=Counter)
    bad: list[str] = field(default_factory=list)

    def add(self, step: str, results: Iterable[tuple[Task, Result]]) -> None:
        for _, result in results:
            self.counts[f"{step}_{result.status}"] += 1
            if result.status == "bad":
                self.bad.append(result.message)


def prepare(
    root: str | Path,
    scenes: Sequence[str] = (formats.DAY_SCENE, formats.NIGHT_SCENE),
    workers: int = 1,
    skip_bad: bool = False,
    sdk_interpolation: bool = False,
    filter_full_image: bool = False,
    static_threshold: float = STATIC_THRESHOLD,
) -> PrepareReport:
    """Prepare ``scenes`` under ``root`` (module docstring); resumable and idempotent.

    Raises:
        RobotCarLayoutError / RobotCarFormatError: a missing scene, model, LUT, extrinsics,
            VO, timestamps or split file, or a split entry that is not a stereo frame.
        ImageReadError / ScanReadError: a corrupt raw image or scan (unless ``skip_bad``).
    """
    root = Path(root).expanduser().absolute()
    with Runner(workers) as runner:
        return _prepare(root, scenes, runner, skip_bad, sdk_interpolation, filter_full_image,
                        static_threshold)


def _prepare(root: Path, scenes: Sequence[str], runner: Runner, skip_bad: bool,
             sdk_interpolation: bool, filter_full_image: bool, static_threshold: float
             ) -> PrepareReport:
    report = PrepareReport()
    filter_lines: dict[str, list[tuple[int, int, int]]] = {}
    for scene in scenes:
        modes = SCENE_MODES.get(scene, ("train", "val", "test"))
        context = scene_context(root, scene, sdk_interpolation)
        splits = scene_splits(root, scene, modes)
        frames = sorted({t for lines in splits.values() for line in lines for t in line})
        for folder in (root / scene / RGB_DIR, depth_dir(root, scene, sdk_interpolation)):
            for stale in folder.glob(".*.tmp"):  # left by a killed run; outputs are renamed
                stale.unlink()
        common = dict(root=root, scene=scene, sdk_interpolation=sdk_interpolation,
                      skip_bad=skip_bad)
        report.add("rgb", runner.run([Task("rgb", t=t, **common) for t in frames], f"{scene} rgb"))
        triplets = splits.get("train", []) + splits.get("val", [])
        pose_file = poses_path(root, scene, sdk_interpolation)
        if pose_file.is_file():
            report.counts["poses_skipped"] += 1
        else:
            write_json_atomic(pose_file, pose_records(context.track, triplets), indent=0)
            report.counts["poses_written"] += 1
        keys = sorted({line[1] for line in splits.get("val", [])}
                      | {line[0] for line in splits.get("test", [])})
        report.add("depth", runner.run([Task("depth", t=t, **common) for t in keys],
                                       f"{scene} depth"))
        if "train" in splits:
            filter_lines[scene] = splits["train"]
    _write_filter(root, filter_lines, report, runner, skip_bad, sdk_interpolation,
                  filter_full_image, static_threshold)
    return report


def _write_filter(root: Path, filter_lines: dict[str, list[tuple[int, int, int]]],
                  report: PrepareReport, runner: Runner, skip_bad: bool, sdk_interpolation: bool,
                  filter_full_image: bool, static_threshold: float) -> None:
    out = filter_path(root, filter_full_image, sdk_interpolation)
    if out.is_file() or not filter_lines:
        report.counts["filter_skipped"] += 1
        return
    rejected: list[int] = []
    for scene, lines in filter_lines.items():
        frames = sorted({t for line in lines for t in line})
        tasks = [Task("mean", root, scene, t, sdk_interpolation, skip_bad, filter_full_image)
                 for t in frames]
        results = runner.run(tasks, f"{scene} filter")
        report.add("filter_read", [(t, r) for t, r in results if r.status == "bad"])
        means = {task.t: r.value for task, r in results if r.value is not None}
        usable = [line for line in lines if all(t in means for t in line)]
        rejected += [line[1] for line in lines if line not in usable]  # bad inputs: filtered
        poses = {r["timestamp"]: r for r in
                 _load_poses(poses_path(root, scene, sdk_interpolation))}
        keys, reasons = filtered_keys(usable, means, poses, static_threshold)
        rejected += keys
        for reason, count in reasons.items():
            report.counts[f"filter_{reason}"] += count
    write_bytes_atomic(out, "".join(f"{t}\n" for t in rejected).encode())
    report.counts["filter_written"] += 1


def _load_poses(path: Path) -> list[dict[str, Any]]:
    with path.open("r", encoding="utf-8") as f:
        return json.load(f)
