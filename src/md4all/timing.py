"""Timing primitives of the benchmarks (``md4all.bench``): medians, side-by-side calls bracketed
by peak samples (noisy shared machines: compare ratios measured in one run), the probe of the
peak (the best of several dense kernels), the CPU's name and ISA, FLOP counts."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path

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


def cpu_description(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU model, its widest vector ISA and the threads torch uses, e.g. ``"AMD EPYC,
    AVX2, 2 threads"`` (Linux ``/proc/cpuinfo``; ``"unknown CPU"`` elsewhere)."""
    model, flags = "unknown CPU", set()
    try:
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model == "unknown CPU":
                model = " ".join(value.split())
            elif key.strip() == "flags" and not flags:
                flags = set(value.split())
    except OSError:
        pass
    isa = ("AVX-512 + AMX" if "amx_tile" in flags else "AVX-512" if "avx512f" in flags
           else "AVX2" if "avx2" in flags else torch.backends.cpu.get_cpu_capability())
    return f"{model}, {isa}, {torch.get_num_threads()} threads"


def _gemm(m: int, k: int, n: int) -> tuple[Callable[[], object], float]:
    a, b, out = torch.randn(m, k), torch.randn(k, n), torch.empty(m, n)
    return (lambda: torch.mm(a, b, out=out)), 2.0 * m * k * n


def _conv3x3(channels: int, height: int, width: int) -> tuple[Callable[[], object], float]:
    x = torch.randn(1, channels, height, width).contiguous(memory_format=torch.channels_last)
    conv = torch.nn.Conv2d(channels, channels, 3, padding=1, bias=False).to(
        memory_format=torch.channels_last).requires_grad_(False)
    return (lambda: conv(x)), 2.0 * channels * channels * 9 * height * width


#: The probe's kernels, ``name -> (m, k, n)`` GEMMs (torch.mm: MKL on x86) and ``(C, H, W)``
#: channels_last 3x3 convolutions (oneDNN). On an AMD EPYC (AVX2) torch.mm's 2048^2 reached
#: 76-111 GFLOP/s while the depth net's oneDNN convolutions ran faster than that (issue 21): no
#: single kernel is a ceiling everywhere, the best of several is closer to one.
PROBE_KERNELS: dict[str, tuple[str, tuple[int, int, int]]] = {
    "mm 1536^3": ("gemm", (1536, 1536, 1536)),
    "mm 8192x256x512": ("gemm", (8192, 256, 512)),
    "mm 1024x2048x1024": ("gemm", (1024, 2048, 1024)),
    "conv3x3 256ch 40x72 (oneDNN, channels_last)": ("conv", (256, 40, 72)),
    "conv3x3 64ch 160x288 (oneDNN, channels_last)": ("conv", (64, 160, 288)),
}


class PeakSampler:
    """Samples the machine's dense-kernel peak between timed calls: ``sample()`` -> the
    GFLOP/s of the fastest of :data:`PROBE_KERNELS` (fp32, best of ``tries`` each; a short
    burst, so it sees the machine's current state); :attr:`fastest` names the kernel that won.

    A timed call above its bracketing peak (a fraction > 100 %) means the probe is not a
    ceiling on this CPU: :func:`format_fraction` prints it as a probe failure.

    Args:
        scale: shrinks every kernel's size (tests: a token probe); 1 is the benchmark's.
        tries: runs of each kernel per sample, the fastest counts.
    """

    def __init__(self, scale: float = 1.0, tries: int = 1) -> None:
        self.kernels: dict[str, tuple[Callable[[], object], float]] = {}
        for name, (kind, size) in PROBE_KERNELS.items():
            scaled = tuple(max(8, int(v * scale)) for v in size)
            self.kernels[name] = _gemm(*scaled) if kind == "gemm" else _conv3x3(*scaled)
        self.tries, self.fastest = tries, ""
        with torch.inference_mode():
            for run, _ in self.kernels.values():
                run()  # warm-up: oneDNN builds its primitives once

    def sample(self) -> float:
        best, self.fastest = 0.0, ""
        with torch.inference_mode():
            for name, (run, flop) in self.kernels.items():
                for _ in range(self.tries):
                    start = time.perf_counter()
                    run()
                    rate = flop / (time.perf_counter() - start) / 1e9
                    if rate > best:
                        best, self.fastest = rate, name
        return best


def format_fraction(fraction: float) -> str:
    """A fraction of the probe's peak for a table: ``"62 %"``, or, above 100 %, a probe failure
    (the probe was not a ceiling for this call on this CPU), never a bare number."""
    if not math.isfinite(fraction) or fraction < 0:
        raise ValueError(f"a fraction of the peak must be finite and >= 0, got {fraction}")
    percent = f"{100 * fraction:.0f} %"
    return percent if fraction <= 1.0 else f"probe failed ({percent} > 100 %)"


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
