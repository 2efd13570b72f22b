"""pose_vec_to_matrix / invert_pose: hand-written rotations, Rodrigues, rigidity, inversion."""

from __future__ import annotations

import math

import pytest
import torch

from md4all.geometry.pose import invert_pose, pose_vec_to_matrix

f64 = torch.float64


def rot_x(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=f64)


def rot_y(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=f64)


def rot_z(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=f64)


def _random_poses(n: int, mode: str) -> torch.Tensor:
    gen = torch.Generator().manual_seed(3)
    rot = torch.randn(n, 3, generator=gen, dtype=f64)
    trans = torch.randn(n, 3, generator=gen, dtype=f64)
    return pose_vec_to_matrix(rot, trans, mode)


class TestEuler:
    @pytest.mark.parametrize(("axis", "hand"), [(0, rot_x), (1, rot_y), (2, rot_z)])
    def test_single_axis(self, axis, hand):
        angles = torch.zeros(1, 3, dtype=f64)
        angles[0, axis] = 0.3
        pose = pose_vec_to_matrix(angles, torch.zeros(1, 3, dtype=f64), "euler")
        torch.testing.assert_close(pose[0, :3, :3], hand(0.3))

    def test_order_is_rx_ry_rz(self):
        x, y, z = 0.2, -0.5, 0.9
        angles = torch.tensor([[x, y, z]], dtype=f64)
        pose = pose_vec_to_matrix(angles, torch.zeros(1, 3, dtype=f64))
        torch.testing.assert_close(pose[0, :3, :3], rot_x(x) @ rot_y(y) @ rot_z(z))

    def test_translation_after_rotation(self):
        angles = torch.tensor([[0.0, 0.0, math.pi / 2]], dtype=f64)
        trans = torch.tensor([[1.0, 2.0, 3.0]], dtype=f64)
        pose = pose_vec_to_matrix(angles, trans)
        point = torch.tensor([1.0, 0.0, 0.0, 1.0], dtype=f64)
        torch.testing.assert_close(pose[0] @ point, torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=f64))


class TestAxisAngle:
    def test_quarter_turn_about_z(self):
        vec = torch.tensor([[0.0, 0.0, math.pi / 2]], dtype=f64)
        pose = pose_vec_to_matrix(vec, torch.zeros(1, 3, dtype=f64), "axisangle")
        expected = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=f64)
        torch.testing.assert_close(pose[0, :3, :3], expected)

    def test_equals_matrix_exponential(self):
        gen = torch.Generator().manual_seed(0)
        vec = torch.randn(5, 3, generator=gen, dtype=f64)
        vec[0] = 1e-9  # near zero
        x, y, z = vec.unbind(1)
        zero = torch.zeros_like(x)
        skew = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], 1).view(5, 3, 3)
        pose = pose_vec_to_matrix(vec, torch.zeros_like(vec), "axisangle")
        torch.testing.assert_close(pose[:, :3, :3], torch.linalg.matrix_exp(skew))

    def test_zero_is_identity_with_finite_gradient(self):
        vec = torch.zeros(2, 3, dtype=f64, requires_grad=True)
        pose = pose_vec_to_matrix(vec, torch.zeros(2, 3, dtype=f64), "axisangle")
        torch.testing.assert_close(pose, torch.eye(4, dtype=f64).expand(2, 4, 4))
        pose[:, 1, 0].sum().backward()  # d R[1,0] / d v_z = 1 at zero
        torch.testing.assert_close(vec.grad, torch.tensor([[0.0, 0, 1]] * 2, dtype=f64))

    def test_gradcheck(self):
        vec = torch.tensor([[0.3, -0.2, 0.5], [1e-4, 0.0, 0.0]], dtype=f64, requires_grad=True)
        trans = torch.rand(2, 3, dtype=f64)
        assert torch.autograd.gradcheck(lambda v: pose_vec_to_matrix(v, trans, "axisangle"), vec)


class TestRigidity:
    @pytest.mark.parametrize("mode", ["euler", "axisangle"])
    def test_orthonormal_and_last_row(self, mode):
        pose = _random_poses(8, mode)
        rot = pose[:, :3, :3]
        torch.testing.assert_close(
            rot @ rot.transpose(1, 2), torch.eye(3, dtype=f64).expand(8, 3, 3)
        )
        torch.testing.assert_close(torch.linalg.det(rot), torch.ones(8, dtype=f64))
        torch.testing.assert_close(pose[:, 3], torch.tensor([[0.0, 0, 0, 1]] * 8, dtype=f64))

    @pytest.mark.parametrize("mode", ["euler", "axisangle"])
    def test_invert_pose(self, mode):
        pose = _random_poses(8, mode)
        eye = torch.eye(4, dtype=f64).expand(8, 4, 4)
        torch.testing.assert_close(invert_pose(pose) @ pose, eye)
        torch.testing.assert_close(invert_pose(pose), torch.linalg.inv(pose))

    def test_translation_column(self):
        trans = torch.tensor([[0.5, -1.0, 2.0]])
        pose = pose_vec_to_matrix(torch.rand(1, 3), trans)
        torch.testing.assert_close(pose[:, :3, 3], trans)


class TestErrors:
    def test_unknown_mode(self):
        with pytest.raises(ValueError, match="rotation_mode.*'quat'"):
            pose_vec_to_matrix(torch.zeros(1, 3), torch.zeros(1, 3), "quat")

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match=r"\[2, 4\]"):
            pose_vec_to_matrix(torch.zeros(2, 4), torch.zeros(2, 4))
        with pytest.raises(ValueError, match=r"\[2, 3, 3\]"):
            invert_pose(torch.zeros(2, 3, 3))
