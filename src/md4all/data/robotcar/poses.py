"""SE(3) maths, VO chaining and pose interpolation for RobotCar (formats spec A.7, A.9).

:class:`PoseTrack` holds absolute poses built by chaining ``vo.csv`` rows the SDK's way
(pose(row k) = pose(row k-1) @ SE3(row k), the identity before the first row). It answers pose
queries in two modes:

- ``sdk=False`` (default, correct): linear interpolation of the position and SLERP of the
  rotation between the two bracketing VO timestamps; a query outside the VO range is an error.
- ``sdk=True``: the SDK's integer-division "interpolation" (A.9.1 step 5), i.e. a zero-order
  hold: the pose of the latest VO timestamp <= t, the last pose after the end, the identity
  (anchored at timestamp 0) before the first row.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from md4all.data.robotcar.formats import VisualOdometry
from md4all.geometry.rotations import quaternion_to_rotation, rotation_to_quaternion, slerp


def euler_to_so3(rpy: Sequence[float]) -> np.ndarray:
    """``[3,3]`` R = Rz(yaw) @ Ry(pitch) @ Rx(roll) from ``(roll, pitch, yaw)`` radians."""
    if len(rpy) != 3:
        raise ValueError(f"expected 3 Euler angles (roll, pitch, yaw), got {len(rpy)}")
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def build_se3(components: Sequence[float]) -> np.ndarray:
    """``[4,4]`` float64 transform from ``x y z roll pitch yaw``."""
    if len(components) != 6:
        raise ValueError(f"expected 6 components (x y z roll pitch yaw), got {len(components)}")
    T = np.eye(4)
    T[:3, :3] = euler_to_so3(components[3:])
    T[:3, 3] = components[:3]
    return T


class PoseTrack:
    """Absolute VO poses ``[N,4,4]`` at ascending timestamps ``[N]`` (µs), vehicle frame.

    Args:
        vo: the parsed ``vo.csv``.
        sdk: reproduce the SDK's zero-order hold instead of interpolating (module docstring).
    """

    def __init__(self, vo: VisualOdometry, sdk: bool = False) -> None:
        poses = [np.eye(4)]
        for row in vo.components:
            poses.append(poses[-1] @ build_se3(row))
        # The identity is the frame before row 0: the SDK anchors it at timestamp 0; the row's
        # destination timestamp is its true time.
        anchor = 0 if sdk else int(vo.destination[0])
        if anchor >= vo.source[0]:
            poses, stamps = poses[1:], vo.source
        else:
            stamps = np.concatenate([[anchor], vo.source])
        self.timestamps = np.asarray(stamps, dtype=np.int64)
        self.poses = np.stack(poses)
        self.sdk = sdk
        self.path = vo.path

    def covers(self, t: int) -> bool:
        """Whether ``t`` can be answered (always in SDK mode; inside the VO range otherwise)."""
        return self.sdk or bool(self.timestamps[0] <= t <= self.timestamps[-1])

    def at(self, t: int) -> np.ndarray:
        """``[4,4]`` absolute pose at timestamp ``t`` (µs)."""
        ts = self.timestamps
        if self.sdk:
            return self.poses[max(int(np.searchsorted(ts, t, side="right")) - 1, 0)]
        if not self.covers(t):
            raise ValueError(
                f"timestamp {t} lies outside the VO range [{ts[0]}, {ts[-1]}] of {self.path}"
            )
        upper = min(int(np.searchsorted(ts, t, side="right")), len(ts) - 1)
        lower = upper - 1 if ts[upper] > t else upper
        if lower == upper:
            return self.poses[lower]
        fraction = (t - ts[lower]) / (ts[upper] - ts[lower])
        T0, T1 = self.poses[lower], self.poses[upper]
        out = np.eye(4)
        q = slerp(rotation_to_quaternion(T0[:3, :3]), rotation_to_quaternion(T1[:3, :3]),
                  fraction)
        out[:3, :3] = quaternion_to_rotation(q)
        out[:3, 3] = (1 - fraction) * T0[:3, 3] + fraction * T1[:3, 3]
        return out

    def relative(self, t: int, origin: int) -> np.ndarray:
        """``[4,4]`` pose at ``t`` in the vehicle frame at ``origin``: T_origin^-1 @ T_t.

        This is what SDK ``interpolate_vo_poses(vo, [t], origin)`` returns; it maps points of
        the vehicle frame at ``t`` into the vehicle frame at ``origin``.
        """
        return np.linalg.solve(self.at(origin), self.at(t))
