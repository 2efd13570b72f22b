"""2-step smoke of every supervised config through the real entry points on the tiny world."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from helpers import run_module

FAST = ["dataset.world.preset=tiny", "data.num_workers=0",
        "data.batch_size=2", "trainer.enable_progress_bar=false",
        "trainer.log_every_n_steps=1", "trainer.max_steps=2", "trainer.val_check_interval=2"]
ROWS = ("sup_all", "sup_day", "sup_ad_dTr", "sup_ad_dnTr")


def _check_run(run_dir: Path) -> None:
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
    log = (run_dir / "logs" / "metrics.csv").read_text()
    assert "train/silog" in log and "train/chamfer" in log and "val/day-rain/abs_rel" in log


@pytest.fixture(scope="module")
def supervised_run(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("sup") / "train"
    out = run_module("md4all.train", "method=supervised", "model=adabins", "dataset=synthetic",
                     *FAST, f"paths.data_dir={tiny_world.parents[1]}", f"hydra.run.dir={run_dir}",
                     cwd=run_dir.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return run_dir


def test_method_supervised_trains(supervised_run: Path) -> None:
    _check_run(supervised_run)
    config = (supervised_run / "config.yaml").read_text()
    assert "md4all.methods.supervised.Supervised" in config and "load_depth: true" in config


def test_evaluate_a_supervised_checkpoint(supervised_run: Path, tiny_world: Path) -> None:
    eval_dir = supervised_run.parent / "evaluate"
    out = run_module("md4all.evaluate", f"checkpoint={supervised_run}", "dataset=synthetic", *FAST,
                     f"paths.data_dir={tiny_world.parents[1]}", "split=test",
                     f"hydra.run.dir={eval_dir}", cwd=supervised_run.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    metrics = json.loads((eval_dir / "metrics.json").read_text())
    for group in ("day-clear", "night", "day-rain", "night-rain", "all"):
        assert 0.0 < metrics[f"{group}/abs_rel"] < 100.0


def test_artifact_evaluation(supervised_run: Path, tiny_world: Path) -> None:
    out_dir = supervised_run.parent / "artifacts"
    out = run_module("md4all.evaluate_artifacts", f"checkpoint={supervised_run}",
                     "dataset=synthetic", *FAST, f"paths.data_dir={tiny_world.parents[1]}",
                     "split=test", f"hydra.run.dir={out_dir}", cwd=supervised_run.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    results = json.loads((out_dir / "artifacts.json").read_text())
    assert results["day-rain:artifact/pixels"] > 0
    # The planted returns are far too deep: the LiDAR's own error there is large.
    assert results["day-rain:lidar_error/abs_rel"] > 0.5
    assert 0.0 < results["day-rain:artifact/abs_rel"] < 100.0
    assert "| day-rain:artifact |" in out.stdout


@pytest.mark.slow
def test_every_supervised_row_trains_two_steps(tiny_world: Path, tmp_path: Path) -> None:
    sweep = tmp_path / "rows"
    out = run_module("md4all.train", "-m", f"ablation={','.join(ROWS)}", "dataset=synthetic", *FAST,
                     f"paths.data_dir={tiny_world.parents[1]}", f"hydra.sweep.dir={sweep}",
                     "hydra.sweep.subdir=${hydra.job.num}", cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    for num, row in enumerate(ROWS):
        run_dir = sweep / str(num)
        _check_run(run_dir)
        config = (run_dir / "config.yaml").read_text()
        assert "md4all.models.adabins.AdaBins" in config, row
