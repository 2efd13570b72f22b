"""The paper's tables as data, and the runner that reproduces them.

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
folder serves every table that reads the run on that split.

CLI::

    python -m md4all.experiments list
    python -m md4all.experiments run TABLE [--smoke] [--root DIR] [--dry-run] [--run NAME]
                                     [OVERRIDE ...]

``run`` trains (teachers first) and evaluates the table's rows that are ours, skipping the
trainings and evaluations that are already complete; ``--smoke`` runs every row for 2 steps on
the tiny synthetic world with a tiny evaluation. Then ``python -m md4all.report TABLE``.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import shlex
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import yaml

from md4all.cli import entry_point
from md4all.data.io import write_bytes_atomic

log = logging.getLogger(__name__)

EXPERIMENTS_ENV = "MD4ALL_EXPERIMENTS_DIR"
EVAL_CAPS = (40, 50, 60, 80)
MODES = ("raw", "pp", "med", "pp_med")
METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
PERCENT_METRICS = frozenset({"a1", "a2", "a3"})
MARKER = ".md4all-experiment.json"

# Hydra overrides of the smoke run: 2 steps on the tiny synthetic world, a tiny evaluation.
SMOKE_COMMON = (
    "dataset=synthetic",
    "dataset.world.preset=tiny",
    "dataset.datamodule.num_workers=0",
    "trainer.enable_progress_bar=false",
    "++trainer.enable_model_summary=false",
)
SMOKE_TRAIN = (
    *SMOKE_COMMON,
    "dataset.datamodule.batch_size=2",
    "trainer.max_steps=2",
    "trainer.val_check_interval=2",
    "++trainer.limit_val_batches=1",
    "mixing.on_missing=skip",   # translations the tiny world lacks (e.g. night-cyclegan)
)
SMOKE_EVAL = (*SMOKE_COMMON, "dataset.datamodule.eval_batch_size=4")  # every condition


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
        names = {"abs_rel": "absRel", "sq_rel": "sqRel", "rmse": "RMSE", "rmse_log": "RMSElog",
                 "a1": "δ1", "a2": "δ2", "a3": "δ3"}
        cap = f" {self.cap:g}m" if self.cap is not None else ""
        return f"{self.group}{cap} {names[self.metric]}"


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
    candidates.append(Path(__file__).resolve().parents[2] / "experiments")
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
    if metric not in METRICS:
        raise TableError(f"{where}: metric {metric!r} is not one of {METRICS}")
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


@dataclass(frozen=True)
class Step:
    """One training or evaluation of a plan, with the Hydra overrides it composes."""

    kind: str  # "train" or "evaluate"
    run: RunSpec
    directory: Path
    overrides: tuple[str, ...]
    identity: tuple[str, ...]  # what the marker records (the table's own overrides)

    @property
    def config_name(self) -> str:
        return "train" if self.kind == "train" else "evaluate"

    def command(self) -> str:
        """The equivalent shell command."""
        args = [*self.overrides, f"hydra.run.dir={self.directory}"]
        return f"python -m md4all.{self.kind} " + " ".join(shlex.quote(a) for a in args)


def _closure(names: Iterable[str], registry: Mapping[str, RunSpec]) -> list[RunSpec]:
    """The runs ``names`` and their teachers, teachers first."""
    ordered: list[RunSpec] = []

    def visit(name: str, chain: tuple[str, ...]) -> None:
        if name in chain:
            raise TableError(f"teacher cycle: {' -> '.join((*chain, name))}")
        spec = registry[name]
        if spec.teacher is not None:
            visit(spec.teacher, (*chain, name))
        if spec not in ordered:
            ordered.append(spec)

    for name in names:
        visit(name, ())
    return ordered


def plan(table: Table, root: Path, *, smoke: bool = False, extra: Sequence[str] = (),
         registry: Mapping[str, RunSpec] | None = None,
         only: Sequence[str] | None = None) -> list[Step]:
    """The trainings (teachers first) and evaluations that reproduce ``table``'s rows.

    Args:
        table: the table.
        root: experiments root (the folder layout of the module docstring).
        smoke: 2 training steps on the tiny synthetic world and a tiny evaluation.
        extra: Hydra overrides added to every step (e.g. ``model.encoder.weights=...``);
            recorded in the step markers but not part of a run's identity, so finished steps
            are not redone when only they change.
        registry: run definitions (default: those of every table file, with ``table`` in place
            of the file of the same id).
        only: restrict to these run names (plus their teachers).
    """
    if registry is None:
        registry = run_registry({**load_tables(), table.id: table}.values())
    rows = table.our_rows
    if only:
        unknown = sorted(set(only) - {row.run.name for row in rows})
        if unknown:
            raise TableError(f"--run {unknown}: not runs of {table.id} "
                             f"({sorted({row.run.name for row in rows})})")
        rows = [row for row in rows if row.run.name in only]
    steps: list[Step] = []
    for spec in _closure([row.run.name for row in rows], registry):
        identity = (f"dataset={spec.dataset}", *spec.train)
        overrides = list(identity)
        if spec.teacher is not None:
            overrides.append(f"method.teacher={train_dir(root, spec.teacher)}")
        if smoke:
            overrides = [o for o in overrides if not o.startswith("dataset=")] + list(SMOKE_TRAIN)
        steps.append(Step("train", spec, train_dir(root, spec.name),
                          (*overrides, *extra), (*identity, f"teacher={spec.teacher}")))
    seen = set()
    for row in rows:
        folder = eval_dir(root, row.run.name, row.evaluation)
        if folder in seen:
            continue
        seen.add(folder)
        identity = (f"dataset={row.run.dataset}", f"split={row.evaluation.split}",
                    "eval.caps=[" + ",".join(str(c) for c in EVAL_CAPS) + "]",
                    *row.evaluation.overrides)
        overrides = [*identity, f"checkpoint={train_dir(root, row.run.name)}"]
        if smoke:
            overrides = [o for o in overrides if not o.startswith("dataset=")] + list(SMOKE_EVAL)
        steps.append(Step("evaluate", row.run, folder, (*overrides, *extra), identity))
    return steps


def compose_step(step: Step) -> Any:
    """The Hydra config of ``step`` (compose API; paths set explicitly)."""
    from hydra import compose, initialize_config_dir

    from md4all.config import conf_dir

    overrides = [*step.overrides, f"paths.root_dir={project_root()}",
                 f"paths.run_dir={step.directory}"]
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(step.config_name, overrides=overrides)


def check_plan(steps: Sequence[Step]) -> None:
    """Compose every step before any work; a distillation run must name its teacher.

    Raises:
        TableError: listing every step that does not compose (e.g. a missing ablation file)
            or whose teacher setting disagrees with its method.
    """
    problems = []
    for step in steps:
        try:
            cfg = compose_step(step)
        except Exception as error:  # noqa: BLE001 - collected and re-raised below
            problems.append(f"{step.kind} {step.run.name}: {type(error).__name__}: {error}")
            continue
        if step.kind == "train":
            distils = "teacher" in cfg.method.keys()
            if distils and step.run.teacher is None:
                problems.append(f"train {step.run.name}: method {cfg.method._target_} distils a "
                                "teacher, but the table row names no 'teacher'")
            if not distils and step.run.teacher is not None:
                problems.append(f"train {step.run.name}: row names teacher "
                                f"{step.run.teacher!r} but its method has no method.teacher")
    if problems:
        raise TableError("the plan does not compose:\n  " + "\n  ".join(problems))


def _read_marker(folder: Path) -> dict[str, Any] | None:
    path = folder / MARKER
    return json.loads(path.read_text()) if path.is_file() else None


def step_state(step: Step) -> str:
    """``todo`` (nothing there), ``done`` (finished with the same identity).

    Raises:
        FileExistsError: the folder holds an unfinished or different run (names it and what to do).
    """
    folder = step.directory
    if not folder.exists():
        return "todo"
    marker = _read_marker(folder)
    if marker is None:
        raise FileExistsError(
            f"{folder} exists but holds no finished {step.kind} of {step.run.name} (no {MARKER}): "
            "it was interrupted or made by hand; remove it to redo it"
        )
    if marker.get("identity") != list(step.identity):
        raise FileExistsError(
            f"{folder} was made with {marker.get('identity')}, the table now asks for "
            f"{list(step.identity)}: remove the folder to redo it"
        )
    if step.kind == "evaluate":
        trained = _read_marker(step.directory.parent.parent / "train")
        if trained is not None and trained["finished"] > marker["finished"]:
            raise FileExistsError(f"{folder} is older than its training: remove it to re-evaluate")
    return "done"


def _write_marker(step: Step) -> None:
    record = {"run": step.run.name, "kind": step.kind, "identity": list(step.identity),
              "overrides": list(step.overrides),
              "finished": datetime.now(timezone.utc).isoformat(timespec="microseconds")}
    text = json.dumps(record, indent=2) + "\n"
    write_bytes_atomic(step.directory / MARKER, text.encode(), overwrite=False)


def execute(steps: Sequence[Step], dry_run: bool = False) -> list[str]:
    """Run the steps in order in this process (finished ones are skipped); returns a log line
    per step. ``dry_run``: print the equivalent commands only."""
    lines = []
    states = [step_state(step) for step in steps]
    if not dry_run:
        check_plan([s for s, state in zip(steps, states, strict=True) if state == "todo"])
    for step, state in zip(steps, states, strict=True):
        line = f"[{state}] {step.command()}"
        print(line, flush=True)
        lines.append(line)
        if dry_run or state == "done":
            continue
        cfg = compose_step(step)
        if step.kind == "train":
            from md4all.train import train

            train(cfg)
        else:
            from md4all.evaluate import evaluate

            evaluate(cfg)
        _write_marker(step)
        gc.collect()
        _empty_cuda_cache()
    return lines


def _empty_cuda_cache() -> None:
    import torch

    if torch.cuda.is_available():
        torch.cuda.empty_cache()


def describe(table: Table, root: Path | None = None) -> str:
    """A plain-text listing of a table's rows: run, mode, cap, metrics path or why paper only."""
    root = root or output_root()
    lines = [f"{table.id}: {table.title} ({table.path.name}, {table.dataset} {table.split})"]
    for row in table.rows:
        if row.ours:
            teacher = f", teacher {row.run.teacher}" if row.run.teacher else ""
            lines.append(f"  {row.name}: {row.run.name} [{' '.join(row.run.train)}{teacher}] "
                         f"{row.mode}@{row.cap:g}m -> {metrics_path(root, row)}")
        else:
            lines.append(f"  {row.name}: paper only ({row.paper_only})")
    return "\n".join(lines)


@entry_point("md4all.experiments")
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m md4all.experiments", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    listing = commands.add_parser("list", help="the tables and their rows")
    listing.add_argument("tables", nargs="*", help="table ids (default: all)")
    listing.add_argument("--root", type=Path, default=None, help="experiments root")
    run = commands.add_parser("run", help="train and evaluate a table's rows")
    run.add_argument("table", help="table id, e.g. table1 (python -m md4all.experiments list)")
    run.add_argument("overrides", nargs="*", help="Hydra overrides for every step, e.g. "
                     "model.encoder.weights=/path/resnet18.pth trainer.devices=1")
    run.add_argument("--smoke", action="store_true",
                     help="2 training steps per row on the tiny synthetic world, tiny evaluation")
    run.add_argument("--root", type=Path, default=None, help="experiments root (default: "
                     "<outputs>/experiments; --smoke: <outputs>/smoke/<table>-<time>)")
    run.add_argument("--dry-run", action="store_true", help="print the commands only")
    run.add_argument("--run", action="append", dest="only", default=None,
                     help="only this run (and its teacher); repeatable")
    # Overrides may follow the options too (make appends ARGS after --root): collect them.
    args, rest = parser.parse_known_args(argv)
    unknown = [a for a in rest if a.startswith("-") or "=" not in a or args.command != "run"]
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if args.command == "run":
        args.overrides = [*args.overrides, *rest]
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - "
                        "%(message)s")
    if args.command == "list":
        tables = [load_table(t) for t in args.tables] if args.tables else load_tables().values()
        print("\n\n".join(describe(t, args.root) for t in tables))
        return 0
    table = load_table(args.table)
    root = args.root
    if root is None:
        stamp = datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
        root = output_root().parent / "smoke" / f"{table.id}-{stamp}" if args.smoke \
            else output_root()
    root = Path(root).resolve()
    steps = plan(table, root, smoke=args.smoke, extra=args.overrides, only=args.only)
    if not steps:
        print(f"{table.id}: every row is paper only ({table.path.name}); nothing to run")
        return 0
    execute(steps, dry_run=args.dry_run)
    print(f"\nruns under {root}; tables: python -m md4all.report {table.id} --root {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
