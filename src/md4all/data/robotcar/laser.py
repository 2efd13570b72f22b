"""LMS-front accumulation into the camera frame at a timestamp (formats spec A.10, A.15).

``accumulate`` gathers every ``lms_front`` scan within ``t +- span`` and maps its points
``(x, y, 0)`` into the vehicle frame at ``t`` with ``T_t^-1 @ T_scan @ G_vehicle_laser``, then into
the camera with ``G_camera_vehicle`` (``extrinsics/stereo.txt``, the identity for VO).

- ``sdk=False`` (default): scan k is placed with the (interpolated) pose at its own timestamp;
  scans outside the VO range are left out.
- ``sdk=True``: the SDK's ``build_pointcloud``: zero-order-hold poses, the request list mutated
  by the origin so that file i-1 is placed with the pose of scan i, ``<origin>.bin`` loaded first
  (if it exists) and the last scan of the window dropped.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from md4all.data.robotcar.formats import ScanReadError, read_lms_scan
from md4all.data.robotcar.poses import PoseTrack

TIME_SPAN_US = 4_000_000


def scans_in_window(lidar_timestamps: np.ndarray, start: int, end: int) -> np.ndarray:
    """The scan timestamps with ``start <= t <= end`` (inclusive, as the SDK)."""
    ts = np.asarray(lidar_timestamps, dtype=np.int64)
    return ts[(ts >= start) & (ts <= end)]


def _scan_points(path: Path) -> np.ndarray | None:
    """``[4,N]`` homogeneous sensor-frame points ``(x, y, 0, 1)``; None if the file is absent."""
    if not path.is_file():
        return None  # its tar chunk was not downloaded: the SDK skips it silently
    scan = read_lms_scan(path)
    return np.vstack([scan[:2], np.zeros((1, scan.shape[1])), np.ones((1, scan.shape[1]))])


def accumulate(
    laser_dir: str | Path,
    lidar_timestamps: np.ndarray,
    track: PoseTrack,
    G_vehicle_laser: np.ndarray,
    G_camera_vehicle: np.ndarray,
    t: int,
    span: int = TIME_SPAN_US,
    on_bad_scan: Callable[[ScanReadError], None] | None = None,
) -> np.ndarray:
    """All scans of ``[t - span, t + span]`` in the camera x-forward frame at ``t``.

    Args:
        laser_dir: the ``lms_front`` folder of ``<t>.bin`` scans.
        lidar_timestamps: ``[S]`` scan timestamps (``lms_front.timestamps``).
        track: VO poses; its ``sdk`` flag selects the SDK's behaviour (module docstring).
        G_vehicle_laser: ``[4,4]`` laser -> vehicle (``extrinsics/lms_front.txt``).
        G_camera_vehicle: ``[4,4]`` vehicle -> camera (``extrinsics/stereo.txt``).
        on_bad_scan: called with the error of a corrupt scan, which is then skipped; ``None``
            re-raises it.

    Returns:
        ``[3,N]`` float64 points (x forward, y right, z down) in metres.

    Raises:
        ValueError: no scan lies in the window, or none of their files exists.
    """
    laser_dir = Path(laser_dir)
    window = scans_in_window(lidar_timestamps, t - span, t + span)
    if window.size == 0:
        raise ValueError(f"no {laser_dir.name} scan within {t} +- {span} us in {laser_dir}")
    if track.sdk:
        files = [int(t), *(int(s) for s in window[:-1])]
        pose_times = [int(s) for s in window]
    else:
        files = [int(s) for s in window if track.covers(int(s))]
        pose_times = files
    origin_inv = np.linalg.inv(track.at(int(t)))
    clouds = []
    for name, pose_time in zip(files, pose_times, strict=True):
        try:
            points = _scan_points(laser_dir / f"{name}.bin")
        except ScanReadError as err:
            if on_bad_scan is None:
                raise
            on_bad_scan(err)
            continue
        if points is None:
            continue
        clouds.append(origin_inv @ track.at(pose_time) @ G_vehicle_laser @ points)
    if not clouds:
        raise ValueError(
            f"none of the {window.size} {laser_dir.name} scans within {t} +- {span} us has a "
            f"readable file in {laser_dir}"
        )
    return (np.asarray(G_camera_vehicle) @ np.hstack(clouds))[:3]


def pointcloud_bytes(points: np.ndarray) -> bytes:
    """The authors' ``.pcd.bin`` content of ``[3,N]`` points: float32, C order, planar (A.15)."""
    return np.ascontiguousarray(np.asarray(points)[:3], dtype=np.float32).tobytes()


def read_pointcloud(path: str | Path) -> np.ndarray:
    """Read a ``.pcd.bin`` written by ``prepare`` (or the authors): ``[3,N]`` float32."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(
            f"missing depth ground truth {path}: run `python -m md4all.data robotcar prepare`"
        ) from None
    if len(data) % 12:
        raise ValueError(f"{path}: size {len(data)} bytes is not a multiple of 12 "
                         "(3 float32 per point, planar)")
    return np.frombuffer(data, dtype=np.float32).reshape(3, -1).copy()
