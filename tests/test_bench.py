"""The benchmark runs and reports FLOPs, time and the fraction of the matmul peak."""

from __future__ import annotations

import re

from md4all.bench import count_flops, run


def test_bench_table_on_a_tiny_input() -> None:
    table = run(64, 128, 1, repeats=1, overrides=["model=small"])
    rows = [line for line in table.splitlines() if line.startswith("| training step") or
            line.startswith("| depth inference")]
    assert len(rows) == 4  # both rows for NCHW and channels_last
    assert [row.split("|")[2].strip() for row in rows] == ["NCHW"] * 2 + ["channels_last"] * 2
    for row in rows:
        assert float(row.split("|")[4]) > 0  # samples/s
        gflop = float(row.split("|")[5])
        assert gflop > 0 and re.search(r"\d+ % \|$", row)


def test_flop_counter_counts_a_matmul() -> None:
    import torch

    a, b = torch.ones(8, 16), torch.ones(16, 4)
    assert count_flops(lambda: a @ b) == 2 * 8 * 16 * 4


def test_data_pipeline_rate(tiny_world) -> None:  # type: ignore[no-untyped-def]
    from md4all.bench import data_pipeline_samples_per_second

    rate, what = data_pipeline_samples_per_second(
        ["dataset=synthetic", "dataset.world.preset=tiny",
         f"paths.data_dir={tiny_world.parents[1]}", "dataset.datamodule.num_workers=0",
         "dataset.datamodule.batch_size=2"], batches=3)
    assert rate > 0 and "synthetic" in what and "batch 2" in what
