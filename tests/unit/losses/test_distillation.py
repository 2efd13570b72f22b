"""DistillationLoss: hand-computed values in both spaces, scale selection, gradients, errors."""

from __future__ import annotations

import pytest
import torch

from md4all.losses.distillation import DistillationLoss


def _pair() -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Two scales: scale 0 [1,1,1,2], scale 1 [1,1,1,1], float64."""
    student = [torch.tensor([[[[2.0, 4.0]]]], dtype=torch.float64),
               torch.tensor([[[[1.0]]]], dtype=torch.float64)]
    teacher = [torch.tensor([[[[1.0, 5.0]]]], dtype=torch.float64),
               torch.tensor([[[[3.0]]]], dtype=torch.float64)]
    return student, teacher


def test_disparity_space_known_value() -> None:
    student, teacher = _pair()
    # scale 0: (|2-1|/2 + |4-5|/4) / 2 = 0.375; scale 1: |1-3|/1 = 2
    loss = DistillationLoss("disparity")(student, teacher)
    assert loss.shape == ()
    assert loss.item() == pytest.approx((0.375 + 2.0) / 2, abs=1e-12)


def test_depth_space_known_value() -> None:
    student, teacher = _pair()
    # depths: student 0.5, 0.25 | 1; teacher 1, 0.2 | 1/3
    # scale 0: (|0.5-1|/0.5 + |0.25-0.2|/0.25) / 2 = 0.6; scale 1: |1-1/3|/1 = 2/3
    loss = DistillationLoss("depth")(student, teacher)
    assert loss.item() == pytest.approx((0.6 + 2.0 / 3.0) / 2, abs=1e-12)


def test_scale_selection_and_native_resolution_mean() -> None:
    student, teacher = _pair()
    assert DistillationLoss(scales=[1])(student, teacher).item() == pytest.approx(2.0)
    assert DistillationLoss(scales=[0])(student, teacher).item() == pytest.approx(0.375)
    # the scale mean is over scales, not pixels: a big scale 0 does not outweigh scale 1
    big = [torch.full((1, 1, 4, 4), 2.0, dtype=torch.float64), student[1]]
    big_t = [torch.full((1, 1, 4, 4), 1.0, dtype=torch.float64), teacher[1]]
    assert DistillationLoss()(big, big_t).item() == pytest.approx((0.5 + 2.0) / 2)


def test_zero_when_equal() -> None:
    disps = [torch.rand(2, 1, 8, 8, dtype=torch.float64) + 0.1 for _ in range(3)]
    for space in ("disparity", "depth"):
        assert DistillationLoss(space)(disps, [d.clone() for d in disps]).item() == 0.0


@pytest.mark.parametrize("space", ["disparity", "depth"])
def test_gradient_reaches_only_the_student(space: str) -> None:
    torch.manual_seed(0)
    student = [(torch.rand(2, 1, 4, 4, dtype=torch.float64) + 0.1).requires_grad_()]
    teacher = [(torch.rand(2, 1, 4, 4, dtype=torch.float64) + 0.1).requires_grad_()]
    DistillationLoss(space)(student, teacher).backward()
    assert teacher[0].grad is None
    x, y = student[0].detach(), teacher[0].detach()
    # d/dx |x-y|/x = y*sign(x-y)/x^2 ; d/dx |1/x-1/y|*x = d/dx |x-y|/y = sign(x-y)/y ;
    # each divided by the N pixels of the mean
    expected = y * torch.sign(x - y) / x**2 if space == "disparity" else torch.sign(x - y) / y
    torch.testing.assert_close(student[0].grad, expected / x.numel())


def test_gradcheck_student() -> None:
    torch.manual_seed(1)
    teacher = [torch.rand(1, 1, 4, 4, dtype=torch.float64) + 0.1,
               torch.rand(1, 1, 2, 2, dtype=torch.float64) + 0.1]
    student = [(t + 0.3 * torch.rand_like(t) + 0.05).requires_grad_() for t in teacher]
    for space in ("disparity", "depth"):
        assert torch.autograd.gradcheck(
            lambda a, b, s=space: DistillationLoss(s)([a, b], teacher), tuple(student)
        )


def test_errors() -> None:
    student, teacher = _pair()
    with pytest.raises(ValueError, match="space"):
        DistillationLoss("log")
    with pytest.raises(ValueError, match="scales"):
        DistillationLoss(scales=[0, 0])
    with pytest.raises(ValueError, match="only 2 scales"):
        DistillationLoss(scales=[2])(student, teacher)
    with pytest.raises(ValueError, match="number of scales"):
        DistillationLoss()(student, teacher[:1])
    with pytest.raises(ValueError, match="scale 1"):
        DistillationLoss()(student, [teacher[0], torch.ones(1, 1, 2, 2, dtype=torch.float64)])
