"""RobotCar through the real entry points: prepare (2 workers), baseline -> DD -> evaluate."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fixtures.robotcar import make_tiny_robotcar
from helpers import run_module

FAST = ["dataset.height=64", "dataset.width=128", "data.num_workers=0", "data.batch_size=2",
        "data.eval_batch_size=2", "trainer.enable_progress_bar=false",
        "trainer.log_every_n_steps=1"]
SMALL_NETS = "model/size@model=resnet18_synthetic"  # training only (evaluate: from the checkpoint)


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = make_tiny_robotcar(tmp_path_factory.mktemp("rc") / "robotcar").root
    out = run_module("md4all.data", "robotcar", "prepare", "--root", str(root), "--workers", "2",
                     cwd=root.parent)
    assert out.returncode == 0, out.stderr[-3000:]
    assert '"rgb_written": 22' in out.stdout
    return root


def test_prepare_cli_reports_a_missing_scene(tmp_path: Path) -> None:
    out = run_module("md4all.data", "robotcar", "prepare", "--root", str(tmp_path), cwd=tmp_path)
    assert out.returncode == 2
    assert f"missing scene folder {tmp_path}" in out.stderr


def test_train_dd_and_evaluate_day_and_night(prepared: Path) -> None:
    runs = prepared.parent / "runs"
    data = [f"dataset.root={prepared}", *FAST, SMALL_NETS, "trainer.max_steps=2",
            "trainer.val_check_interval=2"]
    base = run_module("md4all.train", "method=baseline", "dataset=robotcar", *data,
                      f"hydra.run.dir={runs / 'base'}", cwd=prepared.parent)
    assert base.returncode == 0, base.stdout[-2000:] + base.stderr[-3000:]
    dd = run_module("md4all.train", "method=dd", "dataset=robotcar", "mixing=night", *data,
                    f"teacher={runs / 'base'}", f"hydra.run.dir={runs / 'dd'}",
                    cwd=prepared.parent)
    assert dd.returncode == 0, dd.stdout[-2000:] + dd.stderr[-3000:]
    ev = run_module("md4all.evaluate", f"checkpoint={runs / 'dd'}", "dataset=robotcar",
                    f"dataset.root={prepared}", *FAST, "split=test", f"hydra.run.dir={runs / 'ev'}",
                    cwd=prepared.parent)
    assert ev.returncode == 0, ev.stdout[-2000:] + ev.stderr[-3000:]
    metrics = json.loads((runs / "ev" / "metrics.json").read_text())
    for group in ("day-clear", "night"):
        assert metrics[f"{group}/count"] == 2
        assert 0.0 < metrics[f"{group}/abs_rel"] < 10.0
