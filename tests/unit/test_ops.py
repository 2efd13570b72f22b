"""Hand-written backward passes in md4all.ops equal PyTorch's own operations (float64)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from kornia.filters import box_blur

from md4all.ops import (
    bin_centers,
    box_mean,
    box_mean_adjoint,
    fold_reflection,
    reflection_pad1,
    stem_max_pool,
    upsample_nearest2x,
)


@pytest.fixture
def x() -> torch.Tensor:
    return torch.rand(2, 3, 5, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))


class TestReflectionPad1:
    def test_values_equal_torch(self, x: torch.Tensor) -> None:
        assert torch.equal(reflection_pad1(x), F.pad(x, (1, 1, 1, 1), mode="reflect"))

    def test_gradient_equals_torch(self, x: torch.Tensor) -> None:
        grad = torch.randn(2, 3, 7, 9, dtype=torch.float64)
        ours = x.clone().requires_grad_()
        reflection_pad1(ours).backward(grad)
        ref = x.clone().requires_grad_()
        F.pad(ref, (1, 1, 1, 1), mode="reflect").backward(grad)
        torch.testing.assert_close(ours.grad, ref.grad, rtol=0, atol=1e-12)

    def test_gradcheck(self) -> None:
        x = torch.rand(1, 2, 3, 4, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(reflection_pad1, (x,))

    def test_corner_gradient_goes_to_its_source(self) -> None:
        # Padded pixel (0, 0) copies input pixel (1, 1).
        x = torch.zeros(1, 1, 4, 4, dtype=torch.float64, requires_grad=True)
        grad = torch.zeros(1, 1, 6, 6, dtype=torch.float64)
        grad[0, 0, 0, 0] = 1.0
        reflection_pad1(x).backward(grad)
        expected = torch.zeros(1, 1, 4, 4, dtype=torch.float64)
        expected[0, 0, 1, 1] = 1.0
        assert torch.equal(x.grad, expected)

    def test_too_small_is_refused(self) -> None:
        with pytest.raises(ValueError, match="H, W >= 2"):
            reflection_pad1(torch.zeros(1, 1, 1, 5))


class TestBoxMean:
    def test_equals_kornia_reflect_box_blur(self, x: torch.Tensor) -> None:
        torch.testing.assert_close(box_mean(x), box_blur(x, 3, border_type="reflect"))

    def test_known_value_at_a_corner(self) -> None:
        x = torch.arange(9, dtype=torch.float64).reshape(1, 1, 3, 3)
        # Reflected window around (0, 0): rows (1, 0, 1) x cols (1, 0, 1) of x.
        window = x[0, 0][[1, 0, 1]][:, [1, 0, 1]]
        assert box_mean(x)[0, 0, 0, 0].item() == pytest.approx(window.mean().item())

    def test_adjoint_is_the_vjp(self, x: torch.Tensor) -> None:
        grad = torch.randn_like(x)
        ref = x.clone().requires_grad_()
        box_mean(ref).backward(grad)
        torch.testing.assert_close(box_mean_adjoint(grad), ref.grad, rtol=0, atol=1e-12)

    def test_adjoint_identity(self, x: torch.Tensor) -> None:
        # <box_mean(x), g> == <x, box_mean_adjoint(g)> for any g.
        g = torch.randn_like(x)
        lhs = (box_mean(x) * g).sum()
        rhs = (x * box_mean_adjoint(g)).sum()
        assert lhs.item() == pytest.approx(rhs.item(), rel=1e-12)


def test_fold_reflection_shape() -> None:
    assert fold_reflection(torch.zeros(2, 3, 6, 9)).shape == (2, 3, 4, 7)


def test_fold_reflection_keeps_channels_last() -> None:
    grad = torch.randn(1, 8, 6, 9, dtype=torch.float64)
    folded = fold_reflection(grad.contiguous(memory_format=torch.channels_last))
    assert folded.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(folded, fold_reflection(grad))


class TestStemMaxPool:
    @pytest.mark.parametrize("channels_last", [False, True])
    @pytest.mark.parametrize("shape", [(2, 5, 9, 12), (1, 4, 8, 8)])
    def test_values_and_gradient_equal_torch(self, shape: tuple[int, ...],
                                             channels_last: bool) -> None:
        generator = torch.Generator().manual_seed(1)
        x = torch.randn(*shape, dtype=torch.float64, generator=generator)
        x[0, 0] = 0.0  # whole windows of ties (as after a ReLU): the first maximum must win
        x[-1, -1, 2:5, 3:6] = 1.0
        layout = torch.channels_last if channels_last else torch.contiguous_format
        ours = x.clone(memory_format=layout).requires_grad_()
        theirs = x.clone().requires_grad_()
        out = stem_max_pool(ours)
        expected = F.max_pool2d(theirs, 3, 2, 1)
        assert torch.equal(out, expected)
        assert out.is_contiguous(memory_format=layout)
        grad = torch.randn(expected.shape, dtype=torch.float64, generator=generator)
        out.backward(grad)
        expected.backward(grad)
        assert torch.equal(ours.grad, theirs.grad)
        assert ours.grad.is_contiguous(memory_format=layout)

    def test_without_gradient(self, x: torch.Tensor) -> None:
        with torch.no_grad():
            assert torch.equal(stem_max_pool(x), F.max_pool2d(x, 3, 2, 1))
            assert stem_max_pool(x).is_contiguous()


class TestUpsampleNearest2x:
    @staticmethod
    def _check(upsample, channels_last: bool) -> None:
        generator = torch.Generator().manual_seed(2)
        x = torch.randn(2, 3, 4, 5, dtype=torch.float64, generator=generator)
        layout = torch.channels_last if channels_last else torch.contiguous_format
        ours = x.clone(memory_format=layout).requires_grad_()
        theirs = x.clone().requires_grad_()
        out = upsample(ours)
        expected = F.interpolate(theirs, scale_factor=2, mode="nearest")
        assert torch.equal(out, expected) and out.is_contiguous(memory_format=layout)
        grad = torch.randn(expected.shape, dtype=torch.float64, generator=generator)
        out.backward(grad)
        expected.backward(grad)
        torch.testing.assert_close(ours.grad, theirs.grad, rtol=0, atol=1e-12)

    @pytest.mark.parametrize("channels_last", [False, True])
    def test_eager_is_interpolate(self, channels_last: bool) -> None:
        self._check(upsample_nearest2x, channels_last)

    @pytest.mark.parametrize("channels_last", [False, True])
    def test_broadcast_form_under_compile(self, channels_last: bool,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
        # the branch torch.compile traces, run eagerly ...
        monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)
        self._check(upsample_nearest2x, channels_last)
        monkeypatch.undo()
        # ... and traced by Dynamo (the "eager" backend runs the captured graph as it is)
        torch._dynamo.reset()
        self._check(torch.compile(upsample_nearest2x, backend="eager", fullgraph=True),
                    channels_last)


class TestBinCenters:
    def test_known_values(self) -> None:
        edges = torch.tensor([[0.0, 1.0, 3.0, 7.0], [1.0, 2.0, 2.5, 4.5]], dtype=torch.float64)
        assert bin_centers(edges).tolist() == [[0.5, 2.0, 5.0], [1.5, 2.25, 3.5]]
