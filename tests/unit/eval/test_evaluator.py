"""Tests for md4all.eval.evaluator and md4all.evaluate: the Lightning evaluation pass of a
method's predict_depth and flip post-processing, and the metrics.json of ``md4all.evaluate``."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import pytest
import torch
from hydra import compose, initialize_config_dir
from torch import nn
from torch.utils.data import DataLoader

from fixtures.known_methods import KnownDepth, position_depth
from md4all.config import conf_dir
from md4all.data import keys
from md4all.eval.evaluator import ProtocolEvaluator
from md4all.eval.metrics import MODES, ProtocolMetrics, flip_post_process
from md4all.evaluate import evaluate, evaluation_caps
from md4all.methods.build import build_module


def _compose(name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(name, overrides=["paths.root_dir=/tmp", "paths.run_dir=/tmp/x",
                                        *overrides])


def test_supervised_config_fuses_by_mean_and_trains_without_a_gt_cap() -> None:
    cfg = _compose("train", "dataset=synthetic", "ablation=sup_all")
    assert cfg.method.pp_fusion == "mean" and cfg.method.loss.max_depth is None
    official = _compose("train", "dataset=synthetic", "ablation=sup_all", "profile=official")
    assert official.method.pp_fusion == "ramp"


def test_a_module_without_predict_depth_is_refused() -> None:
    with pytest.raises(TypeError, match="predict_depth"):
        ProtocolEvaluator(nn.Identity(), caps=(80,))


@pytest.mark.parametrize("fusion", ["ramp", "mean"])
def test_protocol_evaluator_through_trainer(fusion: str) -> None:
    """Raw and pp metrics of every mode and cap equal those of the method's own predict_depth and
    flip_post_processed_depth, fused as its pp_fusion says."""
    gen = torch.Generator().manual_seed(3)
    items = []
    for condition in ["day-clear", "night-rain", "day-rain", "night-clear"]:
        gt = torch.rand(1, 8, 12, generator=gen) * 70 + 1
        gt[:, :2] = 0.0
        items.append({keys.IMAGE: {0: torch.rand(3, 4, 6, generator=gen)},
                      keys.CONDITION: condition, keys.DEPTH_GT: gt})
    loader = DataLoader(items, batch_size=2)
    method = KnownDepth(position_depth, pp_fusion=fusion)
    evaluator = ProtocolEvaluator(method, caps=(40, 80))
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False, enable_checkpointing=False)
    trainer.test(evaluator, dataloaders=loader, verbose=False)
    reference = ProtocolMetrics(caps=(40, 80))
    for batch in loader:
        depth = position_depth(batch[keys.IMAGE][0])
        mirrored = position_depth(batch[keys.IMAGE][0]).flip(-1)
        depth_pp = (0.5 * (depth + mirrored) if fusion == "mean"
                    else 1.0 / flip_post_process(1.0 / depth, 1.0 / mirrored))
        reference.update(depth, batch[keys.DEPTH_GT], batch[keys.CONDITION], depth_pp=depth_pp)
    expected = reference.compute()
    assert evaluator.results.keys() == expected.keys()
    for key, value in expected.items():
        assert evaluator.results[key] == pytest.approx(value, rel=1e-12), key
    assert evaluator.results["pp/40m/all/abs_rel"] != evaluator.results["raw/40m/all/abs_rel"]


def test_evaluation_caps() -> None:
    assert evaluation_caps([80, 40, 60], 50.0) == [40.0, 50.0, 60.0, 80.0]
    assert evaluation_caps(None, 80.0) == [80.0]
    with pytest.raises(ValueError, match="eval.caps"):
        evaluation_caps([0, 40], 80.0)


@pytest.fixture(scope="module")
def untrained_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint of an untrained small baseline in md4all.train's format."""
    cfg = _compose("train", "dataset=synthetic", "model.encoder.weights=null")
    torch.manual_seed(0)
    module = build_module(cfg.model, cfg.method)
    path = tmp_path_factory.mktemp("ckpt") / "untrained.ckpt"
    torch.save({"state_dict": module.state_dict(),
                "hyper_parameters": {"build_config": module.hparams["build_config"]}}, path)
    return path


def test_evaluate_writes_every_mode_cap_and_condition(
        untrained_checkpoint: Path, tiny_world: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "eval"
    cfg = _compose("evaluate", "dataset=synthetic", "dataset.world.preset=tiny",
                   f"paths.data_dir={tiny_world.parents[1]}", f"paths.run_dir={run_dir}",
                   f"checkpoint={untrained_checkpoint}", "data.num_workers=0",
                   "trainer.enable_progress_bar=false", "eval.caps=[40,60]", "split=test")
    results = evaluate(cfg)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics == pytest.approx(results)
    for mode in MODES:
        for cap in ("40m", "60m", "80m"):  # 80: the dataset's own cap, always evaluated
            assert f"{mode}/{cap}/skipped" in metrics
            for group in ("day-clear", "night", "day-rain", "night-rain", "all"):
                for name in ("count", "abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
                    assert f"{mode}/{cap}/{group}/{name}" in metrics
    # the short keys training logs: raw and med at the dataset cap
    assert metrics["night/abs_rel"] == metrics["raw/80m/night/abs_rel"]
    assert metrics["night/abs_rel_med"] == metrics["med/80m/night/abs_rel"]
    assert metrics["skipped"] == metrics["raw/80m/skipped"]
    assert metrics["raw/40m/all/abs_rel"] != metrics["raw/80m/all/abs_rel"]
    out = capsys.readouterr().out
    assert "GT up to 40m" in out and "| night-rain | pp_med |" in out
    assert (run_dir / "metrics.md").read_text().strip() in out
    csv_lines = (run_dir / "metrics.csv").read_text().splitlines()
    assert csv_lines[0].startswith("mode,cap_m,group,count,abs_rel")
    assert len(csv_lines) == 1 + 4 * 3 * 5


def test_evaluate_rejects_bad_keys(untrained_checkpoint: Path, tmp_path: Path) -> None:
    cfg = _compose("evaluate", "dataset=synthetic", f"checkpoint={untrained_checkpoint}",
                   f"paths.run_dir={tmp_path / 'e'}", "eval.print_modes=[raw,gt]")
    with pytest.raises(ValueError, match="eval.print_modes"):
        evaluate(cfg)
    assert not (tmp_path / "e").exists()  # failed before any work


def test_evaluate_reads_last_ckpt_unless_best_is_asked_and_records_it(
        untrained_checkpoint: Path, tiny_world: Path, tmp_path: Path) -> None:
    """A run folder's ``last.ckpt`` by default (not the best-on-val one); ``checkpoint.json``
    says which file, choice, epoch and step each evaluation read."""
    folder = tmp_path / "run" / "checkpoints"
    folder.mkdir(parents=True)
    state = torch.load(untrained_checkpoint, weights_only=True)
    best = folder / "best-step=10.ckpt"
    torch.save({**state, "epoch": 1, "global_step": 10}, best)
    shifted = {k: v * 1.5 if v.is_floating_point() else v for k, v in state["state_dict"].items()}
    callbacks = {"ModelCheckpoint{'monitor': 'val/day-clear/abs_rel'}":
                 {"best_model_path": str(best)}}
    torch.save({**state, "state_dict": shifted, "epoch": 5, "global_step": 60,
                "callbacks": callbacks}, folder / "last.ckpt")
    results = {}
    for choice in ("last", "best"):
        run_dir = tmp_path / f"eval-{choice}"
        cfg = _compose("evaluate", "dataset=synthetic", "dataset.world.preset=tiny",
                       f"paths.data_dir={tiny_world.parents[1]}", f"paths.run_dir={run_dir}",
                       f"checkpoint={folder.parent}", "data.num_workers=0",
                       "trainer.enable_progress_bar=false", "eval.flip=false",
                       "eval.print_modes=[raw]", *([f"eval.checkpoint={choice}"]
                                                   if choice == "best" else []))
        results[choice] = evaluate(cfg)["all/abs_rel"]
        record = json.loads((run_dir / "checkpoint.json").read_text())
        expected = {"last": (folder / "last.ckpt", 5, 60), "best": (best, 1, 10)}[choice]
        assert (Path(record["path"]), record["epoch"], record["global_step"]) == \
            (expected[0].resolve(), expected[1], expected[2])
        assert record["choice"] == choice
    assert results["last"] != results["best"]
    cfg = _compose("evaluate", "dataset=synthetic", f"checkpoint={folder.parent}",
                   f"paths.run_dir={tmp_path / 'e'}", "eval.checkpoint=newest")
    with pytest.raises(ValueError, match="eval.checkpoint must be one of"):
        evaluate(cfg)
