"""The comparison table of evaluated runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from md4all.report import compare, main


def _run(folder: Path, abs_rel: float) -> Path:
    folder.mkdir()
    metrics = {"day-clear/abs_rel": abs_rel, "day-clear/rmse": 4.25, "day-clear/a1": 0.8123,
               "day-clear/count": 10, "night/abs_rel": 2 * abs_rel, "night/rmse": 7.5,
               "night/a1": 0.5, "night/count": 4}
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def test_compare_rows_and_formatting(tmp_path: Path) -> None:
    a, b = _run(tmp_path / "a", 0.1234), _run(tmp_path / "b", 0.2)
    out = tmp_path / "table.md"
    table = compare([f"baseline={a}", f"dd={b}"], out)
    lines = table.strip().splitlines()
    assert lines[0].startswith("| method | day-clear AbsRel")
    assert lines[2].startswith("| baseline | 0.123 | 4.250 | 81.2 | 0.247 |")
    assert lines[3].startswith("| dd | 0.200 |")
    assert "–" in lines[2]  # day-rain is missing from these runs
    assert out.read_text() == table
    with pytest.raises(FileExistsError):
        compare([f"baseline={a}"], out)  # never overwrites


def test_missing_metrics_names_the_folder(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "nope")):
        compare([f"x={tmp_path / 'nope'}"], None)
    with pytest.raises(ValueError, match="NAME=EVAL_DIR"):
        compare([str(tmp_path)], None)


def test_cli_prints_the_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _run(tmp_path / "a", 0.5)
    assert main(["compare", f"m={a}"]) == 0
    assert "| m | 0.500 |" in capsys.readouterr().out
