"""md4all.timing: the peak probe, fractions of it, the CPU's description."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import torch

import md4all.timing as timing
from md4all.timing import PROBE_KERNELS, PeakSampler, cpu_description, format_fraction


def test_a_fraction_above_the_peak_is_a_probe_failure_never_a_number() -> None:
    assert format_fraction(0.624) == "62 %"
    assert format_fraction(1.0) == "100 %"
    assert format_fraction(1.07) == "probe failed (107 % > 100 %)"
    for bad in (float("nan"), float("inf"), -0.1):
        with pytest.raises(ValueError, match="fraction"):
            format_fraction(bad)


def test_the_probe_takes_its_fastest_kernel() -> None:
    sampler = PeakSampler(scale=0.02)
    assert set(sampler.kernels) == set(PROBE_KERNELS)
    assert sampler.sample() > 0 and sampler.fastest in PROBE_KERNELS
    # two fake kernels of 1 GFLOP: 5 ms (<= 200 GFLOP/s) and 50 ms (<= 20 GFLOP/s)
    sampler.kernels = {"fast": (lambda: time.sleep(0.005), 1e9),
                       "slow": (lambda: time.sleep(0.05), 1e9)}
    rate = sampler.sample()
    assert sampler.fastest == "fast" and 20 < rate <= 200


def test_the_conv_kernel_counts_its_flops() -> None:
    run, flop = timing._conv3x3(8, 6, 10)
    assert flop == 2 * 8 * 8 * 9 * 6 * 10
    with torch.inference_mode():
        assert run().shape == (1, 8, 6, 10)


@pytest.mark.parametrize(("flags", "isa"), [
    ("fpu sse2 avx2 fma", "AVX2"),
    ("fpu avx2 avx512f avx512bw", "AVX-512"),
    ("avx2 avx512f amx_bf16 amx_tile", "AVX-512 + AMX"),
])
def test_cpu_description_names_the_model_and_the_isa(tmp_path: Path, flags: str, isa: str) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text(f"processor\t: 0\nmodel name\t: AMD  EPYC 7B13\nflags\t\t: {flags}\n\n"
                    f"processor\t: 1\nmodel name\t: AMD EPYC 7B13\nflags\t\t: {flags}\n")
    assert cpu_description(info) == f"AMD EPYC 7B13, {isa}, {torch.get_num_threads()} threads"
    assert cpu_description(tmp_path / "missing").startswith("unknown CPU, ")
