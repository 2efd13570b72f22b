"""The paper's tables as data: the schema of ``experiments/*.yaml`` and where a row's results lie.

``experiments/<table>.yaml`` (one file per paper table) lists the table's columns (condition
group, metric, optional cap), its rows in the paper's order and the paper's numbers. A row is
either *ours* (``run`` + ``train``: the Hydra overrides of ``md4all.train``, ``teacher``: the run
whose checkpoint a distillation row distils, optional ``mode`` / ``cap`` / ``eval``) or
*paper only* (``paper_only``: why it is not ours to run, e.g. another paper's method).

Runs are named ``<dataset>/<id>`` and shared between tables (table1's md4all-DD is the same run
as the ablation table's A14); every table that names a run must define it identically. Layout
under the experiments root (default ``<outputs>/experiments``)::

    <root>/<run>/train/                       md4all.train run folder (checkpoints/, config.yaml)
    <root>/<run>/eval/<split>[-<variant>]/    md4all.evaluate folder (metrics.json, ...)

Every evaluation covers the caps :data:`EVAL_CAPS` and all four modes in one pass, so one
folder serves every table that reads the run on that split. The runner that makes these folders
is :mod:`md4all.experiments`; :mod:`md4all.eval.paper` reads them.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from md4all.eval.metrics import METRIC_LABELS, METRIC_NAMES, MODES

EXPERIMENTS_ENV = "MD4ALL_EXPERIMENTS_DIR"
EVAL_CAPS = (40, 50, 60, 80)  # metres: the caps the paper's tables report


class TableError(ValueError):
    """A table file that does not follow the schema (the message names the file and key)."""


@dataclass(frozen=True)
class Column:
    """One number column: ``metric`` of condition ``group`` (at ``cap`` m, else the row's)."""

    group: str
    metric: str
    cap: float | None = None

    @property
    def label(self) -> str:
        """The column header, e.g. ``night 40m AbsRel``."""
        cap = f" {self.cap:g}m" if self.cap is not None else ""
        return f"{self.group}{cap} {METRIC_LABELS[self.metric]}"


@dataclass(frozen=True)
class RunSpec:
    """A training: ``python -m md4all.train dataset=<dataset> <train...>``."""

    name: str
    dataset: str
    train: tuple[str, ...]
    teacher: str | None = None


@dataclass(frozen=True)
class EvalSpec:
    """An evaluation of a run: split plus extra ``md4all.evaluate`` overrides (a variant)."""

    split: str
    variant: str | None = None
    overrides: tuple[str, ...] = ()

    @property
    def folder(self) -> str:
        return self.split if self.variant is None else f"{self.split}-{self.variant}"


@dataclass(frozen=True)
class Row:
    """A row of a paper table: the paper's numbers and, when ours, how to make ours."""

    name: str
    paper: tuple[float | None, ...]
    mode: str
    cap: float
    run: RunSpec | None = None
    evaluation: EvalSpec | None = None
    paper_only: str | None = None

    @property
    def ours(self) -> bool:
        return self.run is not None


@dataclass(frozen=True)
class Table:
    """One paper table (``experiments/<id>.yaml``)."""

    id: str
    title: str
    latex_label: str
    dataset: str
    split: str
    columns: tuple[Column, ...]
    rows: tuple[Row, ...]
    path: Path = field(compare=False)

    @property
    def our_rows(self) -> list[Row]:
        return [row for row in self.rows if row.ours]


def experiments_dir() -> Path:
    """The folder of the table files: ``$MD4ALL_EXPERIMENTS_DIR`` or ``<repo>/experiments``.

    Raises:
        FileNotFoundError: naming the places searched.
    """
    candidates = []
    if env := os.environ.get(EXPERIMENTS_ENV):
        candidates.append(Path(env).expanduser())
    candidates.append(Path(__file__).resolve().parents[3] / "experiments")
    for candidate in candidates:
        if candidate.is_dir() and any(candidate.glob("*.yaml")):
            return candidate.resolve()
    raise FileNotFoundError(
        f"no table files (*.yaml) in {', '.join(map(str, candidates))}: install md4all editable "
        f"from its repository or set {EXPERIMENTS_ENV}=<repo>/experiments"
    )


def table_paths(folder: Path | None = None) -> dict[str, Path]:
    """Table id -> file, for every ``*.yaml`` of the experiments folder (sorted)."""
    folder = folder or experiments_dir()
    return {path.stem: path for path in sorted(Path(folder).glob("*.yaml"), key=lambda p: p.stem)}


def _require(data: Mapping[str, Any], key: str, where: str, kind: type | tuple) -> Any:
    if key not in data:
        raise TableError(f"{where}: missing key '{key}'")
    value = data[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise TableError(f"{where}: '{key}' must be {kind}, got {value!r}")
    return value


def _overrides(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and "=" in v for v in value):
        raise TableError(f"{where}: expected a list of Hydra overrides KEY=VALUE, got {value!r}")
    return tuple(value)


def _column(data: Any, where: str) -> Column:
    if not isinstance(data, dict):
        raise TableError(f"{where}: a column is {{group: ..., metric: ...}}, got {data!r}")
    metric = _require(data, "metric", where, str)
    if metric not in METRIC_NAMES:
        raise TableError(f"{where}: metric {metric!r} is not one of {METRIC_NAMES}")
    cap = data.get("cap")
    if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int | float)):
        raise TableError(f"{where}: cap must be a number of metres, got {cap!r}")
    unknown = set(data) - {"group", "metric", "cap"}
    if unknown:
        raise TableError(f"{where}: unknown column key(s) {sorted(unknown)}")
    return Column(_require(data, "group", where, str), metric, None if cap is None else float(cap))


def _row(data: Any, where: str, table: Mapping[str, Any], n_columns: int) -> Row:
    if not isinstance(data, dict):
        raise TableError(f"{where}: a row is a mapping, got {data!r}")
    known = {"name", "paper", "paper_only", "run", "train", "teacher", "mode", "cap", "eval",
             "dataset", "note"}
    unknown = set(data) - known
    if unknown:
        raise TableError(f"{where}: unknown row key(s) {sorted(unknown)}; known: {sorted(known)}")
    name = _require(data, "name", where, str)
    where = f"{where} ({name!r})"
    paper = _require(data, "paper", where, list)
    if len(paper) != n_columns or not all(
        v is None or isinstance(v, int | float) and not isinstance(v, bool) for v in paper
    ):
        raise TableError(f"{where}: 'paper' must hold {n_columns} numbers (null for a blank "
                         f"cell), got {paper!r}")
    mode = data.get("mode", table["mode"])
    if mode not in MODES:
        raise TableError(f"{where}: mode {mode!r} is not one of {MODES}")
    cap = float(data.get("cap", table["cap"]))
    if "paper_only" in data:
        if "run" in data or "train" in data:
            raise TableError(f"{where}: a paper_only row has no run/train")
        return Row(name, tuple(paper), mode, cap, paper_only=_require(data, "paper_only", where,
                                                                     str))
    run_name = _require(data, "run", where, str)
    dataset = data.get("dataset", table["dataset"])
    if run_name.split("/", 1)[0] != dataset or run_name.count("/") != 1:
        raise TableError(f"{where}: run must be named '{dataset}/<id>', got {run_name!r}")
    train = _overrides(_require(data, "train", where, list), f"{where} train")
    if any(o.split("=", 1)[0].lstrip("+~") == "dataset" for o in train):
        raise TableError(f"{where}: set the dataset with the 'dataset' key, not in train")
    teacher = data.get("teacher")
    if teacher is not None and not isinstance(teacher, str):
        raise TableError(f"{where}: teacher must be a run name, got {teacher!r}")
    evaluation = data.get("eval") or {}
    if not isinstance(evaluation, dict) or set(evaluation) - {"variant", "overrides"}:
        raise TableError(f"{where}: eval is {{variant: NAME, overrides: [...]}}, got {evaluation!r}")
    eval_overrides = _overrides(evaluation.get("overrides", []), f"{where} eval.overrides")
    variant = evaluation.get("variant")
    if bool(variant) != bool(eval_overrides):
        raise TableError(f"{where}: eval needs both a variant name and its overrides")
    spec = EvalSpec(table["split"], variant, eval_overrides)
    return Row(name, tuple(paper), mode, cap, RunSpec(run_name, dataset, train, teacher), spec)


def load_table(name: str | Path) -> Table:
    """Parse and check one table file, by id (``table1``) or path.

    Raises:
        FileNotFoundError: no such table (lists the ids).
        TableError: the file breaks the schema (names the file, row and key).
    """
    path = Path(name)
    if path.suffix != ".yaml":
        paths = table_paths()
        if str(name) not in paths:
            raise FileNotFoundError(f"no table {name!r} in {experiments_dir()}; tables: "
                                    f"{', '.join(paths)}")
        path = paths[str(name)]
    data = yaml.safe_load(path.read_text())
    where = str(path)
    if not isinstance(data, dict):
        raise TableError(f"{where}: expected a mapping at the top level")
    table_id = _require(data, "id", where, str)
    if table_id != path.stem:
        raise TableError(f"{where}: id {table_id!r} must equal the file name {path.stem!r}")
    for key, kind in (("title", str), ("latex_label", str), ("dataset", str), ("split", str),
                      ("cap", int | float), ("mode", str), ("columns", list), ("rows", list)):
        _require(data, key, where, kind)
    if data["split"] not in ("val", "test"):
        raise TableError(f"{where}: split must be val or test, got {data['split']!r}")
    columns = tuple(_column(c, f"{where} columns[{i}]") for i, c in enumerate(data["columns"]))
    rows = tuple(_row(r, f"{where} rows[{i}]", data, len(columns))
                 for i, r in enumerate(data["rows"]))
    if not rows:
        raise TableError(f"{where}: no rows")
    return Table(table_id, data["title"], data["latex_label"], data["dataset"], data["split"],
                 columns, rows, path)


def load_tables(folder: Path | None = None) -> dict[str, Table]:
    """Every table of the experiments folder, by id."""
    return {name: load_table(path) for name, path in table_paths(folder).items()}


def run_registry(tables: Iterable[Table]) -> dict[str, RunSpec]:
    """Run name -> definition across ``tables``.

    Raises:
        TableError: two rows define a run differently, two evaluations of the same folder differ,
            or a teacher names no defined run (names the tables and runs).
    """
    runs: dict[str, tuple[RunSpec, str]] = {}
    evals: dict[tuple[str, str], tuple[EvalSpec, str]] = {}
    for table in tables:
        for row in table.our_rows:
            where = f"{table.path} row {row.name!r}"
            seen = runs.setdefault(row.run.name, (row.run, where))
            if seen[0] != row.run:
                raise TableError(f"run {row.run.name!r} is defined differently in {seen[1]} "
                                 f"({seen[0]}) and {where} ({row.run})")
            key = (row.run.name, row.evaluation.folder)
            seen_eval = evals.setdefault(key, (row.evaluation, where))
            if seen_eval[0] != row.evaluation:
                raise TableError(f"evaluation {key} is defined differently in {seen_eval[1]} "
                                 f"and {where}")
    registry = {name: spec for name, (spec, _) in runs.items()}
    for spec in registry.values():
        if spec.teacher is not None and spec.teacher not in registry:
            raise TableError(f"run {spec.name!r}: teacher {spec.teacher!r} is not a run of any "
                             f"table in {experiments_dir()}")
    return registry


def output_root() -> Path:
    """The default experiments root: ``$MD4ALL_OUTPUT_DIR/experiments``, else
    ``<MD4ALL_ROOT or cwd>/outputs/experiments`` (as ``conf/paths/default.yaml``)."""
    outputs = os.environ.get("MD4ALL_OUTPUT_DIR")
    base = Path(outputs) if outputs else project_root() / "outputs"
    return (base / "experiments").resolve()


def project_root() -> Path:
    """``paths.root_dir`` for the runs: ``$MD4ALL_ROOT`` or the current directory."""
    return Path(os.environ.get("MD4ALL_ROOT") or os.getcwd()).resolve()


def train_dir(root: Path, run: str) -> Path:
    """The ``md4all.train`` run folder of ``run``."""
    return Path(root) / run / "train"


def eval_dir(root: Path, run: str, evaluation: EvalSpec) -> Path:
    """The ``md4all.evaluate`` folder of ``run`` on ``evaluation``."""
    return Path(root) / run / "eval" / evaluation.folder


def metrics_path(root: Path, row: Row) -> Path:
    """Where the report reads ``row``'s ``metrics.json``."""
    if not row.ours:
        raise ValueError(f"row {row.name!r} is paper only ({row.paper_only})")
    return eval_dir(root, row.run.name, row.evaluation) / "metrics.json"
