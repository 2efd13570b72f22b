"""nuScenes CAM_FRONT reader for md4all (spec §2): images, context frames, K, pose and LiDAR GT.

The reader does not use the devkit at run time: ``NuScenes()`` loads all 13 tables (more than a
million annotations for trainval). It reads only the seven tables it needs with :mod:`json`,
builds a flat index of samples once and caches it as JSON under ``<dataroot>/.md4all_cache/``.
A worker then reads only the images and the key frame's ``.pcd.bin``.

Behaviour and its relation to the authors' code (spec §2, §15):

- Splits: ``<dataroot>/v1.0-<version>/splits.json`` (name -> scene names, devkit 1.2.0 custom
  splits) if present, else the official ``create_splits_scenes()``. Unlike the devkit's
  ``get_scenes_of_split``, splits.json also defines official names (``train``/``val``/``test``
  of the synthetic world); names it does not define are errors. For ``mini`` the names
  ``train``/``val`` mean ``mini_train``/``mini_val`` (the authors used scene indices 1 and 9 of
  v1.0-mini as val instead).
- Conditions: per scene from its description (``condition_from_description``); for v1.0-test from
  the authors' filename ranges (:data:`TEST_CONDITION_RANGES`).
- Context frames -1/+1 are the neighbouring CAM_FRONT sample_data records (usually sweeps). A key
  frame whose context is missing (the first/last of a scene) is dropped. The authors instead
  duplicate the neighbouring key frame in train/val mode (Q14).
- Static filtering (train split only): the mean ego speed to the previous and next camera frame
  must reach ``min_speed``; ``train_samples_dynamic.json``, if present, is the allow-list instead.
- K: the key frame's own ``camera_intrinsic`` (``intrinsics="per_sample"``) or the authors' first
  CAM_FRONT calibration for every sample (``"first"``, Q1), at the original image resolution.
- Depth GT: the key frame's LIDAR_TOP scan projected as ``map_pointcloud_to_image`` does, in
  float64; collisions keep the nearest point, or the last one written (``"last"``, Q16).
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from md4all.data import keys
from md4all.data.conditions import (
    DAY_CLEAR,
    DAY_RAIN,
    FRAME_CONDITIONS,
    NIGHT_CLEAR,
    condition_from_description,
)
from md4all.data.image_cache import ResizedImageCache
from md4all.data.io import read_image, read_lidar_bin, write_json_atomic
from md4all.geometry.camera import scale_intrinsics
from md4all.geometry.rotations import quaternion_to_rotation

log = logging.getLogger(__name__)

CAMERA = "CAM_FRONT"
LIDAR = "LIDAR_TOP"
TABLES = ("scene", "sample", "sample_data", "calibrated_sensor", "sensor", "ego_pose", "log")
SPLITS_FILE = "splits.json"
DYNAMIC_FILE = "train_samples_dynamic.json"
CACHE_DIRNAME = ".md4all_cache"
INDEX_FORMAT = 1
MIN_DEPTH = 1.0  # metres; map_pointcloud_to_image's min_dist (strict)

OFFICIAL_SPLITS: dict[str, tuple[str, ...]] = {
    "trainval": ("train", "val", "train_detect", "train_track"),
    "test": ("test",),
    "mini": ("mini_train", "mini_val"),
}
MINI_ALIASES = {"train": "mini_train", "val": "mini_val"}
TRAIN_SPLITS = frozenset({"train", "mini_train", "train_detect", "train_track"})

# Spec §2.3: v1.0-test has no condition metadata. The authors label a test scene by comparing
# the basename (no extension) of its first CAM_FRONT key frame against these inclusive ranges.
TEST_CONDITION_RANGES: tuple[tuple[str, str, str], ...] = (
    (
        DAY_RAIN,
        "n008-2018-09-18-14-18-33-0400__CAM_FRONT__1537294719112404",
        "n008-2018-09-18-14-18-33-0400__CAM_FRONT__1537295445612404",
    ),
    (
        NIGHT_CLEAR,
        "n015-2018-11-14-19-21-41+0800__CAM_FRONT__1542194502662460",
        "n015-2018-11-14-19-52-02+0800__CAM_FRONT__1542196694912460",
    ),
)

Record = dict[str, Any]


class DatasetLayoutError(FileNotFoundError):
    """The dataset folder does not have the expected layout."""


# --------------------------------------------------------------------------------------------
# Layout, tables, splits, conditions
# --------------------------------------------------------------------------------------------


def normalize_version(version: str) -> str:
    """``"v1.0-trainval"`` or ``"trainval"`` -> ``"trainval"`` (also ``test``, ``mini``, ...)."""
    short = version.removeprefix("v1.0-")
    if not short or "/" in short or "\\" in short:
        raise ValueError(f"invalid nuScenes version {version!r}; expected e.g. 'trainval'")
    return short


def _expected_layout(root: Path, short: str) -> str:
    folder = f"v1.0-{short}"
    return (
        "Expected either the devkit dataroot itself\n"
        f"  {root}/\n    {folder}/  scene.json sample.json sample_data.json ... (13 tables)\n"
        "    samples/CAM_FRONT/  samples/LIDAR_TOP/  sweeps/CAM_FRONT/  maps/\n"
        "or md4all's parent layout (one devkit dataroot per version)\n"
        f"  {root}/\n    {short}/\n      {folder}/  *.json\n"
        "      samples/CAM_FRONT/  samples/LIDAR_TOP/  sweeps/CAM_FRONT/  maps/"
    )


def resolve_dataroot(root: str | Path, version: str) -> Path:
    """The absolute devkit dataroot for ``version`` under ``root`` (spec §2.1).

    ``root`` is either the devkit dataroot (it contains ``v1.0-<version>/``) or the parent
    layout ``root/<version>/v1.0-<version>/``.

    Raises:
        DatasetLayoutError: neither layout is found; the message names the paths searched.
    """
    short = normalize_version(version)
    root = Path(root).expanduser().absolute()
    folder = f"v1.0-{short}"
    candidates = (root, root / short)
    for candidate in candidates:
        if (candidate / folder).is_dir():
            return candidate
    searched = ", ".join(str(c / folder) for c in candidates)
    state = "" if root.is_dir() else f"{root} does not exist. "
    raise DatasetLayoutError(
        f"no nuScenes {folder} tables found: {state}Searched {searched}.\n"
        + _expected_layout(root, short)
    )


def load_table(table_dir: Path, name: str) -> list[Record]:
    """Parse ``<table_dir>/<name>.json``, a JSON list of records."""
    path = table_dir / f"{name}.json"
    try:
        with path.open("r", encoding="utf-8") as f:
            table = json.load(f)
    except FileNotFoundError:
        raise DatasetLayoutError(f"nuScenes table {path} does not exist") from None
    if not isinstance(table, list):
        raise ValueError(f"{path}: expected a JSON list of records, got {type(table).__name__}")
    return table


def split_scene_names(table_dir: Path, version: str, split: str) -> tuple[str, list[str], bool]:
    """The scene names of ``split``: from ``splits.json`` if present, else the official splits.

    Returns:
        ``(resolved split name, scene names, whether they come from splits.json)``.
    """
    short = normalize_version(version)
    custom = table_dir / SPLITS_FILE
    if custom.is_file():
        with custom.open("r", encoding="utf-8") as f:
            splits = json.load(f)
        if not isinstance(splits, dict) or split not in splits:
            names = sorted(splits) if isinstance(splits, dict) else []
            raise ValueError(f"split {split!r} is not defined in {custom} (it defines {names})")
        scenes = splits[split]
        if not isinstance(scenes, list) or not all(isinstance(s, str) for s in scenes):
            raise ValueError(f"{custom}: split {split!r} must be a list of scene names")
        return split, scenes, True
    if short == "mini":
        split = MINI_ALIASES.get(split, split)
    valid = OFFICIAL_SPLITS.get(short, ())
    if split not in valid:
        raise ValueError(
            f"split {split!r} is not an official split of v1.0-{short} (valid: {list(valid)}); "
            f"to define custom splits write {custom}"
        )
    from nuscenes.utils.splits import create_splits_scenes  # heavy import, only when needed

    return split, list(create_splits_scenes()[split]), False


def condition_of_test_scene(first_camera_filename: str) -> str:
    """The authors' v1.0-test label from the scene's first CAM_FRONT file (spec §2.3)."""
    stem = Path(first_camera_filename).name.split(".")[0]
    for condition, first, last in TEST_CONDITION_RANGES:
        if first <= stem <= last:
            return condition
    return DAY_CLEAR


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def pose_matrix(translation: Sequence[float], rotation: Sequence[float]) -> np.ndarray:
    """``[4,4]`` float64 child -> parent transform of a calibrated_sensor or ego_pose record."""
    T = np.eye(4)
    T[:3, :3] = quaternion_to_rotation(rotation)
    T[:3, 3] = translation
    return T


def lidar_depth_map(
    points: np.ndarray,
    cam_from_lidar: np.ndarray,
    intrinsic: np.ndarray,
    image_size: tuple[int, int],
    collision: str = "nearest",
    min_depth: float = MIN_DEPTH,
) -> np.ndarray:
    """Rasterise LiDAR points into a sparse depth map (spec §2.6, devkit B.7).

    Args:
        points: ``[N,>=3]`` points in the LiDAR frame (x, y, z first).
        cam_from_lidar: ``[4,4]`` LiDAR -> camera transform.
        intrinsic: ``[3,3]`` camera matrix at the image resolution.
        image_size: ``(W, H)`` of the image.
        collision: ``"nearest"`` (z-buffer) or ``"last"`` (last point written wins, the authors').
        min_depth: points with camera z <= this are dropped.

    Returns:
        ``[1,H,W]`` float32 camera-z depth in metres, 0 where no point projects. A point is kept
        if z > min_depth, 1 < u < W-1 and 1 < v < H-1; its pixel is ``(int(v), int(u))``.
    """
    if collision not in ("nearest", "last"):
        raise ValueError(f"collision must be 'nearest' or 'last', got {collision!r}")
    width, height = image_size
    M = np.asarray(cam_from_lidar, dtype=np.float64)
    cam = points[:, :3].astype(np.float64) @ M[:3, :3].T + M[:3, 3]
    depth = cam[:, 2]
    uvw = cam @ np.asarray(intrinsic, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        u = uvw[:, 0] / uvw[:, 2]
        v = uvw[:, 1] / uvw[:, 2]
    keep = (depth > min_depth) & (u > 1) & (u < width - 1) & (v > 1) & (v < height - 1)
    ui, vi, d = u[keep].astype(np.int32), v[keep].astype(np.int32), depth[keep]
    if collision == "last":
        out = np.zeros((height, width), dtype=np.float32)
        out[vi, ui] = d
    else:
        buf = np.full((height, width), np.inf)
        np.minimum.at(buf, (vi, ui), d)
        out = np.where(np.isfinite(buf), buf, 0.0).astype(np.float32)
    return out[None]


# --------------------------------------------------------------------------------------------
# Index
# --------------------------------------------------------------------------------------------


class _Tables:
    """The seven tables the reader needs, with token lookups and key frames per channel."""

    def __init__(self, table_dir: Path) -> None:
        self.dir = table_dir
        t = {name: load_table(table_dir, name) for name in TABLES}
        self.scenes: list[Record] = t["scene"]
        self.sensor_table: list[Record] = t["sensor"]
        self.cs_table: list[Record] = t["calibrated_sensor"]
        self.sample = {r["token"]: r for r in t["sample"]}
        self.sd = {r["token"]: r for r in t["sample_data"]}
        self.cs = {r["token"]: r for r in self.cs_table}
        self.ego = {r["token"]: r for r in t["ego_pose"]}
        channel_of_sensor = {r["token"]: r["channel"] for r in self.sensor_table}
        self.channel_of_cs = {
            r["token"]: channel_of_sensor[r["sensor_token"]] for r in self.cs_table
        }
        # Key frame per (channel, sample); the last in table order wins, as in the devkit.
        self.key: dict[str, dict[str, Record]] = {CAMERA: {}, LIDAR: {}}
        for r in t["sample_data"]:
            channel = self.channel_of_cs[r["calibrated_sensor_token"]]
            if r["is_key_frame"] and channel in self.key:
                self.key[channel][r["sample_token"]] = r

    def key_frame(self, channel: str, sample_token: str) -> Record | None:
        return self.key[channel].get(sample_token)

    def neighbour(self, sd: Record, shift: int) -> Record | None:
        """The sample_data ``shift`` steps along prev (<0) / next (>0), None past the chain end."""
        link = "next" if shift > 0 else "prev"
        for _ in range(abs(shift)):
            token = sd[link]
            if not token:
                return None
            sd = self.sd[token]
        return sd

    def camera_pose(self, sd: Record) -> np.ndarray:
        """``[4,4]`` camera -> global at the time of ``sd``: E · C (float64)."""
        cs = self.cs[sd["calibrated_sensor_token"]]
        ego = self.ego[sd["ego_pose_token"]]
        return pose_matrix(ego["translation"], ego["rotation"]) @ pose_matrix(
            cs["translation"], cs["rotation"]
        )

    def ego_speed(self, sd: Record) -> float | None:
        """Mean ego speed (m/s) to the previous and next frame of the channel; None at an end."""
        if not sd["prev"] or not sd["next"]:
            return None
        here = np.asarray(self.ego[sd["ego_pose_token"]]["translation"], dtype=np.float64)
        speeds = []
        for token in (sd["prev"], sd["next"]):
            other = self.sd[token]
            dt = abs(sd["timestamp"] - other["timestamp"]) * 1e-6
            if dt == 0:
                raise ValueError(
                    f"sample_data {sd['token']} and {token} have the same timestamp; "
                    "cannot compute the ego speed"
                )
            there = np.asarray(self.ego[other["ego_pose_token"]]["translation"], dtype=np.float64)
            speeds.append(np.linalg.norm(here - there) / dt)
        return float(np.mean(speeds))

    def intrinsic(self, sd: Record) -> list[list[float]]:
        cs = self.cs[sd["calibrated_sensor_token"]]
        return _check_intrinsic(cs, self.dir)

    def first_camera_intrinsic(self) -> list[list[float]]:
        """Q1: the first calibrated_sensor of the first sensor whose channel is CAM_FRONT."""
        sensor = next((r for r in self.sensor_table if r["channel"] == CAMERA), None)
        cs = next(
            (r for r in self.cs_table if sensor and r["sensor_token"] == sensor["token"]), None
        )
        if cs is None:
            raise ValueError(f"{self.dir}: no {CAMERA} calibrated_sensor record")
        return _check_intrinsic(cs, self.dir)


def _check_intrinsic(cs: Record, table_dir: Path) -> list[list[float]]:
    K = cs.get("camera_intrinsic")
    if not K or np.asarray(K).shape != (3, 3):
        raise ValueError(
            f"{table_dir}/calibrated_sensor.json: record {cs['token']} has camera_intrinsic "
            f"{K!r}, expected a 3x3 matrix"
        )
    return [[float(x) for x in row] for row in K]


def _matrix(a: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in a]


def _read_allow_list(path: Path) -> set[str]:
    """Sample tokens of ``train_samples_dynamic.json`` (a list of sample records or tokens)."""
    with path.open("r", encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a JSON list of sample records with 'token'")
    try:
        return {r["token"] if isinstance(r, dict) else str(r) for r in data}
    except KeyError:
        raise ValueError(f"{path}: a sample record has no 'token' field") from None


def _sample_record(
    tables: _Tables,
    sample_token: str,
    scene: str,
    condition: str,
    cam: Record,
    frame_ids: Sequence[int],
    K_first: list[list[float]] | None,
) -> Record | None:
    """One index entry (JSON-serialisable), or None when a context frame is missing."""
    frames = {0: cam}
    for fid in frame_ids:
        if fid != 0:
            neighbour = tables.neighbour(cam, fid)
            if neighbour is None:
                return None
            frames[fid] = neighbour
    key_pose = tables.camera_pose(cam)
    pose_gt = {
        str(fid): _matrix(np.linalg.inv(tables.camera_pose(sd)) @ key_pose)
        for fid, sd in frames.items()
        if fid != 0
    }
    lidar = tables.key_frame(LIDAR, sample_token)
    lidar_entry = None
    if lidar is not None:
        cs = tables.cs[lidar["calibrated_sensor_token"]]
        ego = tables.ego[lidar["ego_pose_token"]]
        lidar_pose = pose_matrix(ego["translation"], ego["rotation"]) @ pose_matrix(
            cs["translation"], cs["rotation"]
        )
        lidar_entry = {
            "filename": lidar["filename"],
            "cam_from_lidar": _matrix(np.linalg.inv(key_pose) @ lidar_pose),
            "intrinsic": tables.intrinsic(cam),
        }
    return {
        "token": sample_token,
        "scene": scene,
        "condition": condition,
        "filenames": {str(fid): sd["filename"] for fid, sd in frames.items()},
        "K": K_first if K_first is not None else tables.intrinsic(cam),
        "pose_gt": pose_gt,
        "lidar": lidar_entry,
    }


def build_index(
    dataroot: Path,
    version: str,
    split: str,
    conditions: Sequence[str],
    frame_ids: Sequence[int],
    drop_static: bool,
    min_speed: float,
    intrinsics: str,
) -> tuple[list[Record], dict[str, Any]]:
    """Parse the tables and list the usable CAM_FRONT key frames of ``split``.

    Returns:
        ``(samples, stats)``: JSON-serialisable sample records in scene order, and counts
        (scenes/samples per condition, dropped static / missing-context samples).
    """
    short = normalize_version(version)
    table_dir = dataroot / f"v1.0-{short}"
    split, names, custom = split_scene_names(table_dir, short, split)
    tables = _Tables(table_dir)
    by_name = {s["name"]: s for s in tables.scenes}
    missing = [n for n in names if n not in by_name]
    if custom and missing:
        raise ValueError(
            f"{table_dir / SPLITS_FILE}: split {split!r} names unknown scenes {missing}"
        )
    wanted = set(names)
    selected = [s for s in tables.scenes if s["name"] in wanted]

    filter_static = drop_static and split in TRAIN_SPLITS
    allow_path = table_dir / DYNAMIC_FILE
    allow = _read_allow_list(allow_path) if filter_static and allow_path.is_file() else None
    K_first = tables.first_camera_intrinsic() if intrinsics == "first" else None

    samples: list[Record] = []
    scenes_per_condition: Counter[str] = Counter()
    dropped = Counter({"static": 0, "context": 0})
    for scene in selected:
        sample_tokens = _scene_sample_tokens(tables, scene)
        cams = [_camera_key_frame(tables, tok, scene) for tok in sample_tokens]
        if short == "test":
            condition = condition_of_test_scene(cams[0]["filename"]) if cams else DAY_CLEAR
        else:
            condition = condition_from_description(scene.get("description", ""))
        if condition not in conditions:
            continue
        scenes_per_condition[condition] += 1
        for tok, cam in zip(sample_tokens, cams, strict=True):
            if filter_static and not _is_dynamic(tables, tok, cam, allow, min_speed):
                dropped["static"] += 1
                continue
            record = _sample_record(tables, tok, scene["name"], condition, cam, frame_ids, K_first)
            if record is None:
                dropped["context"] += 1
                continue
            samples.append(record)
    stats = {
        "split": split,
        "scenes_missing_from_tables": len(missing),
        "scenes": dict(scenes_per_condition),
        "samples": dict(Counter(r["condition"] for r in samples)),
        "dropped_static": dropped["static"],
        "dropped_context": dropped["context"],
        "static_filter": "off" if not filter_static else ("allow-list" if allow else "speed"),
    }
    return samples, stats


def _scene_sample_tokens(tables: _Tables, scene: Record) -> list[str]:
    tokens = []
    token = scene["first_sample_token"]
    while token:
        if token not in tables.sample:
            raise ValueError(
                f"{tables.dir}/sample.json: scene {scene['name']} links unknown sample {token}"
            )
        tokens.append(token)
        token = tables.sample[token]["next"]
    return tokens


def _camera_key_frame(tables: _Tables, sample_token: str, scene: Record) -> Record:
    cam = tables.key_frame(CAMERA, sample_token)
    if cam is None:
        raise ValueError(
            f"{tables.dir}/sample_data.json: sample {sample_token} of {scene['name']} has no "
            f"{CAMERA} key frame"
        )
    return cam


def _is_dynamic(
    tables: _Tables, token: str, cam: Record, allow: set[str] | None, min_speed: float
) -> bool:
    if allow is not None:
        return token in allow
    speed = tables.ego_speed(cam)
    return speed is not None and speed >= min_speed


def _file_stamps(paths: Iterable[Path]) -> dict[str, list[int]]:
    """``{name: [size, mtime_ns]}`` of each existing file."""
    stamps = {}
    for path in paths:
        if path.is_file():
            st = path.stat()
            stamps[path.name] = [st.st_size, st.st_mtime_ns]
    return stamps


# --------------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------------


class NuScenesDepth(torch.utils.data.Dataset):
    """nuScenes CAM_FRONT key frames with temporal context, K, pose GT and LiDAR depth GT.

    ``__getitem__`` returns the raw item (before ``transform``), keys from :mod:`md4all.data.keys`:
    ``IMAGE`` dict[fid, [H,W,3] uint8 RGB]; ``FILENAME`` dict[fid, str] relative to the
    dataroot; ``K`` [4,4] float32 at the original resolution; ``POSE_GT`` dict[fid, [4,4]
    float32] key camera -> frame fid camera, fid != 0; ``DEPTH_GT`` [1,H,W] float32 (if
    ``load_depth``); ``CONDITION`` str; ``SAMPLE_ID`` the sample token; ``"dataroot"`` str.

    With ``image_cache_dir`` and ``image_size`` the camera images come from a
    :class:`ResizedImageCache` at ``image_size`` and ``K`` is scaled to it (the LiDAR depth GT is
    still projected at the original resolution): the same values the transform would compute,
    without decoding the full-size JPEGs every epoch.
    """

    def __init__(
        self,
        root: str | Path,
        version: str = "trainval",
        split: str = "train",
        conditions: Sequence[str] = (DAY_CLEAR,),
        frame_ids: Sequence[int] = (0, -1, 1),
        drop_static: bool = True,
        min_speed: float = 0.5,
        intrinsics: str = "per_sample",
        lidar_collision: str = "nearest",
        load_depth: bool = True,
        cache_dir: str | Path | None = None,
        transform: Callable[[dict], dict] | None = None,
        image_cache_dir: str | Path | None = None,
        image_size: Sequence[int] | None = None,
    ) -> None:
        if isinstance(conditions, str):
            conditions = (conditions,)
        unknown = [c for c in conditions if c not in FRAME_CONDITIONS]
        if unknown:
            raise ValueError(f"unknown conditions {unknown}; expected some of {FRAME_CONDITIONS}")
        if 0 not in frame_ids:
            raise ValueError(f"frame_ids must contain the key frame 0, got {tuple(frame_ids)}")
        if intrinsics not in ("per_sample", "first"):
            raise ValueError(f"intrinsics must be 'per_sample' or 'first', got {intrinsics!r}")
        if lidar_collision not in ("nearest", "last"):
            raise ValueError(
                f"lidar_collision must be 'nearest' or 'last', got {lidar_collision!r}"
            )
        self.version = normalize_version(version)
        self.dataroot = resolve_dataroot(root, self.version)
        self.split = split
        self.conditions = tuple(sorted(set(conditions)))
        self.frame_ids = tuple(sorted(set(int(f) for f in frame_ids)))
        self.lidar_collision = lidar_collision
        self.load_depth = load_depth
        self.transform = transform
        self.cache_dir = Path(cache_dir) if cache_dir is not None else self.dataroot / CACHE_DIRNAME
        self.image_cache = None
        if image_cache_dir is not None:
            if image_size is None or len(image_size) != 2:
                raise ValueError("image_cache_dir needs image_size=[height, width]")
            self.image_cache = ResizedImageCache(image_cache_dir, *(int(v) for v in image_size))
        self.samples, self.stats = self._load_or_build(drop_static, float(min_speed), intrinsics)

    def _cache_key(self, drop_static: bool, min_speed: float, intrinsics: str) -> dict[str, Any]:
        table_dir = self.dataroot / f"v1.0-{self.version}"
        paths = [table_dir / f"{name}.json" for name in TABLES]
        for path in paths:
            if not path.is_file():
                raise DatasetLayoutError(
                    f"nuScenes table {path} does not exist.\n"
                    + _expected_layout(self.dataroot, self.version)
                )
        paths += [table_dir / SPLITS_FILE, table_dir / DYNAMIC_FILE]
        return {
            "format": INDEX_FORMAT,
            "dataroot": str(self.dataroot.resolve()),
            "version": self.version,
            "split": self.split,
            "conditions": list(self.conditions),
            "frame_ids": list(self.frame_ids),
            "drop_static": drop_static,
            "min_speed": min_speed,
            "intrinsics": intrinsics,
            "files": _file_stamps(paths),
        }

    def _load_or_build(
        self, drop_static: bool, min_speed: float, intrinsics: str
    ) -> tuple[list[Record], dict[str, Any]]:
        key = self._cache_key(drop_static, min_speed, intrinsics)
        digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
        self.index_path = self.cache_dir / f"nuscenes-{self.version}-{self.split}-{digest}.json"
        cached = self._read_cache(key)
        if cached is not None:
            samples, stats = cached
            self._log_stats(stats, source=f"cache {self.index_path}")
            return samples, stats
        samples, stats = build_index(
            self.dataroot,
            self.version,
            self.split,
            self.conditions,
            self.frame_ids,
            drop_static,
            min_speed,
            intrinsics,
        )
        try:
            write_json_atomic(self.index_path, {"key": key, "stats": stats, "samples": samples})
        except OSError as err:
            log.warning("cannot write the nuScenes index cache %s: %s", self.index_path, err)
        self._log_stats(stats, source="tables")
        return samples, stats

    def _read_cache(self, key: dict[str, Any]) -> tuple[list[Record], dict[str, Any]] | None:
        if not self.index_path.is_file():
            return None
        try:
            with self.index_path.open("r", encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError) as err:
            log.warning("ignoring unreadable index cache %s: %s", self.index_path, err)
            return None
        if not isinstance(data, dict) or data.get("key") != key:
            return None
        if not isinstance(data.get("samples"), list) or not isinstance(data.get("stats"), dict):
            log.warning("ignoring malformed index cache %s", self.index_path)
            return None
        return data["samples"], data["stats"]

    def _log_stats(self, stats: dict[str, Any], source: str) -> None:
        per_condition = ", ".join(
            f"{c}: {stats['samples'].get(c, 0)} samples / {n} scenes"
            for c, n in sorted(stats["scenes"].items())
        )
        log.info(
            "nuScenes v1.0-%s %s (from %s): %d samples (%s); dropped %d static (filter %s), "
            "%d without context frames %s",
            self.version,
            stats["split"],
            source,
            sum(stats["samples"].values()),
            per_condition or "none",
            stats["dropped_static"],
            stats["static_filter"],
            stats["dropped_context"],
            list(self.frame_ids),
        )

    def __len__(self) -> int:
        return len(self.samples)

    def conditions_of_items(self) -> list[str]:
        """The condition of every item, in index order (no file access)."""
        return [r["condition"] for r in self.samples]

    def translated_path(self, i: int, condition: str) -> Path:
        """Where the ``condition`` translation of item ``i``'s key frame lives (spec §2.9)."""
        return self.dataroot / "translated" / condition / self.samples[i]["filenames"]["0"]

    def filenames(self, i: int) -> dict[int, str]:
        """The camera images item ``i`` reads: frame id -> path relative to ``dataroot``."""
        return {int(fid): name for fid, name in self.samples[i]["filenames"].items()}

    def depth_path(self, i: int) -> Path | None:
        """The LIDAR_TOP ``.pcd.bin`` of item ``i``'s depth GT (None: its sample has none)."""
        lidar = self.samples[i]["lidar"]
        return None if lidar is None else self.dataroot / lidar["filename"]

    @staticmethod
    def read_points(path: Path) -> np.ndarray:
        """Read a depth-GT file as ``__getitem__`` does: ``[N,5]`` float32 LiDAR points."""
        return read_lidar_bin(path)

    def __getitem__(self, i: int) -> dict[str, Any]:
        record = self.samples[i]
        filenames = self.filenames(i)
        K = np.eye(4, dtype=np.float32)
        K[:3, :3] = record["K"]
        if self.image_cache is None:
            images = {fid: read_image(self.dataroot / name) for fid, name in filenames.items()}
            original_shape = images[0].shape[:2]
        else:
            loaded = {fid: self.image_cache.load(self.dataroot / name)
                      for fid, name in filenames.items()}
            images = {fid: image for fid, (image, _) in loaded.items()}
            original_shape = loaded[0][1]
            height, width = images[0].shape[:2]
            K = scale_intrinsics(K, width / original_shape[1], height / original_shape[0])
        item: dict[str, Any] = {
            keys.IMAGE: images,
            keys.FILENAME: filenames,
            keys.K: K,
            keys.POSE_GT: {
                int(fid): np.asarray(T, dtype=np.float32) for fid, T in record["pose_gt"].items()
            },
            keys.CONDITION: record["condition"],
            keys.SAMPLE_ID: record["token"],
            "dataroot": str(self.dataroot),
        }
        if self.load_depth:
            item[keys.DEPTH_GT] = self._depth(i, original_shape)
        return self.transform(item) if self.transform is not None else item

    def _depth(self, i: int, image_shape: tuple[int, ...]) -> np.ndarray:
        record = self.samples[i]
        path = self.depth_path(i)
        if path is None:
            raise ValueError(
                f"sample {record['token']} ({record['scene']}) has no {LIDAR} key frame; "
                "construct the dataset with load_depth=False"
            )
        points = self.read_points(path)
        lidar = record["lidar"]
        height, width = image_shape[:2]
        return lidar_depth_map(
            points,
            np.asarray(lidar["cam_from_lidar"]),
            np.asarray(lidar["intrinsic"]),
            (width, height),
            collision=self.lidar_collision,
        )
