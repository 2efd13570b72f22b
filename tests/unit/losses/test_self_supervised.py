"""Tests for md4all.losses.self_supervised.SelfSupervisedLoss on a synthetic planar scene."""

from __future__ import annotations

import pytest
import torch

from md4all.geometry.warping import warp_image
from md4all.losses.photometric import photometric_error
from md4all.losses.self_supervised import SelfSupervisedLoss
from md4all.losses.smoothness import edge_aware_smoothness

H, W, FX, DEPTH = 16, 24, 20.0, 5.0


def intrinsics(batch: int = 1) -> torch.Tensor:
    K = torch.eye(4, dtype=torch.float64)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = FX, FX, (W - 1) / 2, (H - 1) / 2
    return K.expand(batch, 4, 4).clone()


def translation(tx: float, ty: float = 0.0, batch: int = 1) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    T[:, 0, 3], T[:, 1, 3] = tx, ty
    return T


def render_plane(T: torch.Tensor) -> torch.Tensor:
    """[1,3,H,W] view of a textured plane at z = DEPTH in the key frame, camera moved by T.

    A point at key coordinates X appears in this camera at X + t (T = key -> camera, no
    rotation), so pixel (u, v) sees the texture at key-plane coordinates X_cam - t.
    """
    v, u = torch.meshgrid(
        torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij"
    )
    X = (u - (W - 1) / 2) * DEPTH / FX - T[0, 0, 3]
    Y = (v - (H - 1) / 2) * DEPTH / FX - T[0, 1, 3]
    channels = [
        0.5 + 0.2 * torch.sin(2.1 * X + 1.3 * Y) + 0.15 * torch.cos(3.3 * X - 0.7 * Y + 0.4),
        0.5 + 0.2 * torch.sin(1.7 * X - 2.2 * Y + 1.0) + 0.1 * torch.cos(2.9 * Y),
        0.5 + 0.25 * torch.cos(2.6 * X + 0.9 * Y + 2.0),
    ]
    return torch.stack(channels)[None]


def scene(tx: float = 0.3) -> tuple[dict[int, torch.Tensor], dict[int, torch.Tensor]]:
    poses = {-1: translation(-tx, 0.05), 1: translation(tx)}
    images = {
        0: render_plane(translation(0.0)),
        **{fid: render_plane(T) for fid, T in poses.items()},
    }
    return images, poses


def disps_at(depth: float, scales: int = 4) -> list[torch.Tensor]:
    return [
        torch.full((1, 1, H // 2**s, W // 2**s), 1 / depth, dtype=torch.float64)
        for s in range(scales)
    ]


class TestSelfSupervisedLoss:
    def test_true_geometry_beats_wrong_depth(self) -> None:
        images, poses = scene()
        K = intrinsics()
        loss = SelfSupervisedLoss(smoothness_weight=0, velocity_weight=0, automask=False)
        right = loss(images, disps_at(DEPTH), poses, K, torch.linalg.inv(K))["photometric"]
        wrong = loss(images, disps_at(DEPTH / 2), poses, K, torch.linalg.inv(K))["photometric"]
        assert right.item() < 0.2 * wrong.item()
        assert right.item() < 0.01

    def test_automask_prefers_identity_on_a_static_pair(self) -> None:
        images, poses = scene()
        static = {fid: images[0].clone() for fid in (-1, 0, 1)}
        K = intrinsics()
        out = SelfSupervisedLoss(velocity_weight=0)(
            static, disps_at(DEPTH), poses, K, torch.linalg.inv(K)
        )
        assert out["photometric"].item() == 0.0  # the identity error is exactly 0 everywhere
        assert out["automask_fraction"].item() > 0.95
        assert not out["automask_fraction"].requires_grad

    def test_identity_tiebreak_adds_tiny_noise(self) -> None:
        images, poses = scene()
        static = {fid: images[0].clone() for fid in (-1, 0, 1)}
        K = intrinsics()
        loss = SelfSupervisedLoss(smoothness_weight=0, velocity_weight=0, identity_tiebreak=True)
        torch.manual_seed(0)
        photometric = loss(static, disps_at(DEPTH), poses, K, torch.linalg.inv(K))["photometric"]
        assert photometric.item() != 0.0
        assert abs(photometric.item()) < 1e-4

    def test_photometric_wiring(self) -> None:
        images, poses = scene()
        K = intrinsics()
        inv_K = torch.linalg.inv(K)
        torch.manual_seed(1)
        disps = [
            torch.rand(1, 1, H // 2**s, W // 2**s, dtype=torch.float64) * 0.3 + 0.1
            for s in range(2)
        ]
        out = SelfSupervisedLoss(smoothness_weight=0, velocity_weight=0)(
            images, disps, poses, K, inv_K
        )
        per_scale = []
        for s, disp in enumerate(disps):
            full = disp.repeat_interleave(2**s, dim=2).repeat_interleave(2**s, dim=3)
            maps = []
            for fid in (-1, 1):
                warped = warp_image(images[fid], 1 / full, poses[fid], K, inv_K)
                maps += [
                    photometric_error(warped, images[0]),
                    photometric_error(images[fid], images[0]),
                ]
            per_scale.append(torch.cat(maps, 1).min(1).values.mean())
        torch.testing.assert_close(out["photometric"], torch.stack(per_scale).mean())
        torch.testing.assert_close(out["loss"], out["photometric"])

    def test_smoothness_scale_weighting(self) -> None:
        images, poses = scene()
        K = intrinsics()
        torch.manual_seed(2)
        disps = [
            torch.rand(1, 1, H // 2**s, W // 2**s, dtype=torch.float64) + 0.1 for s in range(2)
        ]
        full = [
            d.repeat_interleave(2**s, dim=2).repeat_interleave(2**s, dim=3)
            for s, d in enumerate(disps)
        ]
        terms = [edge_aware_smoothness(f, images[0]) for f in full]
        for weighting, expected in (
            (True, (terms[0] + terms[1] / 2) / 2),
            (False, (terms[0] + terms[1]) / 2),
        ):
            loss = SelfSupervisedLoss(
                photometric_weight=0,
                smoothness_weight=0.5,
                velocity_weight=0,
                smoothness_scale_weighting=weighting,
            )
            out = loss(images, disps, poses, K, torch.linalg.inv(K))
            assert set(out) == {"loss", "smoothness"}
            torch.testing.assert_close(out["smoothness"], expected)
            torch.testing.assert_close(out["loss"], 0.5 * expected)

    def test_total_and_velocity(self) -> None:
        images, poses = scene()
        K = intrinsics()
        gt = {fid: translation(2 * T[0, 0, 3].item()) for fid, T in poses.items()}
        loss = SelfSupervisedLoss(
            photometric_weight=1.0, smoothness_weight=1e-3, velocity_weight=0.02
        )
        out = loss(images, disps_at(DEPTH), poses, K, torch.linalg.inv(K), pose_gt=gt)
        assert set(out) == {"loss", "photometric", "smoothness", "velocity", "automask_fraction"}
        # |t_pred| = 0.3 (and sqrt(0.3^2 + 0.05^2)), |t_gt| = 0.6
        expected_velocity = ((0.6 - (0.3**2 + 0.05**2) ** 0.5) + 0.3) / 2
        assert out["velocity"].item() == pytest.approx(expected_velocity, rel=1e-12)
        torch.testing.assert_close(
            out["loss"], out["photometric"] + 1e-3 * out["smoothness"] + 0.02 * out["velocity"]
        )

    def test_gradients_reach_disps_and_poses(self) -> None:
        images, poses = scene()
        K = intrinsics()
        disps = [d.clone().requires_grad_() for d in disps_at(DEPTH * 0.8)]
        poses = {fid: T.clone().requires_grad_() for fid, T in poses.items()}
        out = SelfSupervisedLoss(velocity_weight=0)(images, disps, poses, K, torch.linalg.inv(K))
        out["loss"].backward()
        for s, disp in enumerate(disps):
            assert disp.grad is not None and disp.grad.abs().sum() > 0, f"no gradient at scale {s}"
        for fid, T in poses.items():
            assert T.grad is not None and T.grad[0, :3, 3].abs().sum() > 0, f"no grad for {fid}"

    def test_reference_kernels_equal_the_fast_ones(self) -> None:
        """The whole loss and its gradients for disparities and poses (their rigid part) on
        ``kernels="reference"`` (kornia) equal ``kernels="fast"``, float64."""
        images, poses = scene()
        K = intrinsics()
        gen = torch.Generator().manual_seed(0)
        disps = [d * (0.8 + 0.4 * torch.rand(d.shape, dtype=torch.float64, generator=gen))
                 for d in disps_at(DEPTH)]
        results = {}
        for kernels in ("fast", "reference"):
            leaves = [d.clone().requires_grad_() for d in disps]
            moved = {fid: T.clone().requires_grad_() for fid, T in poses.items()}
            loss = SelfSupervisedLoss(velocity_weight=0.0, smoothness_weight=0.1,
                                      padding_mode="border", kernels=kernels)
            out = loss(images, leaves, moved, K, torch.linalg.inv(K))
            out["loss"].backward()
            results[kernels] = ([out["loss"].detach(), out["automask_fraction"]]
                                + [leaf.grad for leaf in leaves]
                                + [T.grad[:, :3] for T in moved.values()])
        for ours, reference in zip(results["fast"], results["reference"], strict=True):
            torch.testing.assert_close(ours, reference, rtol=1e-9, atol=1e-12)
        with pytest.raises(ValueError, match="kernels must be one of"):
            SelfSupervisedLoss(kernels="compiled")

    def test_velocity_needs_pose_gt(self) -> None:
        images, poses = scene()
        K = intrinsics()
        with pytest.raises(ValueError, match="needs pose_gt"):
            SelfSupervisedLoss()(images, disps_at(DEPTH), poses, K, torch.linalg.inv(K))

    def test_missing_pose(self) -> None:
        images, poses = scene()
        K = intrinsics()
        with pytest.raises(ValueError, match=r"poses lacks reference frames \[1\]"):
            SelfSupervisedLoss(velocity_weight=0)(
                images, disps_at(DEPTH), {-1: poses[-1]}, K, torch.linalg.inv(K)
            )

    def test_bad_arguments(self) -> None:
        with pytest.raises(ValueError, match="at least one positive weight"):
            SelfSupervisedLoss(photometric_weight=0, smoothness_weight=0, velocity_weight=0)
        with pytest.raises(ValueError, match="upsample_mode"):
            SelfSupervisedLoss(upsample_mode="linear")
        with pytest.raises(ValueError, match=r"disps\[1\] must be"):
            images, poses = scene()
            K = intrinsics()
            bad = [disps_at(DEPTH)[0], torch.ones(1, 2, 8, 12, dtype=torch.float64)]
            SelfSupervisedLoss(velocity_weight=0)(images, bad, poses, K, torch.linalg.inv(K))
