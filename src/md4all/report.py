"""Result tables and figures.

``python -m md4all.report TABLE [--root DIR] [--out DIR]``
    A paper table (``experiments/TABLE.yaml``, e.g. ``table1``): the paper's value, ours and the
    difference side by side, as Markdown (printed) and LaTeX, from the runs' ``metrics.json``
    under the experiments root (``python -m md4all.experiments run TABLE`` makes them). Exits
    non-zero, naming each row and the expected path, when a row that is ours has no results
    (``--allow-missing`` prints the table anyway).

``python -m md4all.report compare NAME=EVAL_DIR ... [--out FILE] [--mode M --cap C]``
    One table comparing evaluated runs: AbsRel / RMSE / δ1 per condition.

``python -m md4all.report figures NAME=CHECKPOINT ... --out FILE.png [--dataset D] [--split S]``
    A qualitative grid as in the paper's figures: per condition, rows of input, LiDAR GT and one
    column per model (``--table TABLE`` takes the models from a table's runs instead).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from md4all.cli import UserError, entry_point
from md4all.eval.results import comparison_table, select_block
from md4all.io import write_bytes_atomic

COMMANDS = ("compare", "table", "figures")


def read_metrics(folder: Path) -> dict[str, float]:
    """``metrics.json`` of an evaluation run folder (or the file itself)."""
    path = folder if folder.suffix == ".json" else folder / "metrics.json"
    if not path.is_file():
        raise FileNotFoundError(f"no metrics.json at {path} (run python -m md4all.evaluate first)")
    return json.loads(path.read_text())


def compare(runs: Sequence[str], out: Path | None, suffix: str = "", mode: str | None = None,
            cap: float | None = None) -> str:
    """The comparison table of ``NAME=FOLDER`` entries; written to ``out`` when given.

    ``mode`` and ``cap`` pick a protocol block (e.g. ``pp`` at 40 m) instead of the short keys
    (``suffix`` ``""`` raw, ``"_med"`` median-scaled, at the dataset's cap).
    """
    if (mode is None) != (cap is None):
        raise ValueError("give both mode and cap (e.g. --mode pp --cap 80) or neither")
    parsed: dict[str, dict[str, float]] = {}
    for entry in runs:
        name, sep, folder = entry.partition("=")
        if not sep:
            raise ValueError(f"expected NAME=EVAL_DIR, got {entry!r}")
        metrics = read_metrics(Path(folder))
        parsed[name] = metrics if mode is None else select_block(metrics, mode, cap)
    table = comparison_table(parsed, suffix=suffix)
    if out is not None:
        write_bytes_atomic(out, table.encode(), overwrite=False)
    return table


def paper_table(name: str, root: Path | None = None, out: Path | None = None,
                overwrite: bool = False, allow_missing: bool = False) -> tuple[str, str]:
    """Markdown and LaTeX of paper table ``name``; both written to ``out/<name>.md|.tex``.

    Raises:
        MissingResultsError: rows without results (unless ``allow_missing``).
        FileExistsError: an output exists and ``overwrite`` is False.
    """
    from md4all.eval.paper import latex_report, markdown_report, table_values
    from md4all.eval.tables import load_table, output_root

    table = load_table(name)
    root = Path(root) if root is not None else output_root()
    values = table_values(table, root, allow_missing=allow_missing)
    markdown, latex = markdown_report(table, values, root), latex_report(table, values)
    if out is not None:
        targets = [(Path(out) / f"{table.id}.md", markdown), (Path(out) / f"{table.id}.tex", latex)]
        if not overwrite:
            for path, _ in targets:
                if path.exists():
                    raise FileExistsError(f"{path} exists; pass --overwrite to replace it")
        for path, text in targets:
            write_bytes_atomic(path, text.encode(), overwrite=overwrite)
    return markdown, latex


def figures(models: Sequence[str], out: Path, dataset: str | None = None,
            split: str | None = None,
            per_condition: int = 2, conditions: Sequence[str] | None = None,
            overrides: Sequence[str] = (), table: str | None = None, root: Path | None = None,
            device: str = "cpu", overwrite: bool = False, colour: str = "image") -> Path:
    """Write a qualitative comparison grid (see :mod:`md4all.eval.qualitative`).

    Args:
        models: ``NAME=CHECKPOINT`` entries (a ``.ckpt`` or a run folder), in column order.
        out: the PNG path.
        dataset, split, overrides: the evaluation data (``conf/dataset/<dataset>.yaml`` plus
            Hydra overrides such as ``dataset.world.preset=tiny``); default: the table's, else
            ``synthetic`` / ``val``.
        per_condition, conditions: samples per condition, and which conditions.
        table, root: take the models from the runs of a paper table instead (its rows that are
            ours, one column per run, named by the row).
        colour: ``image`` (each prediction normalised, as the authors' pictures) or ``shared``
            (one metric scale for all).
    """
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from md4all.config import conf_dir
    from md4all.eval.qualitative import save_comparison_figure
    from md4all.eval.tables import load_table, output_root, project_root, train_dir
    from md4all.methods.build import load_module

    entries = [entry.partition("=") for entry in models]
    if any(not sep for _, sep, _ in entries):
        raise ValueError(f"expected NAME=CHECKPOINT entries, got {list(models)}")
    checkpoints = {name: Path(path) for name, _, path in entries}
    if table is not None:
        paper = load_table(table)
        base = Path(root) if root is not None else output_root()
        for row in paper.our_rows:
            checkpoints.setdefault(row.name, train_dir(base, row.run.name))
        dataset, split = dataset or paper.dataset, split or paper.split
    dataset, split = dataset or "synthetic", split or "val"
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("evaluate", overrides=[f"dataset={dataset}", "checkpoint=unused",
                                             f"paths.root_dir={project_root()}",
                                             "paths.run_dir=unused", *overrides])
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    data = datamodule.dataset(split)
    max_depth = float(cfg.dataset.eval.max_depth)
    loaded = {name: load_module(path) for name, path in checkpoints.items()}
    return save_comparison_figure(out, data, loaded, per_condition, conditions, max_depth,
                                  device, overwrite, colour)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m md4all.report", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser("compare", help="one table comparing evaluated runs")
    p.add_argument("runs", nargs="+", help="NAME=EVAL_DIR entries, in row order")
    p.add_argument("--out", type=Path, default=None, help="also write the table here (.md)")
    p.add_argument("--median", action="store_true", help="median-scaled metrics")
    p.add_argument("--mode", default=None, help="protocol mode: raw, pp, med or pp_med")
    p.add_argument("--cap", type=float, default=None, help="protocol cap in metres, e.g. 40")
    t = commands.add_parser("table", help="a paper table with ours side by side (the default "
                            "command: python -m md4all.report TABLE)")
    t.add_argument("table", help="table id, e.g. table1 (python -m md4all.experiments list)")
    t.add_argument("--root", type=Path, default=None, help="experiments root (default: "
                   "<outputs>/experiments)")
    t.add_argument("--out", type=Path, default=None, help="write TABLE.md and TABLE.tex here")
    t.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    t.add_argument("--allow-missing", action="store_true",
                   help="print rows without results as missing instead of failing")
    t.add_argument("--latex", action="store_true", help="also print the LaTeX")
    f = commands.add_parser("figures", help="qualitative grid: input, GT, a column per model")
    f.add_argument("models", nargs="*", help="NAME=CHECKPOINT (.ckpt or run folder), in order")
    f.add_argument("--out", type=Path, required=True, help="the PNG to write")
    f.add_argument("--dataset", default=None,
                   help="conf/dataset/<name>.yaml (default: the table's, else synthetic)")
    f.add_argument("--split", default=None, choices=("val", "test"),
                   help="default: the table's, else val")
    f.add_argument("--per-condition", type=int, default=2, help="samples per condition")
    f.add_argument("--conditions", nargs="+", default=None, help="e.g. day-clear night-rain")
    f.add_argument("--override", action="append", default=[], dest="overrides",
                   help="Hydra override of the data config (repeatable), e.g. "
                   "dataset.world.preset=tiny")
    f.add_argument("--table", default=None, help="use the runs of this paper table as columns")
    f.add_argument("--root", type=Path, default=None, help="experiments root of --table")
    f.add_argument("--device", default="cpu", help="cpu or cuda")
    f.add_argument("--colour", default="image", choices=("image", "shared"),
                   help="image: each prediction normalised (the authors' pictures); shared: "
                   "one inverse-depth scale for every panel")
    f.add_argument("--overwrite", action="store_true", help="replace an existing PNG")
    return parser


@entry_point("md4all.report")
def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and not argv[0].startswith("-") and argv[0] not in COMMANDS:
        argv.insert(0, "table")  # python -m md4all.report table1
    args = _parser().parse_args(argv)
    if args.command == "compare":
        print(compare(args.runs, args.out, "_med" if args.median else "", args.mode, args.cap))
        return 0
    if args.command == "figures":
        if not args.models and args.table is None:
            raise UserError("figures: name models (NAME=CHECKPOINT ...) or --table TABLE")
        path = figures(args.models, args.out, args.dataset, args.split, args.per_condition,
                       args.conditions, args.overrides, args.table, args.root, args.device,
                       args.overwrite, args.colour)
        print(f"written: {path}")
        return 0
    markdown, latex = paper_table(args.table, args.root, args.out, args.overwrite,
                                  args.allow_missing)
    print(markdown)
    if args.latex:
        print(latex)
    if args.out is not None:
        print(f"written: {args.out}/{args.table}.md, {args.out}/{args.table}.tex")
    return 0


if __name__ == "__main__":
    sys.exit(main())
