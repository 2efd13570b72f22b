"""Evaluation entry point: ``python -m md4all.evaluate checkpoint=PATH dataset=synthetic``.

Rebuilds the networks stored in the checkpoint, evaluates the chosen split (``split=val`` or
``test``) per condition, writes ``metrics.json`` and ``metrics.csv`` into the run folder and
prints Markdown tables (metric depth and per-image median-scaled).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig
from torch.utils.data import Dataset

from md4all.config import conf_dir
from md4all.data import keys
from md4all.data.conditions import EVAL_GROUPS, groups_of
from md4all.eval.reference import best_constant_depth
from md4all.eval.results import metrics_table, write_metrics
from md4all.methods.build import load_module
from md4all.runs import claim_run_dir

log = logging.getLogger(__name__)


def constant_depth_table(dataset: Dataset, min_depth: float, max_depth: float) -> str:
    """Markdown table of the best constant depth and its abs_rel per evaluation group."""
    per_group: dict[str, list] = {}
    for item in dataset:
        for group in groups_of(item[keys.CONDITION]):
            per_group.setdefault(group, []).append(item[keys.DEPTH_GT])
    lines = ["| group | images | constant (m) | abs_rel |", "|---|---:|---:|---:|"]
    for group in EVAL_GROUPS:
        if group in per_group:
            depth, abs_rel = best_constant_depth(per_group[group], min_depth, max_depth)
            lines.append(f"| {group} | {len(per_group[group])} | {depth:.2f} | {abs_rel:.3f} |")
    return "\n".join(lines)


def evaluate(cfg: DictConfig) -> dict[str, float]:
    """Evaluate ``cfg.checkpoint`` on ``cfg.split`` of ``cfg.dataset``; returns the metrics."""
    if cfg.split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {cfg.split!r}")
    run_dir = claim_run_dir(Path(cfg.paths.run_dir), cfg)
    module = load_module(
        cfg.checkpoint,
        eval_min_depth=cfg.dataset.eval.min_depth,
        eval_max_depth=cfg.dataset.eval.max_depth,
    )
    datamodule = instantiate(cfg.dataset.datamodule)
    datamodule.prepare_data()
    loader = datamodule.val_dataloader() if cfg.split == "val" else datamodule.test_dataloader()
    trainer = instantiate(cfg.trainer, logger=False, callbacks=[])
    trainer.test(module, dataloaders=loader, verbose=False)
    results = module.test_results
    json_path, _ = write_metrics(run_dir, results)
    print(f"\n## {cfg.dataset.name} {cfg.split}: metric depth\n")
    print(metrics_table(results))
    print(f"\n## {cfg.dataset.name} {cfg.split}: per-image median scaling\n")
    print(metrics_table(results, suffix="_med"))
    if cfg.get("reference_constant"):
        print(f"\n## best single constant depth per condition ({cfg.split})\n")
        print(constant_depth_table(datamodule.dataset(cfg.split), cfg.dataset.eval.min_depth,
                                   cfg.dataset.eval.max_depth))
    print(f"\nwritten: {json_path} (+ metrics.csv)")
    return results


@hydra.main(version_base="1.3", config_path=str(conf_dir()), config_name="evaluate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point (also ``md4all-evaluate``)."""
    evaluate(cfg)


if __name__ == "__main__":
    main()
