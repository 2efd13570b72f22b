"""Every paper row resolves to the values recorded before the config redesign (issue 15)."""

from __future__ import annotations

import json
import os

import pytest

from golden.configs import GOLDEN, all_values, without_removed

#: The default suite's sample: each method kind on each dataset, the table-only runs, evaluation.
SAMPLE = ("dataset=nuscenes", "dataset=robotcar", "dataset=synthetic",
          "ablation=A0 dataset=nuscenes", "ablation=A6 dataset=nuscenes",
          "ablation=A11 dataset=nuscenes", "ablation=A15 dataset=synthetic",
          "ablation=sup_ad_dnTr dataset=nuscenes", "ablation=sup_all dataset=synthetic",
          "ablation=robotcar_DD dataset=robotcar", "ablation=gan_degraded_forkgan dataset=robotcar",
          "ablation=dist_30d70n dataset=nuscenes", "evaluate dataset=nuscenes",
          "evaluate dataset=robotcar", "evaluate dataset=synthetic")


def _diff(old: object, new: object, where: str, out: list[str]) -> None:
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new), key=str):
            if key not in new:
                out.append(f"{where}.{key}: missing now (was {old[key]!r})")
            elif key not in old:
                out.append(f"{where}.{key}: new (= {new[key]!r})")
            else:
                _diff(old[key], new[key], f"{where}.{key}", out)
    elif old != new:
        out.append(f"{where}: {old!r} -> {new!r}")


def _compare(golden: dict, values: dict) -> None:
    problems: list[str] = []
    for row in sorted(values):
        _diff(without_removed(golden[row]), values[row], row, problems)
    assert not problems, f"{len(problems)} differences:\n" + "\n".join(problems[:60])


@pytest.mark.slow
def test_every_row_reaches_the_recorded_values() -> None:
    values = all_values()
    if os.environ.get("MD4ALL_WRITE_GOLDEN") == "1":
        GOLDEN.write_text(json.dumps(values, indent=1, sort_keys=True) + "\n")
    golden = json.loads(GOLDEN.read_text())
    assert sorted(values) == sorted(golden), "the set of rows changed"
    _compare(golden, values)


def test_sample_rows_reach_the_recorded_values() -> None:
    golden = json.loads(GOLDEN.read_text())
    assert set(SAMPLE) <= set(golden)
    _compare(golden, all_values(only=SAMPLE))
