"""Tests for md4all.eval.results: Markdown tables and metrics.json / metrics.csv files."""

from __future__ import annotations

import csv
import json
import math

import pytest

from md4all.eval.metrics import METRIC_NAMES, protocol_key
from md4all.eval.results import (
    caps_in,
    groups_in,
    headline_keys,
    metrics_table,
    protocol_blocks,
    protocol_table,
    select_block,
    write_metrics,
)


def fake_metrics(groups: dict[str, float]) -> dict[str, float]:
    """A flat dict shaped like DepthMetrics.compute(), values derived from the group's count."""
    out: dict[str, float] = {"skipped": 2.0}
    for group, count in groups.items():
        out[f"{group}/count"] = count
        for i, name in enumerate(METRIC_NAMES):
            value = 0.1 * (i + 1) + count / 1000 + 0.00042
            out[f"{group}/{name}"] = value
            out[f"{group}/{name}_med"] = value / 2
    return out


def table_rows(table: str) -> list[list[str]]:
    lines = table.strip().splitlines()
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines]


class TestMetricsTable:
    def test_rows_in_paper_order_and_formatting(self):
        metrics = fake_metrics({"all": 40.0, "night-rain": 3.0, "day-clear": 25.0, "night": 9.0})
        metrics["night/abs_rel"] = 0.12349
        metrics["night/a1"] = 0.87654
        rows = table_rows(metrics_table(metrics))
        header, align, body = rows[0], rows[1], rows[2:]
        assert header == [
            "group", "count", "AbsRel", "SqRel", "RMSE", "RMSElog", "δ1 (%)", "δ2 (%)", "δ3 (%)",
        ]  # fmt: skip
        assert align[0] == "---" and set(align[1:]) == {"---:"}
        assert [r[0] for r in body] == ["day-clear", "night", "night-rain", "all"]
        night = body[1]
        assert night[1] == "9"
        assert night[2] == "0.123"
        assert night[6] == "87.7"
        assert night[3] == f"{0.2 + 0.009 + 0.00042:.3f}"
        all_row = body[3]
        assert all_row[8] == f"{100 * (0.7 + 0.04 + 0.00042):.1f}"

    def test_median_suffix(self):
        metrics = fake_metrics({"all": 10.0})
        row = table_rows(metrics_table(metrics, suffix="_med"))[2]
        assert row[2] == f"{(0.1 + 0.01 + 0.00042) / 2:.3f}"
        assert table_rows(metrics_table(metrics, suffix="_med"))[0][2] == "AbsRel_med"

    def test_explicit_groups_and_metric_names(self):
        metrics = fake_metrics({"all": 10.0, "night": 4.0, "day-clear": 6.0})
        rows = table_rows(metrics_table(metrics, groups=["all", "night"], metric_names=["a1"]))
        assert rows[0] == ["group", "count", "δ1 (%)"]
        assert [r[0] for r in rows[2:]] == ["all", "night"]
        with pytest.raises(KeyError, match="day-rain/count"):
            metrics_table(metrics, groups=["day-rain"])

    def test_unknown_groups_come_last(self):
        metrics = fake_metrics({"rain": 2.0, "all": 5.0})
        assert [r[0] for r in table_rows(metrics_table(metrics))[2:]] == ["all", "rain"]

    def test_no_group_raises(self):
        with pytest.raises(ValueError, match="no evaluation group"):
            metrics_table({"skipped": 0.0})


class TestWriteMetrics:
    def test_writes_json_and_csv(self, tmp_path):
        metrics = fake_metrics({"night": 4.0, "all": 10.0, "day-clear": 6.0})
        json_path, csv_path = write_metrics(tmp_path / "run", metrics)
        assert json_path == tmp_path / "run" / "metrics.json"
        assert csv_path == tmp_path / "run" / "metrics.csv"
        text = json_path.read_text()
        loaded = json.loads(text)
        assert loaded == metrics
        assert list(loaded) == sorted(metrics)
        with csv_path.open(newline="") as handle:
            table = list(csv.DictReader(handle))
        assert [r["group"] for r in table] == ["day-clear", "night", "all"]
        expected_columns = ["group", "count", *METRIC_NAMES, *(n + "_med" for n in METRIC_NAMES)]
        assert list(table[0]) == expected_columns
        for row in table:
            for column in expected_columns[1:]:
                assert float(row[column]) == metrics[f"{row['group']}/{column}"]
        assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
            "metrics.csv",
            "metrics.json",
        ]  # no temporary files left behind

    def test_refuses_to_overwrite(self, tmp_path):
        first = fake_metrics({"all": 10.0})
        write_metrics(tmp_path, first)
        with pytest.raises(FileExistsError, match="metrics.json"):
            write_metrics(tmp_path, fake_metrics({"all": 99.0}))
        assert json.loads((tmp_path / "metrics.json").read_text()) == first
        second = fake_metrics({"all": 99.0})
        write_metrics(tmp_path, second, overwrite=True)
        assert json.loads((tmp_path / "metrics.json").read_text()) == second

    def test_existing_csv_blocks_both_files(self, tmp_path):
        (tmp_path / "metrics.csv").write_text("mine\n")
        with pytest.raises(FileExistsError, match="metrics.csv"):
            write_metrics(tmp_path, fake_metrics({"all": 1.0}))
        assert not (tmp_path / "metrics.json").exists()
        assert (tmp_path / "metrics.csv").read_text() == "mine\n"

    def test_non_finite_value_rejected(self, tmp_path):
        with pytest.raises(ValueError):
            write_metrics(tmp_path, {"all/count": 1.0, "all/abs_rel": math.nan})
        assert not (tmp_path / "metrics.json").exists()


def fake_protocol(caps=(40.0, 80.0), modes=("raw", "pp", "med", "pp_med"),
                  groups=("day-clear", "night", "all")) -> dict[str, float]:
    """Protocol keys whose values encode (mode, cap, group, metric)."""
    out: dict[str, float] = {}
    for m, mode in enumerate(modes):
        for cap in caps:
            out[protocol_key(mode, cap, "", "skipped")] = float(m)
            for g, group in enumerate(groups):
                out[protocol_key(mode, cap, group, "count")] = 10.0 + g
                for i, name in enumerate(METRIC_NAMES):
                    out[protocol_key(mode, cap, group, name)] = m + cap / 100 + g / 10 + i / 1000
    return out


class TestProtocolResults:
    def test_blocks_and_select(self):
        metrics = {**fake_protocol(), "night/abs_rel": 1.0, "night/count": 3.0, "skipped": 0.0}
        assert protocol_blocks(metrics)[:3] == [("raw", 40.0), ("raw", 80.0), ("pp", 40.0)]
        assert caps_in(metrics) == [40.0, 80.0]
        block = select_block(metrics, "pp_med", 40)
        assert block["night/abs_rel"] == 3 + 0.4 + 0.1
        assert block["skipped"] == 3.0 and "raw/40m/night/abs_rel" not in block
        with pytest.raises(KeyError, match="60m"):
            select_block(metrics, "raw", 60)
        assert groups_in(metrics) == ["night"]  # protocol keys are not short groups

    def test_headline_keys(self):
        metrics = fake_protocol()
        short = headline_keys(metrics, 80.0)
        assert short["night/abs_rel"] == metrics["raw/80m/night/abs_rel"]
        assert short["night/abs_rel_med"] == metrics["med/80m/night/abs_rel"]
        assert short["all/count"] == 12.0 and short["skipped"] == 0.0
        assert metrics_table(short).count("\n") == 2 + 3  # works on the short keys

    def test_protocol_table(self):
        rows = table_rows(protocol_table(fake_protocol(), 40.0, modes=["raw", "pp_med"]))
        assert rows[0][:4] == ["group", "mode", "count", "AbsRel"]
        assert [r[:2] for r in rows[2:8]] == [
            ["day-clear", "raw"], ["day-clear", "pp_med"], ["night", "raw"],
            ["night", "pp_med"], ["all", "raw"], ["all", "pp_med"]]
        assert rows[2][3] == f"{0.4:.3f}" and rows[3][3] == f"{3.4:.3f}"
        assert rows[4][2] == "11"
        assert rows[-1] == ["Images without valid GT below 40m: 0"]
        with pytest.raises(KeyError, match="cap 60m"):
            protocol_table(fake_protocol(), 60.0)

    def test_write_metrics_protocol_csv(self, tmp_path):
        metrics = {**fake_protocol(caps=(50.0,), modes=("raw", "med")), "all/count": 12.0,
                   "all/abs_rel": 0.5, "skipped": 0.0}
        json_path, csv_path = write_metrics(tmp_path, metrics)
        assert json.loads(json_path.read_text()) == metrics
        with csv_path.open(newline="") as handle:
            table = list(csv.DictReader(handle))
        assert list(table[0]) == ["mode", "cap_m", "group", "count", *METRIC_NAMES, "skipped"]
        assert [(r["mode"], r["cap_m"], r["group"]) for r in table] == [
            ("raw", "50", "day-clear"), ("raw", "50", "night"), ("raw", "50", "all"),
            ("med", "50", "day-clear"), ("med", "50", "night"), ("med", "50", "all")]
        assert float(table[4]["a1"]) == metrics["med/50m/night/a1"]
