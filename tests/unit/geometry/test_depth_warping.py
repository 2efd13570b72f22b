"""splat_depth (forward warping with a z-buffer) and resample_depth (dense inverse warping)."""

from __future__ import annotations

import math

import pytest
import torch

from md4all.geometry.warping import resample_depth, resample_view, splat_depth, warp_image

H, W = 16, 24


def intrinsics(batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    K = torch.tensor([[20.0, 0, (W - 1) / 2, 0], [0, 20.0, (H - 1) / 2, 0], [0, 0, 1, 0],
                      [0, 0, 0, 1]], dtype=torch.float64).expand(batch, 4, 4).clone()
    return K, torch.linalg.inv(K)


def translation(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, :3, 3] = torch.tensor([x, y, z], dtype=torch.float64)
    return T


def yaw(degrees: float) -> torch.Tensor:
    a = math.radians(degrees)
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 0, 0], T[0, 0, 2], T[0, 2, 0], T[0, 2, 2] = math.cos(a), math.sin(a), -math.sin(a), math.cos(a)
    return T


def wall(z: float) -> torch.Tensor:
    return torch.full((1, 1, H, W), z, dtype=torch.float64)


class TestSplatDepth:
    def test_identity_keeps_every_pixel(self) -> None:
        K, inv_K = intrinsics()
        depth = 5.0 + torch.rand(1, 1, H, W, dtype=torch.float64)
        assert torch.allclose(splat_depth(depth, translation(), K, inv_K), depth)

    def test_moving_away_from_a_wall(self) -> None:
        K, inv_K = intrinsics()
        # the camera moves 1 m backwards: the wall at 9 m is at 10 m and shrinks towards the centre
        out = splat_depth(wall(9.0), translation(z=1.0), K, inv_K)
        landed = out > 0
        assert torch.allclose(out[landed], torch.full_like(out[landed], 10.0))
        assert landed[0, 0, H // 2, W // 2] and not landed.all()

    def test_nearest_surface_wins(self) -> None:
        K, inv_K = intrinsics()
        depth = wall(20.0)
        depth[..., 6:10, 8:12] = 5.0  # a box in front of the wall
        # points move 1 m to the left: the box by 20 * 1 / 5 = 4 px, the wall by 1 px
        out = splat_depth(depth, translation(x=-1.0), K, inv_K)
        assert torch.allclose(out[0, 0, 6:10, 4:8], torch.full((4, 4), 5.0, dtype=torch.float64))
        assert out[0, 0, 2, 5] == 20.0

    def test_points_behind_the_camera_and_zero_depth_are_dropped(self) -> None:
        K, inv_K = intrinsics()
        depth = wall(2.0)
        depth[..., :4, :] = 0.0
        assert (splat_depth(depth, translation(z=-3.0), K, inv_K) == 0).all()
        out = splat_depth(depth, translation(), K, inv_K)
        assert (out[..., :4, :] == 0).all() and (out[..., 4:, :] == 2.0).all()

    def test_bad_shape(self) -> None:
        K, inv_K = intrinsics()
        with pytest.raises(ValueError, match=r"depth must be \[B,1,H,W\]"):
            splat_depth(torch.ones(1, H, W), translation(), K, inv_K)


class TestResampleDepth:
    def test_identity(self) -> None:
        K, inv_K = intrinsics()
        depth = 5.0 + torch.rand(1, 1, H, W, dtype=torch.float64)
        out, valid = resample_depth(depth, depth, translation(), K, inv_K)
        assert valid.all() and torch.allclose(out, depth)

    def test_forward_motion_recovers_the_current_depth(self) -> None:
        K, inv_K = intrinsics()
        # previous frame: wall at 10 m; current: 1 m closer; current -> previous adds 1 m of z
        out, valid = resample_depth(wall(10.0), wall(9.0), translation(z=1.0), K, inv_K)
        assert valid.all()
        assert torch.allclose(out, wall(9.0))

    def test_a_wrong_previous_depth_shows_in_the_current_frame(self) -> None:
        K, inv_K = intrinsics()
        # the previous estimate says 11 m instead of 10: s = 1.1, z = 1.1 * 10 - 1 = 10
        out, valid = resample_depth(wall(11.0), wall(9.0), translation(z=1.0), K, inv_K)
        assert torch.allclose(out[valid], torch.full_like(out[valid], 10.0))

    def test_rotation_masks_pixels_that_leave_the_view(self) -> None:
        K, inv_K = intrinsics()
        depth = wall(8.0)
        points_z = splat_depth(depth, yaw(10.0), K, inv_K)  # the previous frame's view of it
        prev = torch.where(points_z > 0, points_z, torch.full_like(points_z, 8.0))
        out, valid = resample_depth(prev, depth, yaw(10.0), K, inv_K)
        assert 0 < valid.sum() < H * W
        assert (out[~valid] == 0).all()


class TestResampleView:
    def test_the_image_rides_on_the_depth_warps_grid(self) -> None:
        """One sampling for both: the depth equals resample_depth's, the image warp_image's
        (border padding) wherever the pixel is valid; batched poses stay per item."""
        K, inv_K = intrinsics(2)
        generator = torch.Generator().manual_seed(0)
        depth_key = 6.0 + torch.rand(2, 1, H, W, dtype=torch.float64, generator=generator)
        depth_ref = 6.0 + torch.rand(2, 1, H, W, dtype=torch.float64, generator=generator)
        image_ref = torch.rand(2, 3, H, W, dtype=torch.float64, generator=generator)
        T = torch.cat([translation(x=0.3, z=0.5), yaw(4.0)])
        depth, valid, image = resample_view(depth_ref, image_ref, depth_key, T, K, inv_K)
        for b in range(2):
            alone, alone_valid = resample_depth(depth_ref[b:b + 1], depth_key[b:b + 1],
                                                T[b:b + 1], K[:1], inv_K[:1])
            assert torch.equal(valid[b:b + 1], alone_valid)
            torch.testing.assert_close(depth[b:b + 1], alone)
        warped = warp_image(image_ref, depth_key, T, K, inv_K, padding_mode="border")
        mask = valid.expand_as(image)
        assert 0 < valid.sum() < valid.numel()
        # warp_image divides by z + 1e-7 (Monodepth2's guard), resample_view by z: ~3e-7 apart
        torch.testing.assert_close(image[mask], warped[mask], rtol=0, atol=1e-6)
        assert resample_view(depth_ref, None, depth_key, T, K, inv_K)[2] is None
        given = resample_view(depth_ref, image_ref, depth_key, T, K, inv_K, torch.linalg.inv(T))
        for ours, theirs in zip(given, (depth, valid, image), strict=True):
            assert torch.equal(ours, theirs)  # the caller's T^-1 (the fusion's) is the same

    def test_bad_image_shape(self) -> None:
        K, inv_K = intrinsics()
        with pytest.raises(ValueError, match="image_ref"):
            resample_view(wall(5.0), torch.rand(1, 3, H + 1, W, dtype=torch.float64), wall(5.0),
                          translation(), K, inv_K)
