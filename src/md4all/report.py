"""Result tables: ``python -m md4all.report compare NAME=EVAL_DIR ... [--out FILE]``.

``compare`` reads each evaluation folder's ``metrics.json`` (written by ``md4all.evaluate``) and
prints, and optionally writes, one Markdown table: a row per run, AbsRel / RMSE / δ1 per condition.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from md4all.data.io import write_bytes_atomic
from md4all.eval.results import comparison_table


def read_metrics(folder: Path) -> dict[str, float]:
    """``metrics.json`` of an evaluation run folder (or the file itself)."""
    path = folder if folder.suffix == ".json" else folder / "metrics.json"
    if not path.is_file():
        raise FileNotFoundError(f"no metrics.json at {path} (run python -m md4all.evaluate first)")
    return json.loads(path.read_text())


def compare(runs: Sequence[str], out: Path | None, suffix: str = "") -> str:
    """The comparison table of ``NAME=FOLDER`` entries; written to ``out`` when given."""
    parsed: dict[str, dict[str, float]] = {}
    for entry in runs:
        name, sep, folder = entry.partition("=")
        if not sep:
            raise ValueError(f"expected NAME=EVAL_DIR, got {entry!r}")
        parsed[name] = read_metrics(Path(folder))
    table = comparison_table(parsed, suffix=suffix)
    if out is not None:
        write_bytes_atomic(out, table.encode(), overwrite=False)
    return table


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m md4all.report", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser("compare", help="one table comparing evaluated runs")
    p.add_argument("runs", nargs="+", help="NAME=EVAL_DIR entries, in row order")
    p.add_argument("--out", type=Path, default=None, help="also write the table here (.md)")
    p.add_argument("--median", action="store_true", help="median-scaled metrics")
    args = parser.parse_args(argv)
    print(compare(args.runs, args.out, "_med" if args.median else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
