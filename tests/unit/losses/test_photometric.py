"""Tests for md4all.losses.photometric: SSIM distance, photometric error, min reduction."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from md4all.losses.photometric import (
    key_statistics,
    min_reprojection,
    photometric_error,
    ssim,
    ssim_reference,
)

C1, C2 = 0.01**2, 0.03**2


def reference_ssim(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Loop SSIM distance over explicitly reflection-padded 3x3 windows, float64, [C,H,W]."""
    xp = np.pad(x, ((0, 0), (1, 1), (1, 1)), mode="reflect")
    yp = np.pad(y, ((0, 0), (1, 1), (1, 1)), mode="reflect")
    out = np.zeros_like(x)
    channels, height, width = x.shape
    for c in range(channels):
        for i in range(height):
            for j in range(width):
                wx = xp[c, i : i + 3, j : j + 3]
                wy = yp[c, i : i + 3, j : j + 3]
                mx, my = wx.mean(), wy.mean()
                vx, vy = ((wx - mx) ** 2).mean(), ((wy - my) ** 2).mean()
                cov = ((wx - mx) * (wy - my)).mean()
                s = (2 * mx * my + C1) * (2 * cov + C2) / ((mx**2 + my**2 + C1) * (vx + vy + C2))
                out[c, i, j] = min(max((1 - s) / 2, 0.0), 1.0)
    return out


class TestSSIM:
    def test_identical_images_have_zero_distance(self) -> None:
        torch.manual_seed(0)
        x = torch.rand(2, 3, 5, 7, dtype=torch.float64)
        torch.testing.assert_close(ssim(x, x.clone()), torch.zeros_like(x))

    def test_constant_images_closed_form(self) -> None:
        a, b = 0.3, 0.7
        x = torch.full((1, 1, 3, 3), a, dtype=torch.float64)
        y = torch.full((1, 1, 3, 3), b, dtype=torch.float64)
        # zero variances: SSIM = (2ab + C1) / (a^2 + b^2 + C1)
        expected = (1 - (2 * a * b + C1) / (a * a + b * b + C1)) / 2
        torch.testing.assert_close(ssim(x, y), torch.full_like(x, expected))

    def test_hand_computed_centre_pixel(self) -> None:
        values = [i / 8 for i in range(9)]
        x = torch.tensor(values, dtype=torch.float64).reshape(1, 1, 3, 3)
        y = torch.full_like(x, 0.5)
        # the centre window is the whole image: mu_x = 0.5, var_x = 7.5 / 64, var_y = cov = 0
        mu, var = 0.5, sum((v - 0.5) ** 2 for v in values) / 9
        s = (2 * mu * 0.5 + C1) * C2 / ((mu**2 + 0.25 + C1) * (var + C2))
        assert ssim(x, y)[0, 0, 1, 1].item() == pytest.approx((1 - s) / 2, rel=1e-12)

    def test_parity_with_loop(self) -> None:
        torch.manual_seed(1)
        x = torch.rand(2, 3, 5, 6, dtype=torch.float64)
        y = (x + 0.2 * torch.randn_like(x)).clamp(0, 1)
        out = ssim(x, y)
        assert out.shape == (2, 3, 5, 6)
        for b in range(2):
            np.testing.assert_allclose(
                out[b].numpy(), reference_ssim(x[b].numpy(), y[b].numpy()), rtol=1e-10, atol=1e-12
            )

    def test_parity_with_reflection_pad_avg_pool(self) -> None:
        torch.manual_seed(2)
        x, y = torch.rand(2, 1, 3, 6, 5, dtype=torch.float32)
        pool = torch.nn.Sequential(torch.nn.ReflectionPad2d(1), torch.nn.AvgPool2d(3, 1))
        mx, my = pool(x), pool(y)
        vx, vy, cov = pool(x * x) - mx**2, pool(y * y) - my**2, pool(x * y) - mx * my
        s = (2 * mx * my + C1) * (2 * cov + C2) / ((mx**2 + my**2 + C1) * (vx + vy + C2))
        # float32: the box sums run in another order, variances cancel: a few ulp of 1.
        torch.testing.assert_close(ssim(x, y), ((1 - s) / 2).clamp(0, 1), atol=3e-6, rtol=0)

    def test_shape_mismatch(self) -> None:
        with pytest.raises(ValueError, match="one shape"):
            ssim(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 5))


class TestSSIMToKey:
    """The hand-written backward path equals plain autograd through kornia's box blur."""

    @staticmethod
    def pair() -> tuple[torch.Tensor, torch.Tensor]:
        gen = torch.Generator().manual_seed(3)
        x = torch.rand(2, 3, 6, 9, dtype=torch.float64, generator=gen)
        y = (0.7 * x + 0.3 * torch.rand(2, 3, 6, 9, dtype=torch.float64, generator=gen))
        return x, y

    def test_values_equal_the_reference(self) -> None:
        x, y = self.pair()
        torch.testing.assert_close(ssim(x, y), ssim_reference(x, y, 0.01**2, 0.03**2))
        torch.testing.assert_close(ssim(x, key_statistics(y)), ssim(x, y), rtol=0, atol=0)

    def test_gradient_equals_the_reference(self) -> None:
        x, y = self.pair()
        weights = torch.randn(2, 3, 6, 9, dtype=torch.float64)
        ours = x.clone().requires_grad_()
        (ssim(ours, key_statistics(y)) * weights).sum().backward()
        ref = x.clone().requires_grad_()
        (ssim_reference(ref, y, 0.01**2, 0.03**2) * weights).sum().backward()
        torch.testing.assert_close(ours.grad, ref.grad, rtol=1e-9, atol=1e-12)

    def test_gradcheck(self) -> None:
        x, y = self.pair()
        key = key_statistics(y[:1, :2, :4, :5])
        x = x[:1, :2, :4, :5].clone().requires_grad_()
        assert torch.autograd.gradcheck(lambda t: ssim(t, key), (x,))

    def test_clamped_pixels_get_no_gradient(self) -> None:
        # A pair at distance 0 sits on the lower clamp, where torch.clamp still passes the
        # gradient: the hand-written mask must do the same.
        x, _ = self.pair()
        ours = x.clone().requires_grad_()
        ssim(ours, key_statistics(x)).sum().backward()
        ref = x.clone().requires_grad_()
        ssim_reference(ref, x, 0.01**2, 0.03**2).sum().backward()
        torch.testing.assert_close(ours.grad, ref.grad, rtol=1e-9, atol=1e-12)

    def test_identical_images_distance_is_exactly_zero(self) -> None:
        x, _ = self.pair()
        assert torch.count_nonzero(ssim(x.float(), key_statistics(x.float()))) == 0

    def test_key_with_gradient_takes_the_autograd_path(self) -> None:
        x, y = self.pair()
        y = y.clone().requires_grad_()
        ssim(x, y).sum().backward()
        assert y.grad is not None and y.grad.abs().sum() > 0
        with pytest.raises(ValueError, match="without gradient"):
            key_statistics(y)


class TestSSIMReference:
    """The kornia box-blur reference itself: known values, the loop, its errors."""

    def test_parity_with_loop(self) -> None:
        x, y = TestSSIMToKey.pair()
        out = ssim_reference(x, y)
        for b in range(2):
            np.testing.assert_allclose(out[b].numpy(), reference_ssim(x[b].numpy(), y[b].numpy()),
                                       rtol=1e-10, atol=1e-12)

    def test_constant_images_closed_form(self) -> None:
        x = torch.full((1, 2, 4, 4), 0.2, dtype=torch.float64)
        y = torch.full((1, 2, 4, 4), 0.6, dtype=torch.float64)
        expected = (1 - (2 * 0.2 * 0.6 + C1) / (0.2**2 + 0.6**2 + C1)) / 2
        torch.testing.assert_close(ssim_reference(x, y), torch.full_like(x, expected))

    def test_gradcheck_for_both_images(self) -> None:
        x, y = TestSSIMToKey.pair()
        x = x[:1, :2, :4, :5].clone().requires_grad_()
        y = y[:1, :2, :4, :5].clone().requires_grad_()
        assert torch.autograd.gradcheck(ssim_reference, (x, y))

    def test_bad_shapes(self) -> None:
        with pytest.raises(ValueError, match="ssim_reference needs two"):
            ssim_reference(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 5))
        with pytest.raises(ValueError, match="H, W >= 2"):
            ssim_reference(torch.zeros(1, 3, 1, 4), torch.zeros(1, 3, 1, 4))


class TestFastEqualsReference:
    """``kernels="fast"`` (eager and compiled) equals ``kernels="reference"`` in float64."""

    def test_values_and_gradient(self) -> None:
        x, y = TestCompiledPhotometricError.pair(torch.float64)
        weights = torch.randn(2, 1, 12, 20, dtype=torch.float64,
                              generator=torch.Generator().manual_seed(8))
        results = {}
        for name, target, kernels in (("fast", key_statistics(y), "fast"),
                                      ("fast, image target", y, "fast"),
                                      ("reference", y, "reference"),
                                      ("reference, key target", key_statistics(y), "reference")):
            pred = x.clone().requires_grad_()
            error = photometric_error(pred, target, 0.85, kernels=kernels)
            (error * weights).sum().backward()
            results[name] = (error.detach(), pred.grad)
        for name, (error, grad) in results.items():
            torch.testing.assert_close(error, results["reference"][0], rtol=1e-10, atol=1e-12,
                                       msg=name)
            torch.testing.assert_close(grad, results["reference"][1], rtol=1e-9, atol=1e-12,
                                       msg=name)

    def test_the_key_statistics_constants_reach_the_reference(self) -> None:
        x, y = TestSSIMToKey.pair()
        key = key_statistics(y, c1=0.05, c2=0.1)
        torch.testing.assert_close(photometric_error(x, key, 1.0, kernels="reference"),
                                   ssim_reference(x, y, 0.05, 0.1).mean(dim=1, keepdim=True))
        torch.testing.assert_close(photometric_error(x, key, 1.0, kernels="fast"),
                                   photometric_error(x, key, 1.0, kernels="reference"))

    def test_unknown_kernels_are_refused(self) -> None:
        x, y = TestSSIMToKey.pair()
        with pytest.raises(ValueError, match=r"kernels must be one of \('fast', 'reference'\)"):
            photometric_error(x, y, kernels="fused")


class TestPhotometricError:
    def test_constant_offset(self) -> None:
        a, offset, alpha = 0.4, 0.1, 0.85
        target = torch.full((2, 3, 4, 5), a, dtype=torch.float64)
        pred = target + offset
        ssim_term = (1 - (2 * a * (a + offset) + C1) / (a * a + (a + offset) ** 2 + C1)) / 2
        expected = alpha * ssim_term + (1 - alpha) * offset
        out = photometric_error(pred, target, alpha)
        assert out.shape == (2, 1, 4, 5)
        torch.testing.assert_close(out, torch.full_like(out, expected))

    def test_textured_pair_against_loop(self) -> None:
        torch.manual_seed(3)
        target = torch.rand(1, 3, 4, 5, dtype=torch.float64)
        pred = torch.rand(1, 3, 4, 5, dtype=torch.float64)
        ssim_map = reference_ssim(pred[0].numpy(), target[0].numpy()).mean(axis=0)
        l1 = np.abs(pred[0].numpy() - target[0].numpy()).mean(axis=0)
        expected = 0.7 * ssim_map + 0.3 * l1
        np.testing.assert_allclose(
            photometric_error(pred, target, 0.7)[0, 0].numpy(), expected, rtol=1e-10
        )

    def test_gradcheck(self) -> None:
        torch.manual_seed(4)
        pred = torch.rand(1, 3, 4, 4, dtype=torch.float64, requires_grad=True)
        target = torch.rand(1, 3, 4, 4, dtype=torch.float64)
        assert torch.autograd.gradcheck(lambda p: photometric_error(p, target), (pred,))


class TestCompiledPhotometricError:
    """``compiled=True`` (Inductor kernels, hand-written backward) equals the eager path."""

    @staticmethod
    def pair(dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
        gen = torch.Generator().manual_seed(5)
        y = torch.rand(2, 3, 12, 20, dtype=dtype, generator=gen)
        x = 0.6 * y + 0.4 * torch.rand(2, 3, 12, 20, dtype=dtype, generator=gen)
        x[0, :, :4, :5] = y[0, :, :4, :5]  # identical patches: SSIM on its clamp, |x-y| = 0
        return x, y

    @pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
    def test_values_and_gradient_equal_the_eager_path(self, dtype: torch.dtype) -> None:
        x, y = self.pair(dtype)
        key = key_statistics(y)
        weights = torch.randn(2, 1, 12, 20, dtype=dtype, generator=torch.Generator().manual_seed(6))
        grads, values = [], []
        for compiled in (False, True):
            pred = x.clone().requires_grad_()
            error = photometric_error(pred, key, 0.85, compiled=compiled)
            (error * weights).sum().backward()
            values.append(error.detach())
            grads.append(pred.grad)
        tol = {"rtol": 1e-10, "atol": 1e-12} if dtype == torch.float64 else {}
        torch.testing.assert_close(values[1], values[0], **tol)
        torch.testing.assert_close(grads[1], grads[0], **tol)
        assert values[1].shape == (2, 1, 12, 20)

    def test_a_wrong_shape_is_refused(self) -> None:
        x, y = self.pair(torch.float32)
        with pytest.raises(ValueError, match="key's shape"):
            photometric_error(x[:, :, :6], key_statistics(y), compiled=True)

    def test_the_training_loss_uses_it_when_compiled(self, monkeypatch: pytest.MonkeyPatch
                                                     ) -> None:
        """The whole loss (photometric, compiled warp grids, compiled smoothness) and its
        gradients for disparities and poses equal the eager loss's."""
        from md4all.losses import photometric
        from md4all.losses.self_supervised import SelfSupervisedLoss

        calls = []
        original = photometric._PhotometricToKey.apply
        monkeypatch.setattr(photometric._PhotometricToKey, "apply",
                            lambda *args: calls.append(1) or original(*args))
        x, y = self.pair(torch.float64)
        images = {0: y, -1: x, 1: x.flip(-1)}
        K = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
        K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = 16.0, 16.0, 10.0, 6.0
        gen = torch.Generator().manual_seed(7)
        pose = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
        pose[:, :3, 3] = 0.05 * torch.randn(2, 3, dtype=torch.float64, generator=gen)
        disps = [0.05 + 0.1 * torch.rand(2, 1, 12 // 2**s, 20 // 2**s, dtype=torch.float64,
                                         generator=gen) for s in range(2)]
        results = {}
        for compiled in (False, True):
            leaves = [d.clone().requires_grad_() for d in disps] + [pose.clone().requires_grad_()]
            poses = {-1: leaves[-1], 1: leaves[-1]}
            loss = SelfSupervisedLoss(velocity_weight=0.0, smoothness_weight=0.1,
                                      compiled=compiled)
            total = loss(images, leaves[:-1], poses, K, torch.linalg.inv(K))["loss"]
            total.backward()
            results[compiled] = [total.detach()] + [leaf.grad for leaf in leaves]
        assert len(calls) == 2 * 2 + 2  # 2 refs x 2 scales warped + 2 identity errors
        for ours, eager in zip(results[True], results[False], strict=True):
            torch.testing.assert_close(ours, eager, rtol=1e-9, atol=1e-12)


class TestMinReprojection:
    def test_min_and_index(self) -> None:
        a = torch.tensor([[[[1.0, 5.0], [3.0, 2.0]]]])
        b = torch.tensor([[[[2.0, 4.0], [3.0, 1.0]]]])
        minimum, index = min_reprojection([a, b])
        torch.testing.assert_close(minimum, torch.tensor([[[[1.0, 4.0], [3.0, 1.0]]]]))
        assert index.tolist() == [[[[0, 1], [0, 1]]]]  # the tie at (1, 0) goes to the first map

    def test_empty(self) -> None:
        with pytest.raises(ValueError, match="at least one"):
            min_reprojection([])
