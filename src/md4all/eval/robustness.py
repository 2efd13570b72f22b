"""The corruption benchmark for any dataset: a checkpoint on the clean split and on each
corruption at each severity (``md4all.evaluate eval.corruptions.names=all``).

Every key frame is corrupted at its original resolution before the evaluation resize, seeded
per (frame, corruption, severity) (:func:`md4all.eval.corruptions.corruption_seed`) and stored
as 8 bits, as the benchmark's PNGs are. The scores are RoboDepth's (KITTI-C): the depth
estimation error ``DEE = (AbsRel - δ1 + 1) / 2`` per pass; per corruption the corruption error
``CE = sum_s DEE(model) / sum_s DEE(baseline)`` (a baseline's results given) and the resilience
rate ``RR = sum_s (1 - DEE) / (S (1 - DEE_clean))``; ``mCE`` and ``mRR`` their means over the
corruptions, in percent.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, Subset
from tqdm import tqdm

from md4all.data import keys
from md4all.eval.corruptions import CORRUPTIONS, corrupt, corruption_seed
from md4all.eval.metrics import DepthMetrics
from md4all.io import write_bytes_atomic

#: The benchmark's order (RoboDepth's KITTI-C table).
BENCHMARK_ORDER = ("brightness", "dark", "fog", "frost", "snow", "contrast", "defocus_blur",
                   "glass_blur", "motion_blur", "zoom_blur", "elastic_transform", "color_quant",
                   "gaussian_noise", "impulse_noise", "shot_noise", "iso_noise", "pixelate",
                   "jpeg_compression")
SEVERITIES = (1, 2, 3, 4, 5)


@dataclass(frozen=True)
class CorruptionOptions:
    """What ``eval.corruptions`` evaluates.

    Attributes:
        names: corruptions (``("all",)``: the benchmark's 18).
        severities: levels 1-5.
        frames: evenly spaced key frames of the split per pass (None: all).
        condition: only frames of this condition label (None: all), e.g. ``day-clear`` on a
            dataset with adverse conditions: the benchmark corrupts clean images.
        median_scaling: score per-image median-scaled depth (self-supervised rows without
            metric scale).
        seed: the base of every frame's seed.
    """

    names: tuple[str, ...] = ("all",)
    severities: tuple[int, ...] = SEVERITIES
    frames: int | None = None
    condition: str | None = None
    median_scaling: bool = False
    seed: int = 0

    def corruption_names(self) -> tuple[str, ...]:
        names = BENCHMARK_ORDER if tuple(self.names) == ("all",) else tuple(self.names)
        unknown = [n for n in names if n not in CORRUPTIONS]
        if unknown:
            raise ValueError(f"eval.corruptions.names: unknown {unknown}; choose from "
                             f"{list(BENCHMARK_ORDER)} or [all]")
        bad = [s for s in self.severities if s not in SEVERITIES]
        if bad:
            raise ValueError(f"eval.corruptions.severities: {bad} are not levels 1-5")
        return names


class CorruptingTransform:
    """``transform(item)`` with the key frame corrupted first (original resolution, 8 bits)."""

    def __init__(self, transform: Any, name: str, severity: int, seed: int = 0) -> None:
        self.transform, self.name, self.severity, self.seed = transform, name, severity, seed

    def __call__(self, item: dict) -> dict:
        image = item[keys.IMAGE][0]
        if image.dtype != np.uint8 or image.ndim != 3:
            raise ValueError(f"{item[keys.FILENAME][0]}: the reader's key frame must be uint8 "
                             f"[H,W,3], got {image.dtype} {list(image.shape)}")
        seed = corruption_seed(item[keys.FILENAME][0], self.name, self.severity, self.seed)
        corrupted = corrupt(image / 255.0, self.name, self.severity, seed)
        frames = dict(item[keys.IMAGE])
        frames[0] = np.clip(np.rint(corrupted * 255.0), 0, 255).astype(np.uint8)
        return self.transform({**item, keys.IMAGE: frames})


def frame_subset(conditions: Sequence[str], frames: int | None, condition: str | None
                 ) -> list[int]:
    """Indices of the evaluated frames: those of ``condition`` (all if None), ``frames`` of
    them evenly spaced (all if None)."""
    indices = [i for i, c in enumerate(conditions) if condition is None or c == condition]
    if not indices:
        raise ValueError(f"eval.corruptions.condition={condition!r}: no frame of that condition "
                         f"(the split has {sorted(set(conditions))})")
    if frames is None or frames >= len(indices):
        return indices
    picks = np.linspace(0, len(indices) - 1, frames).round().astype(int)
    return [indices[i] for i in picks]


def depth_error(metrics: Mapping[str, float]) -> float:
    """RoboDepth's DEE = (AbsRel - δ1 + 1) / 2 (δ1 a fraction)."""
    return (metrics["abs_rel"] - metrics["a1"] + 1.0) / 2.0


@torch.inference_mode()
def score_pass(method: nn.Module, dataset: Dataset, min_depth: float, max_depth: float,
               median_scaling: bool, batch_size: int = 8) -> dict[str, float]:
    """AbsRel, δ1 ... and DEE of ``method.predict_depth`` over ``dataset`` (one pass)."""
    metrics = DepthMetrics(min_depth, max_depth, {"all": ""}, median_scaling=median_scaling)
    for batch in DataLoader(dataset, batch_size=batch_size, num_workers=0):
        depth = method.predict_depth(batch)
        metrics.update(depth, batch[keys.DEPTH_GT], list(batch[keys.CONDITION]))
    values = metrics.compute()
    suffix = "_med" if median_scaling else ""
    out = {name: values[f"all/{name}{suffix}"] for name in ("abs_rel", "sq_rel", "rmse", "a1")}
    out["dee"] = depth_error(out)
    out["frames"] = values["all/count"]
    return out


def evaluate_corruptions(method: nn.Module, factory: Any, transform: Any,
                         conditions: Sequence[str], options: CorruptionOptions,
                         min_depth: float, max_depth: float, progress: bool = True
                         ) -> dict[str, Any]:
    """The clean pass and one pass per (corruption, severity).

    Args:
        method: a trained method in eval mode (``predict_depth(batch)``).
        factory: the split's reader factory, ``factory(transform=...) -> Dataset``.
        transform: the evaluation transform (resize to the network size).
        conditions: the split's condition label per item (for ``options.condition``).

    Returns:
        ``{"clean": scores, "corrupted": {name: {severity: scores}}, "frames": n, ...}``.
    """
    names = options.corruption_names()
    indices = frame_subset(conditions, options.frames, options.condition)

    def scores(item_transform: Any) -> dict[str, float]:
        dataset = Subset(factory(transform=item_transform), indices)
        return score_pass(method, dataset, min_depth, max_depth, options.median_scaling)

    bar = tqdm(total=1 + len(names) * len(options.severities), desc="corruptions",
               unit="pass", disable=not progress)
    results: dict[str, Any] = {"clean": scores(transform), "corrupted": {},
                               "frames": len(indices), "condition": options.condition,
                               "median_scaling": options.median_scaling}
    bar.update()
    for name in names:
        results["corrupted"][name] = {}
        for severity in options.severities:
            bar.set_postfix_str(f"{name} {severity}")
            results["corrupted"][name][str(severity)] = scores(
                CorruptingTransform(transform, name, severity, options.seed))
            bar.update()
    bar.close()
    return results


def summarise(results: Mapping[str, Any], baseline: Mapping[str, Any] | None = None
              ) -> dict[str, Any]:
    """Per corruption: mean AbsRel and DEE over the severities, RR and (with ``baseline``,
    the same corruptions and severities) CE; ``mRR`` and ``mCE`` in percent."""
    clean_dee = results["clean"]["dee"]
    rows: dict[str, dict[str, float]] = {}
    for name, levels in results["corrupted"].items():
        dees = [levels[s]["dee"] for s in sorted(levels)]
        row = {"abs_rel": float(np.mean([levels[s]["abs_rel"] for s in levels])),
               "dee": float(np.mean(dees)),
               "rr": 100.0 * sum(1.0 - d for d in dees) / (len(dees) * (1.0 - clean_dee))}
        if baseline is not None:
            theirs = baseline["corrupted"].get(name)
            if theirs is None or sorted(theirs) != sorted(levels):
                raise ValueError(f"the baseline's results lack {name} at severities "
                                 f"{sorted(levels)}")
            row["ce"] = 100.0 * sum(dees) / sum(theirs[s]["dee"] for s in sorted(levels))
        rows[name] = row
    summary: dict[str, Any] = {"per_corruption": rows,
                               "mRR": float(np.mean([r["rr"] for r in rows.values()])),
                               "mean_abs_rel": float(np.mean([r["abs_rel"] for r in rows.values()])),
                               "clean_abs_rel": results["clean"]["abs_rel"]}
    if baseline is not None:
        summary["mCE"] = float(np.mean([r["ce"] for r in rows.values()]))
    return summary


def markdown_table(results: Mapping[str, Any], summary: Mapping[str, Any], title: str) -> str:
    """Per corruption: AbsRel per severity, its mean, DEE, RR (and CE); the summary line."""
    severities = sorted(next(iter(results["corrupted"].values())))
    with_ce = "mCE" in summary
    head = ["corruption", *(f"AbsRel s{s}" for s in severities), "AbsRel mean", "DEE", "RR %"]
    head += ["CE %"] if with_ce else []
    lines = [f"## {title}", "", f"clean: AbsRel {results['clean']['abs_rel']:.3f}, δ1 "
             f"{100 * results['clean']['a1']:.1f} %, DEE {results['clean']['dee']:.3f} "
             f"({results['frames']} frames a pass)", "",
             "| " + " | ".join(head) + " |", "|---" + "|---:" * (len(head) - 1) + "|"]
    for name, row in summary["per_corruption"].items():
        cells = [name, *(f"{results['corrupted'][name][s]['abs_rel']:.3f}" for s in severities),
                 f"{row['abs_rel']:.3f}", f"{row['dee']:.3f}", f"{row['rr']:.1f}"]
        cells += [f"{row['ce']:.1f}"] if with_ce else []
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"mean AbsRel over corruptions {summary['mean_abs_rel']:.3f}, "
              f"mRR {summary['mRR']:.1f} %"
              + (f", mCE {summary['mCE']:.1f} % (against the baseline)" if with_ce else "")]
    return "\n".join(lines) + "\n"


def latex_table(results: Mapping[str, Any], summary: Mapping[str, Any]) -> str:
    """One row: clean AbsRel, mCE (if any), mRR and the mean AbsRel per corruption."""
    names = list(summary["per_corruption"])
    columns = "l" + "r" * (3 + len(names))
    head = ["Clean", "mCE", "mRR", *(n.replace("_", r"\_") for n in names)]
    cells = [f"{results['clean']['abs_rel']:.3f}",
             f"{summary['mCE']:.2f}" if "mCE" in summary else "--", f"{summary['mRR']:.2f}"]
    cells += [f"{summary['per_corruption'][n]['abs_rel']:.3f}" for n in names]
    return (f"\\begin{{tabular}}{{{columns}}}\n\\toprule\nModel & " + " & ".join(head)
            + " \\\\\n\\midrule\nours & " + " & ".join(cells)
            + " \\\\\n\\bottomrule\n\\end{tabular}\n")


def severity_figure(results: Mapping[str, Any], path: Path) -> Path:
    """AbsRel against severity, one line per corruption, the clean AbsRel dashed (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(9, 5), dpi=110)
    for name, levels in results["corrupted"].items():
        severities = sorted(levels, key=int)
        axes.plot([int(s) for s in severities], [levels[s]["abs_rel"] for s in severities],
                  marker="o", label=name)
    axes.axhline(results["clean"]["abs_rel"], color="black", linestyle="--", label="clean")
    axes.set_xlabel("severity")
    axes.set_ylabel("AbsRel")
    axes.set_xticks(list(SEVERITIES))
    axes.legend(fontsize=7, ncol=3)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    plt.close(figure)
    return write_bytes_atomic(path, buffer.getvalue(), overwrite=False)


def write_corruption_report(run_dir: Path, results: Mapping[str, Any],
                            summary: Mapping[str, Any], title: str) -> list[Path]:
    """``corruptions.json`` / ``.md`` / ``.tex`` / ``.png`` in ``run_dir`` (never overwritten)."""
    payload = {"results": results, "summary": summary}
    written = [write_bytes_atomic(run_dir / "corruptions.json",
                                  (json.dumps(payload, indent=2) + "\n").encode(),
                                  overwrite=False),
               write_bytes_atomic(run_dir / "corruptions.md",
                                  markdown_table(results, summary, title).encode(),
                                  overwrite=False),
               write_bytes_atomic(run_dir / "corruptions.tex",
                                  latex_table(results, summary).encode(), overwrite=False)]
    written.append(severity_figure(results, run_dir / "corruptions.png"))
    return written


def load_results(path: str | Path) -> dict[str, Any]:
    """The ``results`` of a ``corruptions.json`` (a baseline for CE), or a clear error."""
    file = Path(path)
    if file.is_dir():
        file = file / "corruptions.json"
    try:
        return json.loads(file.read_text())["results"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
        raise ValueError(f"eval.corruptions.baseline={path}: not a corruptions.json written by "
                         f"md4all.evaluate ({error})") from error
