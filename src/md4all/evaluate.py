"""Evaluation entry point: ``python -m md4all.evaluate checkpoint=PATH dataset=synthetic``.

Rebuilds the networks stored in the checkpoint and evaluates the chosen split (``split=val`` or
``test``) under the full protocol of spec §10: the depth caps ``eval.caps`` (e.g.
``eval.caps=[40,50,60,80]``) in one pass, the modes raw / pp (flip post-processed) / med
(per-image median scaling) / pp_med, per condition group, per-image means; images without a
valid GT pixel under a cap are skipped and counted. Writes ``metrics.json`` (keys
``{mode}/{cap}m/{group}/{metric}``, ``.../count``, ``{mode}/{cap}m/skipped``, plus the short
``{group}/{metric}`` / ``{group}/{metric}_med`` keys of the dataset cap), ``metrics.csv`` and
``metrics.md`` into the run folder, and prints the Markdown tables.

``eval.temporal=true`` also streams the split's frame sequences through the pose-guided fusion
of :mod:`md4all.temporal` and writes ``temporal.json`` / ``temporal.md``: per-frame and fused
depth side by side, with the temporal consistency error and the flicker of
:mod:`md4all.eval.sequences` (the pose net: ``eval.pose_checkpoint``, else the checkpoint's own,
else its DD teacher's).
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torch.utils.data import Dataset

from md4all.checkpoint_io import validate_checkpoint
from md4all.cli import hydra_entry_point
from md4all.data import keys
from md4all.data.conditions import EVAL_GROUPS, groups_of
from md4all.data.transforms import SampleTransform
from md4all.eval.evaluator import ProtocolEvaluator
from md4all.eval.metrics import MODES, cap_name
from md4all.eval.reference import best_constant_depth
from md4all.eval.results import CHECKPOINT_RECORD, headline_keys, protocol_table, write_metrics
from md4all.eval.robustness import (
    CorruptionOptions,
    evaluate_corruptions,
    load_results,
    markdown_table,
    summarise,
    write_corruption_report,
)
from md4all.eval.sequences import evaluate_sequences, temporal_table, write_temporal
from md4all.io import write_bytes_atomic
from md4all.methods.build import CHECKPOINT_CHOICES, load_module, pose_net_of, resolve_checkpoint
from md4all.runs import claim_run_dir, is_launched_rank
from md4all.temporal import FusionOptions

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


def evaluation_caps(caps: Sequence[float] | None, dataset_cap: float) -> list[float]:
    """The caps to evaluate: ``caps`` plus the dataset's own cap, ascending, without repeats.

    Raises:
        ValueError: a cap is not a positive number (names ``eval.caps``).
    """
    values = [float(dataset_cap)]
    for cap in caps or []:
        if isinstance(cap, bool) or not isinstance(cap, int | float) or cap <= 0:
            raise ValueError(f"eval.caps must be positive numbers of metres, got {list(caps)}")
        values.append(float(cap))
    return sorted(set(values))


def write_checkpoint_record(run_dir: Path, checkpoint: Path, choice: str) -> Path:
    """``checkpoint.json``: which checkpoint was evaluated (file, choice, epoch, step)."""
    state = validate_checkpoint(checkpoint, "checkpoint")
    record = {"path": str(Path(checkpoint).resolve()), "choice": choice,
              "epoch": state.get("epoch"), "global_step": state.get("global_step")}
    path = run_dir / CHECKPOINT_RECORD
    write_bytes_atomic(path, (json.dumps(record, indent=2) + "\n").encode(), overwrite=False)
    return path


def check_eval_config(cfg: DictConfig) -> None:
    """Fail before any work on a bad split or ``eval`` key (names the key)."""
    if cfg.eval.checkpoint not in CHECKPOINT_CHOICES:
        raise ValueError(f"eval.checkpoint must be one of {CHECKPOINT_CHOICES}, "
                         f"got {cfg.eval.checkpoint!r}")
    if cfg.split not in ("val", "test"):
        raise ValueError(f"split must be 'val' or 'test', got {cfg.split!r}")
    unknown = [m for m in cfg.eval.print_modes if m not in MODES]
    if unknown:
        raise ValueError(f"eval.print_modes: unknown mode(s) {unknown}; choose from {MODES}")
    if not cfg.eval.flip and any(m.startswith("pp") for m in cfg.eval.print_modes):
        raise ValueError("eval.print_modes names pp modes but eval.flip=false computes none")


def evaluate(cfg: DictConfig) -> dict[str, float]:
    """Evaluate ``cfg.checkpoint`` on ``cfg.split`` of ``cfg.dataset``; returns the metrics."""
    check_eval_config(cfg)
    dataset_cap = float(cfg.dataset.eval.max_depth)
    min_depth = float(cfg.dataset.eval.min_depth)
    caps = evaluation_caps(OmegaConf.to_container(cfg.eval.caps) if cfg.eval.caps else None,
                           dataset_cap)
    # The method's own clamp / sample pictures use the widest cap; the metrics clamp per cap.
    overrides = {"eval_min_depth": min_depth, "eval_max_depth": caps[-1]}
    if cfg.eval.normalization:
        overrides["eval_normalization"] = OmegaConf.to_container(cfg.eval.normalization,
                                                                 resolve=True)
    checkpoint = resolve_checkpoint(cfg.checkpoint, cfg.eval.checkpoint)
    module = load_module(checkpoint, **overrides)
    # eval.temporal: its options and pose net are checked before the protocol pass runs
    temporal = temporal_setup(cfg, module) if cfg.eval.get("temporal") else None
    corruption = corruption_setup(cfg)
    run_dir = Path(cfg.paths.run_dir)  # claimed once the checkpoint has loaded safely
    if not is_launched_rank():  # with trainer=ddp, rank 0 claims the folder and writes results
        run_dir = claim_run_dir(run_dir, cfg)
        write_checkpoint_record(run_dir, checkpoint, cfg.eval.checkpoint)
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    loader = datamodule.val_dataloader() if cfg.split == "val" else datamodule.test_dataloader()
    evaluator = ProtocolEvaluator(module, caps=caps, min_depth=min_depth, flip=cfg.eval.flip)
    trainer = instantiate(cfg.trainer, logger=False, callbacks=[])
    trainer.test(evaluator, dataloaders=loader, verbose=False)
    results = {**headline_keys(evaluator.results, dataset_cap), **evaluator.results}
    if not trainer.is_global_zero:  # metrics are reduced over ranks: rank 0 reports them
        return results
    json_path, _ = write_metrics(run_dir, results)
    modes = [m for m in cfg.eval.print_modes if cfg.eval.flip or not m.startswith("pp")]
    sections = []
    for cap in caps:
        title = f"## {cfg.dataset.name} {cfg.split}, GT up to {cap_name(cap)}"
        sections.append(f"{title}\n\n{protocol_table(results, cap, modes=modes)}")
    report = "\n".join(sections)
    write_bytes_atomic(run_dir / "metrics.md", report.encode(), overwrite=False)
    print("\n" + report)
    if cfg.get("reference_constant"):
        print(f"\n## best single constant depth per condition ({cfg.split})\n")
        print(constant_depth_table(datamodule.dataset(cfg.split), min_depth, dataset_cap))
    print(f"\nwritten: {json_path} (+ metrics.csv, metrics.md)")
    if temporal is not None:
        evaluate_temporal(cfg, module, *temporal, run_dir)
    if corruption is not None:
        evaluate_robustness(cfg, module, datamodule, *corruption, run_dir)
    return results


def corruption_setup(cfg: DictConfig) -> tuple[CorruptionOptions, dict | None] | None:
    """``eval.corruptions``' options and baseline results (checked before any pass), or None."""
    node = cfg.eval.get("corruptions")
    if node is None or node.get("names") is None:
        return None
    values = OmegaConf.to_container(node, resolve=True)
    baseline = values.pop("baseline", None)
    names = values.pop("names")
    try:
        options = CorruptionOptions(names=tuple([names] if isinstance(names, str) else names),
                                    severities=tuple(values.pop("severities")), **values)
        options.corruption_names()
    except (TypeError, ValueError) as error:
        raise ValueError(f"eval.corruptions: {error}") from error
    return options, (load_results(baseline) if baseline else None)


def evaluate_robustness(cfg: DictConfig, module: nn.Module, datamodule: Any,
                        options: CorruptionOptions, baseline: dict | None, run_dir: Path) -> dict:
    """``eval.corruptions``: the split clean and corrupted; writes corruptions.json/md/tex/png."""
    factory = datamodule.factories[cfg.split]
    conditions = datamodule.dataset(cfg.split).conditions_of_items()
    module.to(device="cpu").eval()
    results = evaluate_corruptions(module, factory, SampleTransform(datamodule.height,
                                                                    datamodule.width),
                                   conditions, options, float(cfg.dataset.eval.min_depth),
                                   float(cfg.dataset.eval.max_depth))
    summary = summarise(results, baseline)
    title = (f"{cfg.dataset.name} {cfg.split}: corruptions"
             + (f" ({options.condition} frames)" if options.condition else ""))
    written = write_corruption_report(run_dir, results, summary, title)
    print("\n" + markdown_table(results, summary, title) + f"written: {written[0]} (+ .md, .tex, .png)")
    return summary


def temporal_setup(cfg: DictConfig, module: nn.Module) -> tuple[nn.Module, FusionOptions]:
    """``eval.temporal``'s pose net and fusion options, or a clear error naming the key."""
    pose_net = pose_net_of(module, cfg.eval.get("pose_checkpoint"), "eval.pose_checkpoint")
    try:
        fusion = FusionOptions(**OmegaConf.to_container(cfg.eval.fusion, resolve=True))
    except (TypeError, ValueError) as error:
        raise ValueError(f"eval.fusion: {error}") from error
    return pose_net, fusion


def evaluate_temporal(cfg: DictConfig, module: nn.Module, pose_net: nn.Module,
                      fusion: FusionOptions, run_dir: Path) -> dict:
    """``eval.temporal``: per-frame vs fused depth over the split's sequences; writes
    ``temporal.json`` / ``temporal.md`` and returns the results. The pass streams one frame at
    a time on the CPU (channels_last, as ``md4all.predict`` runs the nets there)."""
    data = cfg.data.copy()
    data[cfg.split].frame_ids = [0, -1]
    datamodule = instantiate(data)
    datamodule.prepare_data()
    module.to(device="cpu", memory_format=torch.channels_last)
    pose_net.to(device="cpu", memory_format=torch.channels_last)
    results = evaluate_sequences(module.eval(), pose_net, datamodule.dataset(cfg.split), fusion,
                                 min_depth=float(cfg.dataset.eval.min_depth),
                                 max_depth=float(cfg.dataset.eval.max_depth))
    title = (f"## {cfg.dataset.name} {cfg.split}: per-frame vs fused depth "
             f"(prior_weight {fusion.prior_weight}, depth_tolerance {fusion.depth_tolerance}, "
             f"photo_tolerance {fusion.photo_tolerance})")
    json_path, _ = write_temporal(run_dir, results, title)
    print(f"\n{title}\n\n{temporal_table(results)}\nwritten: {json_path} (+ temporal.md)")
    return results


@hydra_entry_point("md4all.evaluate", "evaluate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point (also ``md4all-evaluate``)."""
    evaluate(cfg)


if __name__ == "__main__":
    sys.exit(main())
