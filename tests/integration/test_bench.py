"""The benchmark runs and reports FLOPs, time and the fraction of the probe's peak."""

from __future__ import annotations

import re

import pytest
import torch

from helpers import randomize_batchnorm_statistics
from md4all.bench import export_latency, latency_table, run, train_config
from md4all.methods.build import build_module
from md4all.timing import count_flops


def test_bench_table_on_a_tiny_input() -> None:
    table = run(64, 128, 1, repeats=1, overrides=["model/size@model=resnet18_synthetic"],
                layouts=("NCHW", "channels_last"))
    rows = [line for line in table.splitlines() if line.startswith("| training step") or
            line.startswith("| depth inference")]
    assert len(rows) == 4  # both rows for NCHW and channels_last
    assert [row.split("|")[2].strip() for row in rows] == ["NCHW"] * 2 + ["channels_last"] * 2
    for row in rows:
        assert float(row.split("|")[4]) > 0  # samples/s
        gflop = float(row.split("|")[5])
        assert gflop > 0 and re.search(r"\d+ % \|$", row)


def test_a_call_faster_than_the_probe_prints_as_a_probe_failure(monkeypatch) -> None:
    class Slow:  # a probe far below what the network reaches: every fraction is > 100 %
        fastest = "fake"

        def sample(self) -> float:
            return 1e-3

    monkeypatch.setattr("md4all.timing.PeakSampler", Slow)
    table = run(64, 64, 1, repeats=1, overrides=["model/size@model=resnet18_synthetic"],
                layouts=("NCHW",))
    rows = [line for line in table.splitlines() if line.startswith(("| training", "| depth"))]
    assert len(rows) == 2 and all(re.search(r"probe failed \(\d+ % > 100 %\) \|$", row)
                                  for row in rows)
    assert "threads" in table.splitlines()[0] and ("AVX" in table or "unknown CPU" in table)
    result = {"size": [32, 64], "batch": 1, "threads": 1, "cpu": "a CPU", "peak_gflops": 1.0,
              "eager_ms": 1.0, "eager_best_ms": 1.0, "eager_gflop": 2.0, "eager_of_peak": 2.0}
    assert "| probe failed (200 % > 100 %) |" in latency_table(result)


def test_flop_counter_counts_a_matmul() -> None:
    import torch

    a, b = torch.ones(8, 16), torch.ones(16, 4)
    assert count_flops(lambda: a @ b) == 2 * 8 * 16 * 4


def test_data_pipeline_rate(tiny_world) -> None:  # type: ignore[no-untyped-def]
    from md4all.bench import data_pipeline_samples_per_second

    rate, what = data_pipeline_samples_per_second(
        ["dataset=synthetic", "dataset.world.preset=tiny",
         f"paths.data_dir={tiny_world.parents[1]}", "data.num_workers=0",
         "data.batch_size=2"], batches=3)
    assert rate > 0 and "synthetic" in what and "batch 2" in what


def test_accelerator_table_runs_bf16_mixed_on_the_cpu() -> None:
    from md4all.bench import accelerator_table

    table = accelerator_table("cpu", "bf16-mixed", 64, 128, 2, repeats=1,
                              overrides=["model/size@model=resnet18_synthetic"])
    rows = [line.split("|") for line in table.splitlines() if line.startswith("| training step")
            or line.startswith("| depth inference")]
    assert len(rows) == 2 and "bf16-mixed" in table
    for row in rows:
        assert float(row[2].split()[0]) > 0 and float(row[3]) > 0  # ms, samples/s
        assert row[4].strip() == "-"  # no GPU utilisation on the CPU


def test_utilization_sampler_averages_its_samples() -> None:
    import time

    from md4all.bench import UtilizationSampler

    values = iter([10.0, None, 30.0] + [20.0] * 1000)
    with UtilizationSampler(lambda: next(values), interval=0.001) as sampler:
        time.sleep(0.05)
    assert sampler.samples[:2] == [10.0, 30.0] and sampler.mean is not None
    assert 10.0 <= sampler.mean <= 30.0
    with UtilizationSampler(None) as silent:
        pass
    assert silent.mean is None


def test_cuda_without_a_gpu_is_a_clear_error(monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    import torch

    from md4all.bench import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["--device", "cuda", "--batch", "2", "--height", "64", "--width", "128"]) == 2
    assert "md4all.bench: error: --device cuda but no CUDA device" in capsys.readouterr().err


@pytest.mark.gpu
def test_accelerator_table_on_a_gpu() -> None:
    import torch

    from md4all.bench import accelerator_table

    if not torch.cuda.is_available():
        pytest.skip("needs a CUDA device")
    table = accelerator_table("cuda", "bf16-mixed", 64, 128, 2, repeats=3,
                              overrides=["model/size@model=resnet18_synthetic"])
    assert "GiB" in table and "training step" in table


def test_flop_counter_counts_a_transposed_conv_per_output_pixel() -> None:
    import torch
    import torch.nn.functional as F

    x, w = torch.ones(2, 3, 5, 7), torch.ones(3, 4, 4, 4)  # [C_in, C_out, 4, 4], stride 2
    out = F.conv_transpose2d(x, w, stride=2, padding=3)
    assert out.shape == (2, 4, 6, 10)
    # interior outputs sum 2x2 taps of every input channel: that is the work done
    assert out[0, 0, 2, 2] == 4 * 3
    assert count_flops(lambda: F.conv_transpose2d(x, w, stride=2, padding=3)) == (
        2 * 2 * 6 * 10 * 4 * 3 * 4)
    # a kernel that is no multiple of the stride keeps PyTorch's count
    w3 = torch.ones(3, 4, 3, 3)
    assert count_flops(lambda: F.conv_transpose2d(x, w3, stride=2)) == 2 * 2 * 35 * 9 * 3 * 4


def test_export_latency_reports_both_side_by_side() -> None:
    pytest.importorskip("onnxruntime")
    cfg = train_config(["model/size@model=resnet18_synthetic"])
    torch.manual_seed(0)
    depth_net = build_module(cfg.model, cfg.method).depth_net
    randomize_batchnorm_statistics(depth_net)
    result = export_latency(depth_net, height=64, width=128, repeats=2, warmup=1,
                            peak_gflops=100.0, formats=("onnx", "torchscript"))
    for name in ("eager", "onnx", "torchscript"):
        assert result[f"{name}_ms"] > 0 and result[f"{name}_of_peak"] > 0
    for name in ("onnx", "torchscript"):
        assert result[f"{name}_speedup"] > 0 and result[f"{name}_max_abs_error"] < 1e-3
    assert result["peak_gflops"] == 100.0
    # TorchScript runs the folded decoder (fewer FLOPs), ONNX the network as trained
    assert 0 < result["torchscript_gflop"] < result["onnx_gflop"] <= result["eager_gflop"]
    table = latency_table(result)
    assert "| onnx |" in table and "| torchscript |" in table and "| eager |" in table


def test_kernels_table_times_both_paths() -> None:
    from md4all.bench import kernels_table

    table = kernels_table(16, 32, 1, repeats=1)
    rows = [line.split("|") for line in table.splitlines()
            if line.startswith("| ") and "ms" in line]
    assert [row[1].strip() for row in rows] == ["photometric error (SSIM + L1)", "warp",
                                                "SelfSupervisedLoss"]
    for row in rows:
        fast, reference = (float(cell.split()[0]) for cell in row[2:4])
        assert fast > 0 and reference > 0
        assert float(row[4].rstrip("x ")) == pytest.approx(reference / fast, rel=0.1, abs=0.02)
        assert float(row[5].rstrip("x ")) > 0
