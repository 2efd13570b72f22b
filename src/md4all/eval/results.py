"""Result files and paper-style tables from the flat dict of :class:`DepthMetrics`.

Keys look like ``"night/abs_rel"``, ``"night/abs_rel_med"``, ``"night/count"`` and ``"skipped"``.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from md4all.data.io import write_bytes_atomic
from md4all.eval.metrics import MEDIAN_SUFFIX, METRIC_NAMES

GROUP_ORDER = ("day-clear", "night", "day-rain", "night-rain", "all")
PERCENT_METRICS = frozenset({"a1", "a2", "a3"})
_HEADERS = {
    "abs_rel": "AbsRel",
    "sq_rel": "SqRel",
    "rmse": "RMSE",
    "rmse_log": "RMSElog",
    "a1": "δ1 (%)",
    "a2": "δ2 (%)",
    "a3": "δ3 (%)",
}


def groups_in(metrics: Mapping[str, float]) -> list[str]:
    """Groups that have a ``{group}/count`` key: :data:`GROUP_ORDER` first, others after."""
    present = [key[: -len("/count")] for key in metrics if key.endswith("/count")]
    known = [g for g in GROUP_ORDER if g in present]
    return known + [g for g in present if g not in GROUP_ORDER]


def _lookup(metrics: Mapping[str, float], key: str) -> float:
    try:
        return metrics[key]
    except KeyError:
        raise KeyError(f"metric {key!r} missing; available keys: {sorted(metrics)}") from None


def _format(name: str, value: float) -> str:
    return f"{100.0 * value:.1f}" if name in PERCENT_METRICS else f"{value:.3f}"


def metrics_table(
    metrics: Mapping[str, float],
    groups: Sequence[str] | None = None,
    metric_names: Sequence[str] = METRIC_NAMES,
    suffix: str = "",
) -> str:
    """A Markdown table, one row per group, columns count + metrics.

    Errors (abs_rel, sq_rel, rmse, rmse_log) get 3 decimals; a1..a3 are printed as percentages
    with 1 decimal, as in the paper (headers ``δ1 (%)`` ...).

    Args:
        metrics: flat dict as returned by ``DepthMetrics.compute``.
        groups: rows in this order; every one must be present. ``None``: all groups present,
            ordered day-clear, night, day-rain, night-rain, all (then any others).
        metric_names: columns, looked up as ``{group}/{name}{suffix}``.
        suffix: ``""`` for raw metrics, ``"_med"`` for median-scaled ones.

    Raises:
        KeyError: a requested group or metric is missing (names the key).
        ValueError: no group to print.
    """
    rows = list(groups) if groups is not None else groups_in(metrics)
    if not rows:
        raise ValueError(f"no evaluation group in metrics (keys: {sorted(metrics)})")
    header = ["group", "count"] + [_HEADERS.get(n, n) + suffix for n in metric_names]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "---|" + "---:|" * (len(header) - 1),
    ]
    for group in rows:
        cells = [group, str(int(_lookup(metrics, f"{group}/count")))]
        cells += [_format(n, _lookup(metrics, f"{group}/{n}{suffix}")) for n in metric_names]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def comparison_table(
    runs: Mapping[str, Mapping[str, float]],
    groups: Sequence[str] = ("day-clear", "night", "day-rain", "night-rain"),
    metric_names: Sequence[str] = ("abs_rel", "rmse", "a1"),
    suffix: str = "",
) -> str:
    """A Markdown table with one row per run and ``metric_names`` per condition group.

    Args:
        runs: run name -> flat metrics (``DepthMetrics.compute`` / ``metrics.json``).
        groups: column groups; a group missing from a run prints ``–``.
        metric_names: metrics shown per group (a1..a3 as percentages).
        suffix: ``""`` for metric depth, ``"_med"`` for median-scaled.
    """
    header = ["method"] + [f"{g} {_HEADERS.get(n, n)}" for g in groups for n in metric_names]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    for name, metrics in runs.items():
        cells = [name]
        for group in groups:
            for metric in metric_names:
                value = metrics.get(f"{group}/{metric}{suffix}")
                cells.append("–" if value is None else _format(metric, value))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _csv_columns(metrics: Mapping[str, float], groups: Sequence[str]) -> list[str]:
    names = {key.split("/", 1)[1] for key in metrics if key.split("/", 1)[0] in groups}
    canonical = ["count", *METRIC_NAMES, *(n + MEDIAN_SUFFIX for n in METRIC_NAMES)]
    return [c for c in canonical if c in names] + sorted(names - set(canonical))


def metrics_csv(metrics: Mapping[str, float]) -> str:
    """CSV text: a ``group`` column, then count, the raw metrics and the ``_med`` ones."""
    groups = groups_in(metrics)
    columns = _csv_columns(metrics, groups)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["group", *columns])
    for group in groups:
        writer.writerow([group, *(metrics.get(f"{group}/{c}", "") for c in columns)])
    return buffer.getvalue()


def write_metrics(
    run_dir: Path, metrics: Mapping[str, float], *, overwrite: bool = False
) -> tuple[Path, Path]:
    """Write ``metrics.json`` (the flat dict, sorted keys) and ``metrics.csv`` into ``run_dir``.

    Both files are checked before either is written, and each is written atomically.

    Returns:
        ``(json_path, csv_path)``.

    Raises:
        FileExistsError: a target exists and ``overwrite`` is False (names the file).
        ValueError: a value is NaN or infinite (not valid JSON).
    """
    run_dir = Path(run_dir)
    json_path, csv_path = run_dir / "metrics.json", run_dir / "metrics.csv"
    if not overwrite:
        for path in (json_path, csv_path):
            if path.exists():
                raise FileExistsError(
                    f"{path} exists; refusing to overwrite results (pass overwrite=True)"
                )
    flat = {key: float(value) for key, value in metrics.items()}
    text = json.dumps(flat, sort_keys=True, indent=2, allow_nan=False) + "\n"
    write_bytes_atomic(json_path, text.encode(), overwrite=overwrite)
    write_bytes_atomic(csv_path, metrics_csv(flat).encode(), overwrite=overwrite)
    return json_path, csv_path
