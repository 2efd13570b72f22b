"""geometry.rotations against the devkit's pyquaternion: matrices, quaternions, slerp (float64)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyquaternion import Quaternion

from md4all.data.synthetic.world import CAMERA_ROTATION, LIDAR_ROTATION
from md4all.geometry.rotations import quaternion_to_rotation, rotation_to_quaternion, slerp


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """``[3,3]`` rotation by ``angle`` about ``axis`` (Rodrigues), written independently."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _rotations() -> list[np.ndarray]:
    """Random rotations, plus rotations at and near 180 degrees and near the identity."""
    rng = np.random.default_rng(7)
    out = [Quaternion(rng.normal(size=4)).normalised.rotation_matrix for _ in range(200)]
    for eps in (0.0, 1e-12, 1e-8, 1e-5, 1e-3):
        for _ in range(8):
            out.append(_axis_angle(rng.normal(size=3), math.pi - eps))
            out.append(_axis_angle(rng.normal(size=3), eps))
    out += [_axis_angle(axis, math.pi) for axis in np.eye(3)]
    return out + [CAMERA_ROTATION, LIDAR_ROTATION]


class TestRotationToQuaternion:
    def test_known_values(self) -> None:
        h = math.sqrt(0.5)
        np.testing.assert_allclose(rotation_to_quaternion(np.eye(3)), [1, 0, 0, 0], atol=1e-15)
        np.testing.assert_allclose(
            rotation_to_quaternion(_axis_angle([0, 0, 1], math.pi / 2)), [h, 0, 0, h], atol=1e-15
        )
        # x -> y -> z -> x is 120 degrees about (1, 1, 1) / sqrt(3).
        cyclic = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        np.testing.assert_allclose(rotation_to_quaternion(cyclic), [0.5] * 4, atol=1e-15)
        np.testing.assert_allclose(
            rotation_to_quaternion(np.diag([1.0, -1.0, -1.0])), [0, 1, 0, 0], atol=1e-15
        )

    def test_matches_pyquaternion(self) -> None:
        for R in _rotations():
            q = rotation_to_quaternion(R)
            ref = Quaternion(matrix=R).elements
            ref = ref if ref[0] > 0 else -ref  # same rotation; pyquaternion's sign at w ~ 0 varies
            assert q[0] >= 0
            assert abs(np.linalg.norm(q) - 1) < 1e-14
            assert abs(abs(float(np.dot(q, ref))) - 1) < 1e-12
            np.testing.assert_allclose(Quaternion(q).rotation_matrix, R, atol=1e-12)
            np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-12)

    def test_sign_convention_w_nonnegative(self) -> None:
        for R in _rotations():
            q = rotation_to_quaternion(R)
            expected = Quaternion(matrix=R).elements
            if abs(expected[0]) > 1e-6:  # away from 180 degrees the sign is unambiguous
                np.testing.assert_allclose(q, expected * np.sign(expected[0]), atol=1e-12)

    def test_bad_shape(self) -> None:
        with pytest.raises(ValueError, match=r"must be \[3,3\], got \[4, 4\]"):
            rotation_to_quaternion(np.eye(4))


class TestQuaternionToRotation:
    def test_matches_pyquaternion_unnormalised(self) -> None:
        rng = np.random.default_rng(3)
        for _ in range(50):
            q = rng.normal(size=4) * rng.uniform(0.5, 3.0)
            R = quaternion_to_rotation(q)
            np.testing.assert_allclose(R, Quaternion(q).rotation_matrix, atol=1e-12)
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)

    def test_q_and_minus_q_agree(self) -> None:
        q = np.array([0.3, -0.2, 0.9, 0.1])
        np.testing.assert_allclose(quaternion_to_rotation(q), quaternion_to_rotation(-q))

    @pytest.mark.parametrize(
        ("q", "match"),
        [
            ([0.0, 0.0, 0.0, 0.0], "non-zero norm"),
            ([1.0, 0.0, 0.0], r"4 numbers\), got shape \[3\]"),
        ],
    )
    def test_bad_input(self, q: list[float], match: str) -> None:
        with pytest.raises(ValueError, match=match):
            quaternion_to_rotation(q)


class TestSlerp:
    def test_known_value_and_endpoints(self) -> None:
        q0 = rotation_to_quaternion(np.eye(3))
        q1 = rotation_to_quaternion(_axis_angle([0, 0, 1], math.pi / 2))
        half = slerp(q0, q1, 0.5)
        np.testing.assert_allclose(
            quaternion_to_rotation(half), _axis_angle([0, 0, 1], math.pi / 4), atol=1e-15
        )
        np.testing.assert_allclose(slerp(q0, q1, 0.0), q0, atol=1e-15)
        np.testing.assert_allclose(slerp(q0, q1, 1.0), q1, atol=1e-15)

    def test_matches_pyquaternion(self) -> None:
        rng = np.random.default_rng(11)
        for _ in range(100):
            q0, q1 = (Quaternion(rng.normal(size=4)).normalised for _ in range(2))
            fraction = float(rng.uniform())
            ours = slerp(q0.elements, q1.elements, fraction)
            ref = Quaternion.slerp(q0, q1, fraction).elements
            assert abs(abs(float(np.dot(ours, ref))) - 1) < 1e-12
            np.testing.assert_allclose(
                quaternion_to_rotation(ours), Quaternion(ref).rotation_matrix, atol=1e-12
            )

    def test_shorter_arc_and_nearly_equal(self) -> None:
        q0 = rotation_to_quaternion(_axis_angle([1, 0, 0], 0.1))
        q1 = -rotation_to_quaternion(_axis_angle([1, 0, 0], 0.3))  # same rotation, far sign
        np.testing.assert_allclose(
            quaternion_to_rotation(slerp(q0, q1, 0.5)), _axis_angle([1, 0, 0], 0.2), atol=1e-14
        )
        same = slerp(q0, q0 + 1e-15, 0.3)
        np.testing.assert_allclose(same, q0, atol=1e-14)
        assert np.linalg.norm(same) == pytest.approx(1.0, abs=1e-15)
