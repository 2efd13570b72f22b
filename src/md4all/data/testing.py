"""A tiny but faithful nuScenes dataset on disk, for tests (all 13 tables, files, splits).

:func:`make_tiny_nuscenes` writes a dataroot the official devkit opens, with known geometry:

- every scene drives straight (or on an arc with ``yaw_rate``) at a constant known speed, with one
  ego_pose per sample_data at its own timestamp (z = 0);
- two calibrations (two "cars"): CAM_FRONT looks forward with a small yaw offset and its own K;
  LIDAR_TOP is rotated by about -90 degrees; each scene has its own calibrated_sensor records;
- CAM_FRONT frames at ``2 * (sweeps_between + 1)`` Hz: key frames in ``samples/``, sweeps in
  ``sweeps/`` (tagged with the following sample), chains starting and ending at key frames;
- one LIDAR_TOP key frame per sample, 21 ms before the camera, whose points include planted
  ones with known pixels and depths (returned for the tests), a collision pair in one pixel,
  a point nearer than 1 m, points at the image border, and clutter (some behind the camera);
  there are no LiDAR sweeps (md4all never reads them).

The geometry here is built from rotation matrices and angles; the quaternions are only written
to the tables (the devkit tests read them back with pyquaternion, not with md4all's code).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from md4all.data.io import write_image_atomic, write_json_atomic, write_lidar_bin
from md4all.data.nuscenes_index import CAMERA, LIDAR, normalize_version
from md4all.geometry.rotations import rotation_to_quaternion

KEY_PERIOD_US = 500_000  # key frames (samples) at 2 Hz
LIDAR_OFFSET_US = -21_000  # the LiDAR key frame is 21 ms before the camera key frame
BASE_TIMESTAMP_US = 1_532_402_927_000_000


@dataclass(frozen=True)
class SceneSpec:
    """One fixture scene. ``speed`` in m/s (constant), ``yaw_rate`` in rad/s."""

    name: str
    description: str
    speed: float = 5.0
    calibration: int = 0
    logfile: str | None = None
    start_us: int | None = None
    yaw_rate: float = 0.0


@dataclass(frozen=True)
class Calibration:
    """A car: camera and LiDAR mounting (ego frame: x forward, y left, z up) and K fractions."""

    cam_translation: tuple[float, float, float]
    cam_yaw: float  # yaw offset of the camera's optical axis from ego x, radians
    focal: tuple[float, float]  # fx / W, fy / W
    centre: tuple[float, float]  # cx / W, cy / H
    lidar_translation: tuple[float, float, float]
    lidar_yaw: float


CALIBRATIONS = (
    Calibration(
        (1.70, 0.016, 1.51),
        0.02,
        (0.79, 0.79),
        (0.51, 0.546),
        (0.986, 0.0, 1.84),
        -math.pi / 2 + 0.01,
    ),
    Calibration(
        (1.65, -0.02, 1.55),
        -0.035,
        (0.75, 0.76),
        (0.49, 0.52),
        (0.94, 0.01, 1.80),
        -math.pi / 2 - 0.015,
    ),
)

# Official mini scene names (mini_train: 0061 0553 0655 0757 0796 1077 1094 1100; mini_val:
# 0103 0916). Descriptions carry the condition keywords; avoid words such as "train" ("rain").
DEFAULT_SCENES = (
    SceneSpec("scene-0061", "Parked cars, day, clear", speed=5.0, calibration=0),
    SceneSpec("scene-0553", "Wait at intersection, ego static", speed=0.0, calibration=1),
    SceneSpec("scene-0655", "Parking lot, slow creep", speed=0.49, calibration=0),
    SceneSpec("scene-0757", "Arrive at busy intersection, slow", speed=0.51, calibration=1),
    SceneSpec("scene-1077", "Night, big street, bus stop", speed=6.0, calibration=0),
    SceneSpec("scene-1094", "Night, rain, peds crossing", speed=6.0, calibration=1),
    SceneSpec("scene-1100", "Rain, big truck ahead", speed=4.0, calibration=0),
    SceneSpec("scene-0103", "Many peds right, wait for turning car", speed=4.0, calibration=1),
    SceneSpec("scene-0916", "Parking lot, rain, ego static", speed=0.0, calibration=0),
)

# Camera axes (x right, y down, z forward) in the ego frame, before the yaw offset.
_CAM_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _se3(R: np.ndarray, t: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def intrinsic_of(calib: Calibration, image_size: tuple[int, int]) -> np.ndarray:
    """``[3,3]`` camera matrix of ``calib`` for an image of ``(W, H)``."""
    W, H = image_size
    return np.array(
        [
            [calib.focal[0] * W, 0.0, calib.centre[0] * W],
            [0.0, calib.focal[1] * W, calib.centre[1] * H],
            [0.0, 0.0, 1.0],
        ]
    )


def camera_to_ego(calib: Calibration) -> np.ndarray:
    """``[4,4]`` CAM_FRONT -> ego of ``calib``."""
    return _se3(_rot_z(calib.cam_yaw) @ _CAM_BASE, calib.cam_translation)


def lidar_to_ego(calib: Calibration) -> np.ndarray:
    """``[4,4]`` LIDAR_TOP -> ego of ``calib``."""
    return _se3(_rot_z(calib.lidar_yaw), calib.lidar_translation)


class _Builder:
    """Accumulates the 13 tables and writes the files of a tiny nuScenes dataroot."""

    TABLE_NAMES = (
        "category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
        "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map",
    )  # fmt: skip

    def __init__(
        self,
        root: Path,
        image_size: tuple[int, int],
        sweeps_between: int,
        with_lidar: bool,
        n_clutter: int,
        seed: int,
    ) -> None:
        self.root = root
        self.image_size = image_size
        self.n = sweeps_between + 1  # camera frames per key-frame interval
        self.cam_period = KEY_PERIOD_US // self.n
        self.with_lidar = with_lidar
        self.n_clutter = n_clutter
        self.rng = np.random.default_rng(seed)
        self.tables: dict[str, list[dict[str, Any]]] = {name: [] for name in self.TABLE_NAMES}
        self._count = 0
        self.sensors = {
            ch: self.add("sensor", token=self.token("sensor"), channel=ch, modality=mod)
            for ch, mod in ((CAMERA, "camera"), (LIDAR, "lidar"))
        }
        self.category = self.add("category", token=self.token("cat"), name="vehicle.car",
                                 description="Vehicle for personal use.")  # fmt: skip
        self.attribute = self.add("attribute", token=self.token("attr"), name="vehicle.parked",
                                  description="Vehicle is stationary.")  # fmt: skip
        for level, text in enumerate(("v0-40", "v40-60", "v60-80", "v80-100"), start=1):
            self.add("visibility", token=str(level), level=text, description=f"visibility {text}")
        self.scenes: dict[str, Any] = {}
        self.samples: dict[str, Any] = {}

    def token(self, kind: str) -> str:
        """A unique 32-character token such as ``sample000...0042``."""
        self._count += 1
        return f"{kind}{self._count:0{32 - len(kind)}d}"

    def add(self, table: str, **record: Any) -> dict[str, Any]:
        self.tables[table].append(record)
        return record

    def scene(self, spec: SceneSpec, index: int, samples_per_scene: int) -> None:
        """Write one scene: log, calibrations, camera chain, LiDAR key frames, samples."""
        calib = CALIBRATIONS[spec.calibration]
        logfile = spec.logfile or f"n015-2018-07-24-{11 + index // 60:02d}-{index % 60:02d}-45+0800"
        start = spec.start_us if spec.start_us is not None else BASE_TIMESTAMP_US + index * 10**8
        log = self.add("log", token=self.token("log"), logfile=logfile,
                       vehicle=f"n{15 + spec.calibration:03d}", date_captured=logfile[5:15],
                       location="singapore-onenorth")  # fmt: skip
        K = intrinsic_of(calib, self.image_size)
        cs_cam = self.add("calibrated_sensor", token=self.token("cs"),
                          sensor_token=self.sensors[CAMERA]["token"],
                          translation=list(calib.cam_translation),
                          rotation=rotation_to_quaternion(camera_to_ego(calib)[:3, :3]).tolist(),
                          camera_intrinsic=K.tolist())  # fmt: skip
        cs_lidar = self.add("calibrated_sensor", token=self.token("cs"),
                            sensor_token=self.sensors[LIDAR]["token"],
                            translation=list(calib.lidar_translation),
                            rotation=rotation_to_quaternion(lidar_to_ego(calib)[:3, :3]).tolist(),
                            camera_intrinsic=[])  # fmt: skip
        samples = [self.token("sample") for _ in range(samples_per_scene)]

        def ego_pose(ts: int) -> tuple[str, np.ndarray]:
            E = _ego_pose_at(spec, index, (ts - start) * 1e-6)
            token = self.token("ego")
            self.add("ego_pose", token=token, timestamp=ts, translation=E[:3, 3].tolist(),
                     rotation=rotation_to_quaternion(E[:3, :3]).tolist())  # fmt: skip
            return token, E

        # CAM_FRONT: key frames every n-th frame; a sweep belongs to the sample after it.
        W, H = self.image_size
        cams, cam_egos = [], []
        for j in range((samples_per_scene - 1) * self.n + 1):
            ts = start + j * self.cam_period
            key = j % self.n == 0
            filename = f"{'samples' if key else 'sweeps'}/{CAMERA}/{logfile}__{CAMERA}__{ts}.jpg"
            ego_token, E = ego_pose(ts)
            cams.append(self.add("sample_data", token=self.token("sd"),
                                 sample_token=samples[-(-j // self.n)], ego_pose_token=ego_token,
                                 calibrated_sensor_token=cs_cam["token"], timestamp=ts,
                                 fileformat="jpg", is_key_frame=key, height=H, width=W,
                                 filename=filename, prev="", next=""))  # fmt: skip
            cam_egos.append(E)
            image = self.rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
            write_image_atomic(self.root / filename, image, jpeg_quality=80)
        _link(cams)

        # LIDAR_TOP key frames, each with planted points seen by the key camera.
        lidars, expectations = [], []
        for k in range(samples_per_scene if self.with_lidar else 0):
            ts = start + k * self.n * self.cam_period + LIDAR_OFFSET_US
            filename = f"samples/{LIDAR}/{logfile}__{LIDAR}__{ts}.pcd.bin"
            ego_token, E_lidar = ego_pose(ts)
            lidar_from_cam = (np.linalg.inv(lidar_to_ego(calib)) @ np.linalg.inv(E_lidar)
                              @ cam_egos[k * self.n] @ camera_to_ego(calib))  # fmt: skip
            pts_cam, expect = _planted_points(K, self.image_size, self.rng, self.n_clutter)
            pts = pts_cam @ lidar_from_cam[:3, :3].T + lidar_from_cam[:3, 3]
            intensity = self.rng.uniform(0, 100, len(pts))
            ring = self.rng.integers(0, 32, len(pts))
            write_lidar_bin(self.root / filename, np.column_stack([pts, intensity, ring]))
            lidars.append(self.add("sample_data", token=self.token("sd"), sample_token=samples[k],
                                   ego_pose_token=ego_token,
                                   calibrated_sensor_token=cs_lidar["token"], timestamp=ts,
                                   fileformat="pcd", is_key_frame=True, height=0, width=0,
                                   filename=filename, prev="", next=""))  # fmt: skip
            expectations.append(expect)
        _link(lidars)

        scene_token = self.token("scene")
        instance = self.token("inst")
        anns = [self.token("ann") for _ in samples]
        for k, tok in enumerate(samples):
            timestamp = start + k * self.n * self.cam_period + LIDAR_OFFSET_US * self.with_lidar
            self.add("sample", token=tok, timestamp=timestamp, scene_token=scene_token,
                     prev=samples[k - 1] if k else "",
                     next=samples[k + 1] if k + 1 < len(samples) else "")  # fmt: skip
            self.add("sample_annotation", token=anns[k], sample_token=tok, instance_token=instance,
                     visibility_token="4", attribute_tokens=[self.attribute["token"]],
                     translation=[410.0 + 150.0 * index, 1105.0 + 80.0 * index, 0.8],
                     size=[1.9, 4.5, 1.6], rotation=[1.0, 0.0, 0.0, 0.0],
                     prev=anns[k - 1] if k else "", next=anns[k + 1] if k + 1 < len(anns) else "",
                     num_lidar_pts=0, num_radar_pts=0)  # fmt: skip
            c = k * self.n
            self.samples[tok] = {
                "scene": spec.name,
                "index": k,
                "cam_token": cams[c]["token"],
                "lidar_token": lidars[k]["token"] if self.with_lidar else "",
                "filename": cams[c]["filename"],
                "prev_filename": cams[c - 1]["filename"] if k else "",
                "next_filename": cams[c + 1]["filename"] if c + 1 < len(cams) else "",
                **(expectations[k] if self.with_lidar else {}),
            }
        self.add("instance", token=instance, category_token=self.category["token"],
                 nbr_annotations=len(anns), first_annotation_token=anns[0],
                 last_annotation_token=anns[-1])  # fmt: skip
        self.add("scene", token=scene_token, log_token=log["token"], nbr_samples=len(samples),
                 first_sample_token=samples[0], last_sample_token=samples[-1], name=spec.name,
                 description=spec.description)  # fmt: skip
        self.scenes[spec.name] = {"token": scene_token, "speed": spec.speed,
                                  "calibration": spec.calibration, "samples": samples}  # fmt: skip

    def finish(self, table_dir: Path, splits: Mapping[str, Sequence[str]] | None) -> None:
        """Write the map mask, the 13 tables and the optional ``splits.json``."""
        map_token = self.token("map")
        map_file = f"maps/{map_token}.png"
        write_image_atomic(self.root / map_file, np.zeros((20, 20, 3), dtype=np.uint8))
        self.add("map", token=map_token, log_tokens=[r["token"] for r in self.tables["log"]],
                 category="semantic_prior", filename=map_file)  # fmt: skip
        for name, table in self.tables.items():
            write_json_atomic(table_dir / f"{name}.json", table, indent=0)
        if splits is not None:
            write_json_atomic(table_dir / "splits.json", {k: list(v) for k, v in splits.items()})


def _ego_pose_at(spec: SceneSpec, index: int, t: float) -> np.ndarray:
    """``[4,4]`` ego -> global of scene ``index`` at ``t`` seconds after its first key frame."""
    yaw0 = 0.4 + 0.7 * index
    start = np.array([400.0 + 150.0 * index, 1100.0 + 80.0 * index, 0.0])
    if spec.yaw_rate == 0.0:
        offset = spec.speed * t * np.array([math.cos(yaw0), math.sin(yaw0), 0.0])
    else:
        r, yaw = spec.speed / spec.yaw_rate, yaw0 + spec.yaw_rate * t
        offset = r * np.array([math.sin(yaw) - math.sin(yaw0), math.cos(yaw0) - math.cos(yaw), 0.0])
    return _se3(_rot_z(yaw0 + spec.yaw_rate * t), start + offset)


def _planted_points(
    K: np.ndarray, image_size: tuple[int, int], rng: np.random.Generator, n_clutter: int
) -> tuple[np.ndarray, dict[str, Any]]:
    """Points ``[N,3]`` in the camera frame and what their projection must give.

    Planted points sit at pixel centres (u + 0.5) with unique pixels; clutter avoids their
    neighbourhoods, so each planted pixel's depth is known exactly.
    """
    W, H = image_size
    Kinv = np.linalg.inv(K)

    def at(u: float, v: float, depth: float) -> np.ndarray:
        return depth * (Kinv @ np.array([u, v, 1.0]))

    planted = [
        (int(0.15 * W) + k * int(0.13 * W), int(0.3 * H) + (k % 3) * int(0.2 * H), 4.0 + 3.5 * k)
        for k in range(6)
    ]
    planted.append((W - 2, H // 2, 12.0))  # 1 < u = W - 1.5 < W - 1: kept, at the border
    collision = (int(0.5 * W), int(0.85 * H), 8.0, 15.0)  # near first, far written last
    near = (int(0.3 * W), int(0.8 * H), 0.9)  # depth <= 1 m: dropped
    dropped_border = [(0.5, H / 2, 10.0), (W / 3, H - 0.7, 10.0)]  # u < 1 / v > H - 1: dropped
    pts = [at(u + 0.5, v + 0.5, d) for u, v, d in planted]
    pts += [
        at(collision[0] + 0.3, collision[1] + 0.5, collision[2]),
        at(collision[0] + 0.7, collision[1] + 0.5, collision[3]),
    ]
    pts.append(at(near[0] + 0.5, near[1] + 0.5, near[2]))
    pts += [at(u, v, d) for u, v, d in dropped_border]
    reserved = [(u, v) for u, v, _ in planted] + [collision[:2], near[:2]]
    clutter = []
    while len(clutter) < n_clutter:
        # Whole pixel + fraction in [0.05, 0.95] and depth away from 0 and 1 m: no point sits on
        # a pixel or mask boundary, so float32 (devkit) and float64 projections agree exactly.
        u = rng.integers(int(-0.2 * W), int(1.2 * W)) + rng.uniform(0.05, 0.95)
        v = rng.integers(int(-0.2 * H), int(1.2 * H)) + rng.uniform(0.05, 0.95)
        d = rng.uniform(-5.0, 60.0)  # d < 0: behind the camera
        far_from_planted = all(
            abs(math.floor(u) - ru) > 1 or abs(math.floor(v) - rv) > 1 for ru, rv in reserved
        )
        if far_from_planted and abs(d) > 0.05 and abs(d - 1.0) > 0.01:
            clutter.append(at(u, v, d))
    expect = {
        "points": [(u, v, d) for u, v, d in planted],
        "collision": collision,
        "near_pixel": near[:2],
        "border_dropped": [(int(u), int(v)) for u, v, _ in dropped_border],
    }
    return np.array(pts + clutter), expect


def make_tiny_nuscenes(
    root: str | Path,
    *,
    version: str = "mini",
    scenes: Sequence[SceneSpec | tuple] = DEFAULT_SCENES,
    samples_per_scene: int = 4,
    sweeps_between: int = 2,
    image_size: tuple[int, int] = (160, 90),
    with_lidar: bool = True,
    splits: Mapping[str, Sequence[str]] | None = None,
    n_clutter: int = 200,
    seed: int = 0,
) -> dict[str, Any]:
    """Write a tiny nuScenes dataroot at ``root`` (tables under ``root/v1.0-<version>/``).

    Args:
        scenes: :class:`SceneSpec` or tuples ``(name, description[, speed[, calibration]])``.
        splits: if given, written as ``splits.json`` (split name -> scene names).

    Returns:
        ``{"dataroot", "version", "image_size", "camera_period_us", "calibrations": [{"intrinsic",
        "cam_yaw"}], "scenes": {name: {"token", "speed", "calibration", "samples": [tokens]}},
        "samples": {token: {"scene", "index", "cam_token", "lidar_token", "filename",
        "prev_filename", "next_filename", "points": [(u, v, depth)], "collision": (u, v, near,
        far), "near_pixel": (u, v), "border_dropped": [(u, v)]}}}``; "" where no neighbour.
    """
    root = Path(root)
    short = normalize_version(version)
    builder = _Builder(root, image_size, sweeps_between, with_lidar, n_clutter, seed)
    for index, spec in enumerate(scenes):
        spec = spec if isinstance(spec, SceneSpec) else SceneSpec(*spec)
        builder.scene(spec, index, samples_per_scene)
    builder.finish(root / f"v1.0-{short}", splits)
    return {
        "dataroot": root,
        "version": f"v1.0-{short}",
        "image_size": image_size,
        "camera_period_us": builder.cam_period,
        "calibrations": [
            {"intrinsic": intrinsic_of(c, image_size).tolist(), "cam_yaw": c.cam_yaw}
            for c in CALIBRATIONS
        ],
        "scenes": builder.scenes,
        "samples": builder.samples,
    }


def _link(chain: list[dict[str, Any]]) -> None:
    """Fill prev/next of consecutive records."""
    for a, b in zip(chain, chain[1:], strict=False):
        a["next"], b["prev"] = b["token"], a["token"]
