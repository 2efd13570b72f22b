"""Timing primitives of the benchmarks (``md4all.bench``): medians, side-by-side calls bracketed
by matmul peak samples (noisy shared machines: compare ratios measured in one run), FLOP counts."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode, conv_flop_count


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median wall time of ``fn`` over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


class PeakSampler:
    """Samples the matmul peak between timed calls: ``sample()`` -> GFLOP/s of the fastest of
    ``tries`` ``n x n`` fp32 matmuls (a short burst, so it sees the machine's current state)."""

    def __init__(self, n: int = 2048, tries: int = 2) -> None:
        self.a, self.b = torch.randn(n, n), torch.randn(n, n)
        self.flop, self.tries = 2 * n**3, tries
        self.out = torch.empty(n, n)
        torch.mm(self.a, self.b, out=self.out)  # warm-up

    def sample(self) -> float:
        best = float("inf")
        for _ in range(self.tries):
            start = time.perf_counter()
            torch.mm(self.a, self.b, out=self.out)
            best = min(best, time.perf_counter() - start)
        return self.flop / best / 1e9


def side_by_side(calls: dict[str, Callable[[], object]], repeats: int, warmup: int = 2,
                 sampler: PeakSampler | None = None) -> dict[str, dict[str, float]]:
    """Time ``calls`` round-robin, each call bracketed by matmul peak samples.

    Returns per name ``{"seconds": median, "best": fastest, "peak": median bracketing peak
    (GFLOP/s), "pairs": per call (seconds, mean of the peaks before and after it)}``; pass the
    pairs to :func:`fraction_of_peak`.
    """
    sampler = sampler or PeakSampler()
    for _ in range(warmup):
        for fn in calls.values():
            fn()
    pairs: dict[str, list[tuple[float, float]]] = {name: [] for name in calls}
    before = sampler.sample()
    for _ in range(repeats):
        for name, fn in calls.items():
            start = time.perf_counter()
            fn()
            seconds = time.perf_counter() - start
            after = sampler.sample()
            pairs[name].append((seconds, (before + after) / 2))
            before = after
    return {name: {"seconds": statistics.median(t for t, _ in samples),
                   "best": min(t for t, _ in samples),
                   "peak": statistics.median(p for _, p in samples),
                   "pairs": samples}
            for name, samples in pairs.items()}


def fraction_of_peak(flops: float, pairs: list[tuple[float, float]]) -> float:
    """Median over calls of (``flops`` / call seconds) / bracketing peak GFLOP/s."""
    return statistics.median(flops / seconds / 1e9 / peak for seconds, peak in pairs)


def _convolution_flops(x_shape: list[int], w_shape: list[int], bias: object, stride: list[int],
                       padding: list[int], dilation: list[int], transposed: bool, *args: object,
                       out_shape: list[int] | None = None, **kwargs: object) -> int:
    """PyTorch's count, except for a transposed convolution whose kernel is a multiple of its
    stride: there each output pixel takes ``kernel / stride`` taps per axis, and taps that land
    in the cropped padding are not counted (PyTorch counts every input pixel's whole kernel)."""
    kernel = w_shape[2:]
    if not transposed or out_shape is None or any(k % s for k, s in zip(kernel, stride, strict=True)):
        return conv_flop_count(x_shape, w_shape, out_shape, transposed=transposed)
    taps = math.prod(k // s for k, s in zip(kernel, stride, strict=True))
    # weight [C_in, C_out/groups, k, k]: each output channel reads C_in/groups inputs
    return 2 * out_shape[0] * math.prod(out_shape[2:]) * taps * w_shape[0] * w_shape[1]


def count_flops(fn: Callable[[], object]) -> int:
    """FLOPs of one call of ``fn`` (convolutions, matmuls and their backward passes)."""
    counter = FlopCounterMode(display=False, custom_mapping={
        torch.ops.aten.convolution: _convolution_flops})
    with counter:
        fn()
    return counter.get_total_flops()
