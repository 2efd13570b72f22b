"""Tests for md4all.geometry.warping: disp_to_depth and warp_image."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from kornia.geometry.depth import warp_frame_depth

from md4all.geometry.warping import (
    disp_to_depth,
    sampling_grid,
    sampling_grid_reference,
    warp_image,
)


def intrinsics(fx: float, fy: float, cx: float, cy: float, batch: int = 1) -> torch.Tensor:
    K = torch.eye(4, dtype=torch.float64)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = fx, fy, cx, cy
    return K.expand(batch, 4, 4).clone()


def pose(rx: float, ry: float, rz: float, t: tuple[float, float, float]) -> torch.Tensor:
    """4x4 pose R = Rx Ry Rz, translation t (float64)."""
    cx, sx, cy, sy, cz, sz = (
        math.cos(rx),
        math.sin(rx),
        math.cos(ry),
        math.sin(ry),
        math.cos(rz),
        math.sin(rz),
    )
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = rot_x @ rot_y @ rot_z
    T[:3, 3] = t
    return torch.from_numpy(T)


def reference_warp(
    image: np.ndarray, depth: np.ndarray, T: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """Per-pixel float64 loop: back-project, move, project, bilinear sample with zero padding."""
    channels, height, width = image.shape
    inv_K = np.linalg.inv(K[:3, :3])
    out = np.zeros_like(image)
    for v in range(height):
        for u in range(width):
            point = depth[v, u] * inv_K @ np.array([u, v, 1.0])
            moved = T[:3, :3] @ point + T[:3, 3]
            p = K[:3, :3] @ moved
            x, y = p[0] / p[2], p[1] / p[2]
            x0, y0 = math.floor(x), math.floor(y)
            for xi, yi in ((x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)):
                if 0 <= xi < width and 0 <= yi < height:
                    weight = (1 - abs(x - xi)) * (1 - abs(y - yi))
                    out[:, v, u] += weight * image[:, yi, xi]
    return out


class TestDispToDepth:
    def test_known_values(self) -> None:
        disp = torch.tensor([0.0, 1.0, 0.5], dtype=torch.float64)
        scaled, depth = disp_to_depth(disp, 0.1, 80.0)
        mid = 1 / 80 + (10 - 1 / 80) / 2
        torch.testing.assert_close(scaled, torch.tensor([1 / 80, 10.0, mid], dtype=torch.float64))
        torch.testing.assert_close(depth, torch.tensor([80.0, 0.1, 1 / mid], dtype=torch.float64))

    def test_bad_range(self) -> None:
        with pytest.raises(ValueError, match="min_depth < max_depth"):
            disp_to_depth(torch.zeros(1), 10.0, 1.0)


class TestWarpImage:
    def test_parity_with_loop(self) -> None:
        torch.manual_seed(0)
        K = intrinsics(6.0, 5.0, 3.4, 2.6, batch=2)
        image = torch.rand(2, 3, 6, 8, dtype=torch.float64)
        depth = torch.rand(2, 1, 6, 8, dtype=torch.float64) * 4 + 2
        T = torch.stack(
            [pose(0.02, -0.05, 0.01, (0.3, -0.1, 0.2)), pose(-0.03, 0.04, 0.02, (-0.4, 0.05, -0.3))]
        )
        warped = warp_image(image, depth, T, K, torch.linalg.inv(K))
        assert warped.shape == (2, 3, 6, 8)
        for b in range(2):
            expected = reference_warp(
                image[b].numpy(), depth[b, 0].numpy(), T[b].numpy(), K[b].numpy()
            )
            np.testing.assert_allclose(warped[b].numpy(), expected, atol=1e-6)
        assert (warped == 0).any()  # some pixels leave the reference image: zero padding

    def test_matches_kornia_warp_frame_depth(self) -> None:
        torch.manual_seed(1)
        K = intrinsics(6.0, 5.0, 3.4, 2.6)
        image = torch.rand(1, 3, 6, 8, dtype=torch.float64)
        depth = torch.rand(1, 1, 6, 8, dtype=torch.float64) * 4 + 2
        T = pose(0.02, -0.05, 0.01, (0.3, -0.1, 0.2))[None]
        ours = warp_image(image, depth, T, K, torch.linalg.inv(K))
        theirs = warp_frame_depth(image, depth, T, K[:, :3, :3])
        torch.testing.assert_close(ours, theirs, atol=1e-6, rtol=0)

    def test_identity_pose_reproduces_image(self) -> None:
        torch.manual_seed(2)
        K = intrinsics(5.0, 5.0, 3.5, 2.5)
        image = torch.rand(1, 3, 6, 8, dtype=torch.float64)
        depth = torch.full((1, 1, 6, 8), 3.0, dtype=torch.float64)
        warped = warp_image(
            image, depth, torch.eye(4, dtype=torch.float64)[None], K, torch.linalg.inv(K)
        )
        # exact up to the 1e-7 depth guard of project (relative 3e-8 of each coordinate)
        torch.testing.assert_close(warped, image, atol=1e-6, rtol=0)

    def test_translation_along_x_shifts_by_fx_tx_over_depth(self) -> None:
        torch.manual_seed(3)
        fx, depth_value, shift = 8.0, 4.0, 2
        K = intrinsics(fx, 8.0, 3.5, 2.5)
        T = torch.eye(4, dtype=torch.float64)[None].clone()
        T[0, 0, 3] = shift * depth_value / fx  # u' = u + fx * tx / depth = u + 2
        image = torch.rand(1, 3, 6, 8, dtype=torch.float64)
        depth = torch.full((1, 1, 6, 8), depth_value, dtype=torch.float64)
        warped = warp_image(image, depth, T, K, torch.linalg.inv(K))
        torch.testing.assert_close(warped[..., :-shift], image[..., shift:], atol=1e-6, rtol=0)
        assert warped[..., -1].abs().max() == 0  # u' = W + 1 is outside: zero padding

    def test_gradients_reach_depth_and_pose(self) -> None:
        torch.manual_seed(4)
        K = intrinsics(6.0, 5.0, 3.4, 2.6)
        image = torch.rand(1, 3, 6, 8, dtype=torch.float64)
        depth = (torch.rand(1, 1, 6, 8, dtype=torch.float64) * 4 + 2).requires_grad_()
        T = pose(0.02, -0.05, 0.01, (0.3, -0.1, 0.2))[None].requires_grad_()
        warp_image(image, depth, T, K, torch.linalg.inv(K)).sum().backward()
        assert depth.grad is not None and depth.grad.abs().sum() > 0
        assert T.grad is not None and T.grad[0, :3, 3].abs().sum() > 0

    def test_size_mismatch(self) -> None:
        K = intrinsics(1.0, 1.0, 0.0, 0.0)
        with pytest.raises(ValueError, match="must share H and W"):
            warp_image(torch.ones(1, 3, 4, 4), torch.ones(1, 1, 4, 5), K, K, K)


class TestFastEqualsReference:
    """``kernels="fast"`` (camera.py's matrix products + grid_sample) equals the kornia
    composition (``kernels="reference"``) in float64: grids, warped images and gradients."""

    @staticmethod
    def case() -> tuple[torch.Tensor, ...]:
        gen = torch.Generator().manual_seed(5)
        K = intrinsics(6.0, 5.0, 3.4, 2.6, batch=2)
        image = torch.rand(2, 3, 6, 8, dtype=torch.float64, generator=gen)
        depth = torch.rand(2, 1, 6, 8, dtype=torch.float64, generator=gen) * 4 + 2
        T = torch.stack(
            [pose(0.02, -0.05, 0.01, (0.3, -0.1, 0.2)), pose(-0.03, 0.04, 0.02, (-0.4, 0.05, -0.3))]
        )
        return image, depth, T, K

    def test_grids_agree(self) -> None:
        _, depth, T, K = self.case()
        fast = sampling_grid(depth, T, K, torch.linalg.inv(K))
        reference = sampling_grid_reference(depth, T, K)
        assert reference.shape == (2, 6, 8, 2)
        torch.testing.assert_close(fast, reference, rtol=1e-12, atol=1e-12)

    def test_the_projection_carries_monodepth2s_eps(self) -> None:
        # A point 1e-7 m in front of the camera is projected at (z u, z v) / (z + 1e-7):
        # half way to the principal point, not at the exact (u, v) an eps-free divide gives.
        K = intrinsics(4.0, 4.0, 1.0, 1.0)
        depth = torch.full((1, 1, 3, 3), 1e-7, dtype=torch.float64)
        identity = torch.eye(4, dtype=torch.float64)[None]
        # back to pixels: (g + 1) (W - 1) / 2 = g + 1 on a 3x3 image
        pixels = sampling_grid_reference(depth, identity, K) + 1
        u = torch.tensor([0.0, 1.0, 2.0], dtype=torch.float64)
        torch.testing.assert_close(pixels[0, 0, :, 0], u / 2, rtol=1e-9, atol=1e-12)
        fast = sampling_grid(depth, identity, K, torch.linalg.inv(K)) + 1
        torch.testing.assert_close(pixels, fast, rtol=1e-9, atol=1e-12)

    @pytest.mark.parametrize("padding_mode", ["zeros", "border", "reflection"])
    def test_values_and_gradients(self, padding_mode: str) -> None:
        image, depth, T, K = self.case()
        weights = torch.randn(2, 3, 6, 8, dtype=torch.float64,
                              generator=torch.Generator().manual_seed(6))
        results = {}
        for kernels in ("fast", "reference"):
            leaves = [t.clone().requires_grad_() for t in (image, depth, T)]
            warped = warp_image(leaves[0], leaves[1], leaves[2], K, torch.linalg.inv(K),
                                padding_mode, kernels=kernels)
            (warped * weights).sum().backward()
            results[kernels] = [warped.detach()] + [leaf.grad for leaf in leaves]
        fast, reference = results["fast"], results["reference"]
        if padding_mode == "zeros":
            assert (fast[0] == 0).any()  # some pixels leave the image: the padding matters
        for name, ours, theirs in zip(("warped", "image grad", "depth grad"), fast[:3],
                                      reference[:3], strict=True):
            torch.testing.assert_close(ours, theirs, rtol=1e-9, atol=1e-12, msg=name)
        # T's last row is constant for a rigid pose: the fast path leaves its gradient at 0,
        # kornia's transform_points divides by it (w = 1) and gives it one.
        torch.testing.assert_close(fast[3][:, :3], reference[3][:, :3], rtol=1e-9, atol=1e-12)
        assert fast[3][:, 3].abs().max() == 0 and reference[3][:, 3].abs().max() > 0

    def test_unknown_kernels_are_refused(self) -> None:
        image, depth, T, K = self.case()
        with pytest.raises(ValueError, match="kernels must be one of"):
            warp_image(image, depth, T, K, torch.linalg.inv(K), kernels="kornia")
