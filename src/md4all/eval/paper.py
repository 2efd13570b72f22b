"""Paper-table reports: our numbers next to the paper's, as Markdown and LaTeX.

:func:`table_values` reads each run's ``metrics.json`` for the rows of a table
(:mod:`md4all.eval.tables`); :func:`markdown_report` and :func:`latex_report` lay the paper's
value, ours and the difference (ours - paper) side by side for every column. Values are in the
paper's units: δ as percentages, errors as they are.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from md4all.eval.metrics import protocol_key, table_units
from md4all.eval.results import CHECKPOINT_RECORD
from md4all.eval.tables import Row, Table, metrics_path

# Decimals of each metric in the paper's tables.
DECIMALS = {"abs_rel": 4, "sq_rel": 3, "rmse": 3, "rmse_log": 3, "a1": 2, "a2": 2, "a3": 2}
MISSING = "–"


class MissingResultsError(FileNotFoundError):
    """Rows of a table whose results are missing (the message names each row and path)."""


def _load(path: Path) -> dict[str, float]:
    return json.loads(path.read_text())


def row_values(table: Table, row: Row, metrics: dict[str, float], path: Path) -> list[float]:
    """``row``'s number for every column of ``table`` from its run's metrics, paper units.

    Raises:
        KeyError: a needed key is absent (names the row, the key and the file).
    """
    values = []
    for column in table.columns:
        cap = column.cap if column.cap is not None else row.cap
        key = protocol_key(row.mode, cap, column.group, column.metric)
        if key not in metrics:
            if protocol_key(row.mode, cap, "", "skipped") not in metrics:
                why = f"it was not evaluated in mode {row.mode} at {cap:g} m"
            else:
                why = f"no image of group {column.group!r} was evaluated"
            raise KeyError(f"row {row.name!r} (run {row.run.name}): {path} has no {key!r}: "
                           f"{why}")
        values.append(table_units(column.metric, metrics[key]))
    return values


def table_values(table: Table, root: Path, allow_missing: bool = False
                 ) -> list[list[float] | None]:
    """Our values per row (``None`` for paper-only rows and, with ``allow_missing``, missing runs).

    Raises:
        MissingResultsError: some rows that are ours have no ``metrics.json``, or it lacks a
            needed key (lists every such row).
    """
    values: list[list[float] | None] = []
    missing = []
    for row in table.rows:
        if not row.ours:
            values.append(None)
            continue
        path = metrics_path(root, row)
        if not path.is_file():
            missing.append(f"row {row.name!r} (run {row.run.name}): expected {path}")
            values.append(None)
            continue
        try:
            values.append(row_values(table, row, _load(path), path))
        except KeyError as error:
            missing.append(str(error.args[0]))
            values.append(None)
    if missing and not allow_missing:
        raise MissingResultsError(
            f"{table.id}: {len(missing)} row(s) without (complete) results under {root}:\n  "
            + "\n  ".join(missing)
            + f"\nrun them: python -m md4all.experiments run {table.id} --root {root}"
        )
    return values


def _number(value: float | None, metric: str) -> str:
    return MISSING if value is None else f"{value:.{DECIMALS[metric]}f}"


def _delta(ours: float | None, paper: float | None, metric: str) -> str:
    if ours is None or paper is None:
        return MISSING
    return f"{ours - paper:+.{DECIMALS[metric]}f}"


def _cells(table: Table, row: Row, ours: Sequence[float] | None) -> list[str]:
    cells = []
    for i, column in enumerate(table.columns):
        mine = None if ours is None else ours[i]
        cells += [_number(row.paper[i], column.metric), _number(mine, column.metric),
                  _delta(mine, row.paper[i], column.metric)]
    return cells


def _row_label(row: Row, ours: Sequence[float] | None) -> str:
    if not row.ours:
        return f"{row.name} (paper only)"
    if ours is None:
        return f"{row.name} (missing)"
    return row.name


def checkpoint_label(metrics_file: Path) -> str:
    """Which checkpoint a row's evaluation read, e.g. ``last (epoch 19, step 37840)``, from the
    ``checkpoint.json`` beside its ``metrics.json`` (``checkpoint ?`` where there is none)."""
    path = Path(metrics_file).parent / CHECKPOINT_RECORD
    if not path.is_file():
        return "checkpoint ?"
    record = json.loads(path.read_text())
    return f"{record['choice']} (epoch {record['epoch']}, step {record['global_step']})"


def markdown_report(table: Table, values: Sequence[Sequence[float] | None], root: Path) -> str:
    """Markdown: a title, then a row per paper row (with the checkpoint its evaluation read)
    and (paper, ours, Δ) per column."""
    header = ["method", "run / mode / checkpoint"]
    for column in table.columns:
        header += [f"{column.label} paper", "ours", "Δ"]
    lines = [f"## {table.id}: {table.title}", "",
             f"{table.dataset} {table.split}; ours from {root}; Δ = ours - paper; δ in %.", "",
             "| " + " | ".join(header) + " |",
             "|---|---|" + "---:|" * (len(header) - 2)]
    for row, ours in zip(table.rows, values, strict=True):
        run = f"{row.run.name} {row.mode}@{row.cap:g}m" if row.ours else MISSING
        if row.ours and row.evaluation.variant:
            run += f" ({row.evaluation.variant})"
        if row.ours and ours is not None:
            run += f", {checkpoint_label(metrics_path(root, row))}"
        cells = [_row_label(row, ours), run, *_cells(table, row, ours)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


_LATEX_ESCAPES = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                  "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                  "^": r"\textasciicircum{}", "δ": r"$\delta$", "–": "--"}


def latex_escape(text: str) -> str:
    """``text`` safe inside a LaTeX tabular cell."""
    return "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)


def latex_report(table: Table, values: Sequence[Sequence[float] | None]) -> str:
    """A booktabs ``table*`` with a (paper, ours, Δ) column triple per metric column."""
    n = len(table.columns)
    spec = "l" + "|ccc" * n
    groups = " & ".join(rf"\multicolumn{{3}}{{c}}{{{latex_escape(c.label)}}}"
                        for c in table.columns)
    subheader = " & ".join(["paper & ours & $\\Delta$"] * n)
    lines = [r"\begin{table*}", r"\centering", r"\resizebox{\linewidth}{!}{%",
             rf"\begin{{tabular}}{{{spec}}}", r"\toprule", rf" & {groups} \\",
             rf"Method & {subheader} \\", r"\midrule"]
    for row, ours in zip(table.rows, values, strict=True):
        cells = [latex_escape(_row_label(row, ours)),
                 *(latex_escape(c) for c in _cells(table, row, ours))]
        lines.append(" & ".join(cells) + r" \\")
    caption = latex_escape(f"{table.title}: the paper's values, ours and the difference "
                           f"(ours - paper); {table.dataset} {table.split}.")
    lines += [r"\bottomrule", r"\end{tabular}}", rf"\caption{{{caption}}}",
              rf"\label{{{table.latex_label}-reproduced}}", r"\end{table*}"]
    return "\n".join(lines) + "\n"
