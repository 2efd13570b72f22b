"""Depth error at the planted rain-LiDAR artifacts of the synthetic world (entry point).

``python -m md4all.evaluate_artifacts checkpoint=PATH dataset=synthetic split=test`` (the options
of ``md4all.evaluate``). Loads the checkpoint, evaluates it with
:func:`md4all.eval.artifacts.evaluate_artifacts` (the regions and metrics are described there),
prints the table and writes ``<run dir>/artifacts.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig

from md4all.cli import hydra_entry_point
from md4all.eval.artifacts import (
    RESULTS_FILE,
    artifact_report,
    evaluate_artifacts,
    module_predictor,
)
from md4all.io import write_bytes_atomic
from md4all.methods.build import load_module
from md4all.runs import claim_run_dir, resolve_device


def run(cfg: DictConfig) -> dict[str, float]:
    """Evaluate ``cfg.checkpoint`` on the rain frames of ``cfg.split``; writes artifacts.json."""
    if cfg.split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {cfg.split!r}")
    module = load_module(cfg.checkpoint, cfg.eval.checkpoint,
                         eval_min_depth=cfg.dataset.eval.min_depth,
                         eval_max_depth=cfg.dataset.eval.max_depth)
    run_dir = claim_run_dir(Path(cfg.paths.run_dir), cfg)  # once the checkpoint loaded safely
    device = resolve_device("auto")
    module = module.to(device).eval()
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    dataset = datamodule.dataset(cfg.split)
    results = evaluate_artifacts(module_predictor(module), dataset, cfg.dataset.eval.min_depth,
                                 cfg.dataset.eval.max_depth, device=device)
    path = run_dir / RESULTS_FILE
    text = json.dumps(results, indent=1, sort_keys=True)
    write_bytes_atomic(path, text.encode("utf-8"), overwrite=False)
    print(f"\n## {cfg.dataset.name} {cfg.split}: rain frames, planted LiDAR artifacts\n")
    print(artifact_report(results))
    print(f"written: {path}")
    return results


@hydra_entry_point("md4all.evaluate_artifacts", "evaluate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point (same options as ``md4all.evaluate``)."""
    run(cfg)


if __name__ == "__main__":
    sys.exit(main())
