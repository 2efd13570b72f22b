"""DENSE / Seeing Through Fog reader for md4all (spec dense_reference §2-§13).

- Samples: the ids of the official split files ``<root>/splits/<name>.txt`` (§8), de-duplicated
  in file order; each keeps md4all's condition of its ``labeltool_labels/<id>.json`` (§13,
  :func:`formats.condition_of_labels`: day-clear, day-light-fog, day-dense-fog, day-snow) when
  that condition is requested. Unlabelled, night, rain and bad-sensor samples are dropped and
  counted in :attr:`DenseDepth.stats`.
- CAN filters (§9.2, ``use_can_filters``): drop static (speed < ``min_speed_kmh``) and turning
  (|steering-wheel angle| > ``max_steering_deg``) samples, and those whose CAN files are
  missing (unknown, not stationary).
- Clips and triplets (§10): the key frame ``cam_stereo_left_lut/<id>.png`` and its history
  frames at offsets ``history_range`` form one clip with one speed. ``targets="keyframe"`` uses
  only the key frame as target; ``"clip"`` every clip frame that has both neighbours.
- ``POSE_GT``: translation-only, ``|t| = speed / 3.6 * |offset| / frame_rate_hz`` along the
  optical axis (md4all's velocity loss reads only the length).
- ``DEPTH_GT``: the single HDL64 scan of the key frame (``lidar_echo``), clutter-filtered and
  projected with the rectified P (:mod:`.lidar`), ``[1,H,W]`` at the rectified image size.
- Translations: ``<root>/translated/<condition>/cam_stereo_left_lut/<id>.png``.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from md4all.data import keys
from md4all.data.conditions import DAY_CLEAR, DENSE_CONDITIONS
from md4all.data.dense import formats, lidar
from md4all.data.reader import SampleListReader
from md4all.io import read_image, read_lidar_bin

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
TARGETS = ("keyframe", "clip")


class DenseDepth(SampleListReader):
    """DENSE left-camera frames with context, K, speed-derived pose GT and LiDAR depth GT.

    Args:
        root: the dataset root (calibration JSONs, sensor folders, ``splits/``).
        split: ``train`` / ``val`` / ``test`` (only names the split in logs and errors).
        split_files: names of the official split lists read, e.g. ``[train_clear_day]``.
        conditions: md4all conditions kept (:data:`DENSE_CONDITIONS`).
        frame_ids: ``[0]`` or ``[0, -1, 1]``.
        load_depth: read the LiDAR depth GT (key-frame targets only).
        targets: ``keyframe`` or ``clip`` (D3).
        history_range: ``[first, last]`` history offsets present around each key frame (D2).
        history_folder: history image folder, ``{offset}`` replaced by the signed offset.
        frame_rate_hz: camera frame rate of the history frames (D1).
        use_can_filters: drop static, turning and CAN-less samples (D4).
        min_speed_kmh, max_steering_deg: the static and turning thresholds.
        lidar_echo: ``strongest`` or ``last`` (D5).
        clutter_filter: ``dror`` or ``none``; ``dror``: :func:`lidar.dror_mask` keyword args.
        min_range, min_forward: the official LiDAR pre-filters (metres).
        transform: applied to the raw item.

    ``__getitem__`` returns the raw item: ``IMAGE`` dict[fid, [H,W,3] uint8]; ``FILENAME``;
    ``K`` [4,4] float32 of the rectified image; ``POSE_GT`` dict[fid, [4,4]] (fid != 0);
    ``DEPTH_GT`` [1,H,W] float32; ``CONDITION``; ``SAMPLE_ID`` (``<id>`` or ``<id>@<offset>``);
    ``DATAROOT``.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        split_files: Sequence[str] = ("train_clear_day",),
        conditions: Sequence[str] = (DAY_CLEAR,),
        frame_ids: Sequence[int] = (0, -1, 1),
        load_depth: bool = True,
        targets: str = "keyframe",
        history_range: Sequence[int] = (-5, 3),
        history_folder: str = "cam_stereo_left_raw_history_{offset}",
        frame_rate_hz: float = 10.0,
        use_can_filters: bool = True,
        min_speed_kmh: float = 1.0,
        max_steering_deg: float = 20.0,
        lidar_echo: str = "strongest",
        clutter_filter: str = "dror",
        dror: Mapping[str, float] | None = None,
        min_range: float = 1.5,
        min_forward: float = 2.5,
        transform: Callable[[dict], dict] | None = None,
    ) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if isinstance(conditions, str):
            conditions = (conditions,)
        unknown = [c for c in conditions if c not in DENSE_CONDITIONS]
        if unknown:
            raise ValueError(f"unknown DENSE conditions {unknown}; expected some of "
                             f"{list(DENSE_CONDITIONS)}")
        self.frame_ids = tuple(sorted({int(f) for f in frame_ids}))
        if self.frame_ids not in ((0,), (-1, 0, 1)):
            raise ValueError(f"frame_ids must be [0] or [0, -1, 1], got {list(frame_ids)}")
        if targets not in TARGETS:
            raise ValueError(f"targets must be one of {TARGETS}, got {targets!r}")
        if load_depth and targets != "keyframe":
            raise ValueError("load_depth needs targets='keyframe': only key frames have LiDAR")
        first, last = (int(v) for v in history_range)
        if not first <= 0 <= last:
            raise ValueError(f"history_range must be [first <= 0, last >= 0], got "
                             f"{list(history_range)}")
        if not frame_rate_hz > 0:
            raise ValueError(f"frame_rate_hz must be positive, got {frame_rate_hz}")
        if clutter_filter not in lidar.CLUTTER_FILTERS:
            raise ValueError(f"clutter_filter must be one of {lidar.CLUTTER_FILTERS}, got "
                             f"{clutter_filter!r}")
        formats.lidar_relpath("x", lidar_echo)  # validates the echo name
        self.root = Path(root).expanduser().absolute()
        self.split = split
        self.conditions = tuple(sorted(set(conditions)))
        self.load_depth = load_depth
        self.history_folder = history_folder
        self.frame_rate_hz = float(frame_rate_hz)
        self.lidar_echo = lidar_echo
        self.clutter_filter = clutter_filter
        self.dror = dict(dror or {})
        self.min_range, self.min_forward = float(min_range), float(min_forward)
        self.transform = transform
        self.calibration = formats.read_calibration(self.root)
        dropped: Counter[str] = Counter()
        kept: list[dict[str, Any]] = []
        seen: set[str] = set()
        for name in split_files:
            for sample_id in formats.read_split(self.root / "splits" / f"{name}.txt"):
                if sample_id in seen:
                    continue
                seen.add(sample_id)
                reason, record = self._select(sample_id, conditions, use_can_filters,
                                              min_speed_kmh, max_steering_deg)
                if reason:
                    dropped[reason] += 1
                else:
                    kept.append(record)
        # Targets: the key frame, or every clip frame with both neighbours (frame_ids [0]: all).
        offsets = [0]
        if targets == "clip":
            lo, hi = (first, last) if self.frame_ids == (0,) else (first + 1, last - 1)
            offsets = list(range(lo, hi + 1))
        elif self.frame_ids != (0,) and not (first <= -1 and last >= 1):
            raise ValueError(f"history_range {list(history_range)} has no neighbours -1/+1")
        self.samples = [{**record, "offset": o} for record in kept for o in offsets]
        self.stats = {"keyframes": len(kept), "dropped": dict(dropped)}
        log.info("DENSE %s: %d items from %d key frames %s, dropped %s", split,
                 len(self.samples), len(kept), dict(Counter(r["condition"] for r in kept)),
                 dict(dropped))

    def _select(self, sample_id: str, conditions: Sequence[str], use_can_filters: bool,
                min_speed_kmh: float, max_steering_deg: float) -> tuple[str, dict]:
        """(drop reason or "", sample record) of one split entry."""
        labels = formats.read_labels(self.root, sample_id)
        if labels is None:
            return "unlabelled", {}
        condition = formats.condition_of_labels(labels)
        if condition is None:
            return "other condition", {}
        if condition not in conditions:
            return f"not requested ({condition})", {}
        speed = formats.read_can_value(self.root, formats.SPEED_FOLDER, formats.SPEED_KEY,
                                       sample_id)
        if use_can_filters:
            steering = formats.read_can_value(self.root, formats.STEERING_FOLDER,
                                              formats.STEERING_KEY, sample_id)
            if speed is None or steering is None:
                return "no CAN", {}
            if speed < min_speed_kmh:
                return "static", {}
            if abs(steering) > max_steering_deg:
                return "turning", {}
        return "", {"id": sample_id, "condition": condition, "speed_kmh": speed}

    @property
    def dataroot(self) -> Path:
        """The folder the ``FILENAME`` entries are relative to (it holds ``translated/``)."""
        return self.root

    def filenames(self, i: int) -> dict[int, str]:
        """Frame id -> image path (relative to ``root``) of item ``i``."""
        sample = self.samples[i]
        return {fid: formats.image_relpath(sample["id"], sample["offset"] + fid,
                                           self.history_folder) for fid in self.frame_ids}

    def depth_path(self, i: int) -> Path:
        """The LiDAR scan of item ``i``'s key frame."""
        return self.root / formats.lidar_relpath(self.samples[i]["id"], self.lidar_echo)

    @staticmethod
    def read_points(path: Path) -> np.ndarray:
        """``[N,5]`` float32 scan (x, y, z, intensity, ring) of one ``.bin`` file."""
        return read_lidar_bin(path)

    def translated_path(self, i: int, condition: str) -> Path:
        """Where the ``condition`` translation of item ``i``'s target frame lives."""
        return self.root / "translated" / condition / self.filenames(i)[0]

    def pose_gt(self, speed_kmh: float | None, fid: int) -> np.ndarray:
        """``[4,4]`` float32 key camera -> frame ``fid`` camera: a straight drive at the clip's
        speed (the frame ``fid`` later sees the scene ``|t|`` closer)."""
        if speed_kmh is None:
            raise formats.DenseLayoutError("velocity supervision needs the CAN speed; set "
                                           "use_can_filters=true to drop samples without it")
        T = np.eye(4, dtype=np.float32)
        T[2, 3] = -speed_kmh / 3.6 * fid / self.frame_rate_hz
        return T

    def depth(self, i: int) -> np.ndarray:
        """``[1,H,W]`` float32 depth GT of item ``i``'s key frame."""
        cal = self.calibration
        return lidar.depth_map(self.read_points(self.depth_path(i)), cal.T_cam_lidar, cal.P,
                               cal.size, self.clutter_filter, self.min_range, self.min_forward,
                               **self.dror)

    def __getitem__(self, i: int) -> dict[str, Any]:
        sample = self.samples[i]
        filenames = self.filenames(i)
        images = {}
        for fid, name in filenames.items():
            images[fid] = read_image(self.root / name)
            if images[fid].shape[:2] != self.calibration.size:
                raise formats.DenseFormatError(
                    f"{self.root / name}: image is {images[fid].shape[:2]}, but "
                    f"{formats.CAMERA_CALIB} says (height, width) = {self.calibration.size}")
        offset = sample["offset"]
        item: dict[str, Any] = {
            keys.IMAGE: images,
            keys.FILENAME: filenames,
            keys.K: self.calibration.intrinsics(),
            keys.CONDITION: sample["condition"],
            keys.SAMPLE_ID: sample["id"] if offset == 0 else f"{sample['id']}@{offset:+d}",
            keys.DATAROOT: str(self.root),
        }
        if self.frame_ids != (0,):
            item[keys.POSE_GT] = {fid: self.pose_gt(sample["speed_kmh"], fid)
                                  for fid in self.frame_ids if fid != 0}
        if self.load_depth:
            item[keys.DEPTH_GT] = self.depth(i)
        return self.transform(item) if self.transform is not None else item
