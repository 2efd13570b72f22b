"""End-to-end smoke through the real entry points on the tiny synthetic world, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from helpers import run_module

FAST = ["dataset.world.preset=tiny", "data.num_workers=0",
        "data.batch_size=2", "trainer.enable_progress_bar=false",
        "trainer.log_every_n_steps=1"]


@pytest.fixture(scope="module")
def trained_run(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    data_dir = tiny_world.parents[1]
    run_dir = tmp_path_factory.mktemp("runs") / "train"
    out = run_module("md4all.train", "method=baseline", "dataset=synthetic", *FAST,
                     f"paths.data_dir={data_dir}", "trainer.max_steps=2",
                     "trainer.val_check_interval=2", f"hydra.run.dir={run_dir}", cwd=run_dir.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return run_dir


def test_train_writes_the_run_folder(trained_run: Path) -> None:
    assert (trained_run / "config.yaml").is_file()
    assert (trained_run / "checkpoints" / "last.ckpt").is_file()
    assert list((trained_run / "checkpoints").glob("best-*.ckpt"))
    log = (trained_run / "logs" / "metrics.csv").read_text()
    assert "train/loss" in log and "val/day-clear/abs_rel" in log
    assert list((trained_run / "samples").glob("val_step*.png"))


def test_evaluate_writes_metrics(trained_run: Path, tiny_world: Path) -> None:
    eval_dir = trained_run.parent / "evaluate"
    out = run_module("md4all.evaluate", f"checkpoint={trained_run}", "dataset=synthetic", *FAST,
                     f"paths.data_dir={tiny_world.parents[1]}", "split=val", "reference_constant=true",
                     f"hydra.run.dir={eval_dir}", cwd=trained_run.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    metrics = json.loads((eval_dir / "metrics.json").read_text())
    for group in ("day-clear", "night", "day-rain", "night-rain", "all"):
        assert 0.0 < metrics[f"{group}/abs_rel"] < 10.0
        assert f"{group}/abs_rel_med" in metrics
    assert (eval_dir / "metrics.csv").is_file()
    assert "| day-clear |" in out.stdout and "best single constant" in out.stdout


def test_resume_from_last_checkpoint(trained_run: Path, tiny_world: Path) -> None:
    run_dir = trained_run.parent / "resumed"
    out = run_module("md4all.train", "dataset=synthetic", *FAST, f"paths.data_dir={tiny_world.parents[1]}",
                     "trainer.max_steps=3", "trainer.val_check_interval=3",
                     f"ckpt_path={trained_run / 'checkpoints' / 'last.ckpt'}", f"hydra.run.dir={run_dir}",
                     cwd=trained_run.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()


def test_existing_run_dir_is_never_overwritten(trained_run: Path, tiny_world: Path) -> None:
    last = trained_run / "checkpoints" / "last.ckpt"
    before = (last.stat().st_mtime_ns, (trained_run / "config.yaml").read_text())
    out = run_module("md4all.train", "dataset=synthetic", *FAST, f"paths.data_dir={tiny_world.parents[1]}",
                     "trainer.max_steps=1", f"hydra.run.dir={trained_run}", cwd=trained_run.parent)
    assert out.returncode != 0
    assert "already holds a run" in out.stderr
    assert before == (last.stat().st_mtime_ns, (trained_run / "config.yaml").read_text())


def test_missing_data_dir_names_the_path(tmp_path: Path) -> None:
    missing = tmp_path / "no-such-data"
    out = run_module("md4all.train", "dataset=nuscenes", "weights=none", f"paths.data_dir={missing}",
                     "trainer.max_steps=1", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert out.returncode != 0
    assert str(missing / "nuscenes") in out.stderr
    assert "v1.0-trainval" in out.stderr  # the expected layout is shown


def test_wrongly_laid_out_data_dir_names_the_path(tmp_path: Path) -> None:
    root = tmp_path / "data" / "nuscenes"
    (root / "trainval" / "samples").mkdir(parents=True)  # no v1.0-trainval tables
    out = run_module("md4all.train", "dataset=nuscenes", "weights=none",
                     f"paths.data_dir={tmp_path / 'data'}",
                     "trainer.max_steps=1", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert out.returncode != 0
    assert str(root) in out.stderr and "v1.0-trainval" in out.stderr


def test_last_ckpt_is_the_end_of_training(tiny_world: Path, tmp_path: Path) -> None:
    """Training ends between two saves (step 12; periodic saves at 5 and 10, validation at each
    epoch's end): last.ckpt still holds step 12, the state a DD teacher and evaluate read."""
    out = run_module("md4all.train", "dataset=synthetic", *FAST,
                     f"paths.data_dir={tiny_world.parents[1]}", "data.batch_size=1",
                     "trainer.max_steps=12", "trainer.val_check_interval=null",
                     "trainer.check_val_every_n_epoch=1", "++trainer.limit_val_batches=1",
                     "callbacks.last_every_n_steps.every_n_train_steps=5",
                     f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    last = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)
    assert last["global_step"] == 12


def test_evaluate_corruptions_writes_the_benchmark(trained_run: Path, tiny_world: Path) -> None:
    common = [f"checkpoint={trained_run}", "dataset=synthetic", *FAST,
              f"paths.data_dir={tiny_world.parents[1]}", "split=val", "eval.flip=false",
              "eval.print_modes=[raw]", "eval.corruptions.names=[fog,gaussian_noise]",
              "eval.corruptions.severities=[1,5]", "eval.corruptions.frames=2",
              "eval.corruptions.condition=day-clear"]
    first = trained_run.parent / "evaluate-corruptions"
    out = run_module("md4all.evaluate", *common, f"hydra.run.dir={first}", cwd=trained_run.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    results = json.loads((first / "corruptions.json").read_text())["results"]
    assert results["frames"] == 2 and set(results["corrupted"]) == {"fog", "gaussian_noise"}
    assert set(results["corrupted"]["fog"]) == {"1", "5"}
    assert all((first / f"corruptions.{ext}").is_file() for ext in ("md", "tex", "png"))
    # against itself as the baseline: every CE is 100 %
    second = trained_run.parent / "evaluate-corruptions-ce"
    out = run_module("md4all.evaluate", *common, f"eval.corruptions.baseline={first}",
                     f"hydra.run.dir={second}", cwd=trained_run.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    summary = json.loads((second / "corruptions.json").read_text())["summary"]
    assert summary["mCE"] == pytest.approx(100.0)


def test_evaluate_temporal_writes_per_frame_and_fused(trained_run: Path, tiny_world: Path) -> None:
    eval_dir = trained_run.parent / "evaluate-temporal"
    out = run_module("md4all.evaluate", f"checkpoint={trained_run}", "dataset=synthetic", *FAST,
                     f"paths.data_dir={tiny_world.parents[1]}", "split=val", "eval.temporal=true",
                     "eval.flip=false", "eval.print_modes=[raw,med]",
                     f"hydra.run.dir={eval_dir}", cwd=trained_run.parent)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    results = json.loads((eval_dir / "temporal.json").read_text())
    for name in ("per-frame", "fused"):
        for group in ("day-clear", "night", "day-rain", "night-rain"):
            assert results[name][f"{group}/pairs"] > 0
            assert 0.0 <= results[name][f"{group}/tce"] < 10.0
            # the tiny world's previous frames are sweeps (key_stride 2), as in nuScenes: no
            # dense GT for them, so no floor or flicker
            assert results[name][f"{group}/gt_pairs"] == 0
            assert f"{group}/flicker" not in results[name]
        assert results[name]["fps"] > 0
    table = (eval_dir / "temporal.md").read_text()
    assert "| night | fused |" in table and "TCE ratio" in table
