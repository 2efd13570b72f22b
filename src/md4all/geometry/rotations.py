"""Unit quaternions ``[w, x, y, z]`` and 3-D rotation matrices, float64 NumPy (formats spec A.7).

The one home of quaternion maths: the nuScenes reader turns table quaternions into matrices,
the synthetic world and the nuScenes test fixture write matrices as quaternions, and RobotCar
interpolates VO rotations with :func:`slerp`. Conventions are pyquaternion's (the devkit's):
scalar first, Hamilton product, ``R`` rotates column vectors; a quaternion built here has
``w >= 0``.

Example:
    >>> import numpy as np
    >>> q = rotation_to_quaternion(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    >>> np.round(q, 6).tolist()  # 90 degrees about z
    [0.707107, 0.0, 0.0, 0.707107]
    >>> np.allclose(quaternion_to_rotation(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    True
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def rotation_to_quaternion(R: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    """Quaternion ``[4]`` ``[w, x, y, z]`` with ``w >= 0`` of a ``[3,3]`` rotation matrix.

    With a positive trace (``|w| > 1/2``) ``w`` comes from the trace, otherwise the largest
    diagonal entry picks the axis component to divide by, so no near-zero square root is
    divided by (near-180-degree rotations included). The result is not re-normalised: for an
    orthonormal ``R`` its norm is 1 to rounding, and the tables written from it keep their bytes.
    """
    m = np.asarray(R, dtype=np.float64)
    if m.shape != (3, 3):
        raise ValueError(f"a rotation matrix must be [3,3], got {list(m.shape)}")
    trace = float(np.trace(m))
    q = np.zeros(4)
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q[:] = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    return q * (1.0 if q[0] >= 0 else -1.0)


def quaternion_to_rotation(q: np.ndarray | Sequence[float]) -> np.ndarray:
    """``[3,3]`` rotation matrix of a quaternion ``[4]`` ``[w, x, y, z]`` (normalised first)."""
    v = np.asarray(q, dtype=np.float64)
    if v.shape != (4,):
        raise ValueError(f"a quaternion must be [w, x, y, z] (4 numbers), got shape {list(v.shape)}")
    norm = np.linalg.norm(v)
    if not norm > 0 or not math.isfinite(norm):
        raise ValueError(f"a quaternion must have a finite, non-zero norm, got {v.tolist()}")
    w, x, y, z = v / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def slerp(q0: np.ndarray, q1: np.ndarray, fraction: float) -> np.ndarray:
    """Unit quaternion ``[4]`` a ``fraction`` of the way from ``q0`` to ``q1`` (unit, ``[4]``).

    Interpolates along the shorter arc (``q1`` is flipped when ``q0 . q1 < 0``); nearly equal
    quaternions are blended linearly, then normalised.
    """
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 1 - 1e-12:
        q = (1 - fraction) * q0 + fraction * q1
    else:
        theta = math.acos(min(dot, 1.0))
        q = (math.sin((1 - fraction) * theta) * q0 + math.sin(fraction * theta) * q1) / math.sin(
            theta
        )
    return q / np.linalg.norm(q)
