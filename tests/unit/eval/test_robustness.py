"""md4all.eval.robustness: the corruption benchmark's passes, scores and reports."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from md4all.data import keys
from md4all.eval.robustness import (
    BENCHMARK_ORDER,
    CorruptingTransform,
    CorruptionOptions,
    depth_error,
    frame_subset,
    latex_table,
    load_results,
    markdown_table,
    summarise,
    write_corruption_report,
)


def _scores(abs_rel: float, a1: float) -> dict[str, float]:
    return {"abs_rel": abs_rel, "a1": a1, "dee": depth_error({"abs_rel": abs_rel, "a1": a1})}


def _results(clean: tuple[float, float], corrupted: dict[str, list[tuple[float, float]]]
             ) -> dict:
    return {"clean": _scores(*clean), "frames": 4, "condition": None, "median_scaling": False,
            "corrupted": {name: {str(s + 1): _scores(*v) for s, v in enumerate(levels)}
                          for name, levels in corrupted.items()}}


def test_the_scores_are_robodepths() -> None:
    assert depth_error({"abs_rel": 0.2, "a1": 0.8}) == pytest.approx(0.2)  # (0.2 - 0.8 + 1) / 2
    ours = _results((0.1, 0.9), {"fog": [(0.2, 0.8), (0.4, 0.6)], "dark": [(0.1, 0.9)] * 2})
    base = _results((0.1, 0.9), {"fog": [(0.3, 0.7), (0.5, 0.5)], "dark": [(0.2, 0.8)] * 2})
    summary = summarise(ours, base)
    fog = summary["per_corruption"]["fog"]
    # DEE: clean 0.1, fog 0.2 and 0.4; the baseline's fog 0.3 and 0.5; dark 0.1 vs 0.2
    assert fog["abs_rel"] == pytest.approx(0.3) and fog["dee"] == pytest.approx(0.3)
    assert fog["rr"] == pytest.approx(100 * (0.8 + 0.6) / (2 * 0.9))
    assert fog["ce"] == pytest.approx(100 * 0.6 / 0.8)
    assert summary["per_corruption"]["dark"]["ce"] == pytest.approx(50.0)
    assert summary["mCE"] == pytest.approx((75.0 + 50.0) / 2)
    assert summary["mRR"] == pytest.approx((fog["rr"] + 100.0) / 2)
    assert "mCE" not in summarise(ours)
    with pytest.raises(ValueError, match="lack dark"):
        summarise(ours, _results((0.1, 0.9), {"fog": [(0.3, 0.7), (0.5, 0.5)]}))


def test_the_frames_are_evenly_spaced_within_a_condition() -> None:
    conditions = ["day-clear", "night"] * 10
    assert frame_subset(conditions, None, None) == list(range(20))
    assert frame_subset(conditions, 3, "day-clear") == [0, 8, 18]  # of 0, 2, ..., 18
    with pytest.raises(ValueError, match="no frame of that condition"):
        frame_subset(conditions, 3, "fog")


def test_options_name_what_is_wrong() -> None:
    assert CorruptionOptions().corruption_names() == BENCHMARK_ORDER and len(BENCHMARK_ORDER) == 18
    with pytest.raises(ValueError, match="unknown \\['rain'\\]"):
        CorruptionOptions(names=("rain",)).corruption_names()
    with pytest.raises(ValueError, match="levels 1-5"):
        CorruptionOptions(severities=(0, 1)).corruption_names()


def test_the_key_frame_is_corrupted_before_the_transform_seeded_per_frame() -> None:
    image = np.random.default_rng(0).integers(0, 256, (12, 16, 3), dtype=np.uint8)
    item = {keys.IMAGE: {0: image, -1: image}, keys.FILENAME: {0: "a.jpg", -1: "b.jpg"}}
    seen = []
    transform = CorruptingTransform(lambda it: seen.append(it) or it, "gaussian_noise", 3)
    out = transform(item)
    assert out[keys.IMAGE][0].dtype == np.uint8 and not np.array_equal(out[keys.IMAGE][0], image)
    assert out[keys.IMAGE][-1] is image and item[keys.IMAGE][0] is image  # the rest untouched
    again = transform(item)
    assert np.array_equal(again[keys.IMAGE][0], out[keys.IMAGE][0])  # same frame, same noise
    other = transform({**item, keys.FILENAME: {0: "c.jpg", -1: "b.jpg"}})
    assert not np.array_equal(other[keys.IMAGE][0], out[keys.IMAGE][0])
    with pytest.raises(ValueError, match="a.jpg.*uint8"):
        transform({**item, keys.IMAGE: {0: image / 255.0}})


def test_the_report_files(tmp_path: Path) -> None:
    ours = _results((0.1, 0.9), {"fog": [(0.2, 0.8), (0.4, 0.6)]})
    summary = summarise(ours, ours)
    table = markdown_table(ours, summary, "test")
    assert "| fog | 0.200 | 0.400 | 0.300 | 0.300 |" in table and "mCE 100.0 %" in table
    assert "fog" in latex_table(ours, summary) and "\\toprule" in latex_table(ours, summary)
    written = write_corruption_report(tmp_path, ours, summary, "test")
    assert [p.name for p in written] == ["corruptions.json", "corruptions.md", "corruptions.tex",
                                         "corruptions.png"]
    assert (tmp_path / "corruptions.png").read_bytes()[:4] == b"\x89PNG"
    assert load_results(tmp_path) == json.loads(json.dumps(ours))
    with pytest.raises(FileExistsError):
        write_corruption_report(tmp_path, ours, summary, "test")  # nothing overwritten
    with pytest.raises(ValueError, match="not a corruptions.json"):
        load_results(tmp_path / "missing.json")


def test_the_config_is_checked_before_any_pass(tmp_path: Path) -> None:
    from omegaconf import OmegaConf

    from md4all.evaluate import corruption_setup

    def cfg(**corruptions):
        node = {"names": None, "severities": [1, 5], "frames": None, "condition": None,
                "median_scaling": False, "seed": 0, "baseline": None, **corruptions}
        return OmegaConf.create({"eval": {"corruptions": node}})

    assert corruption_setup(cfg()) is None  # off
    options, baseline = corruption_setup(cfg(names="all"))
    assert options.corruption_names() == BENCHMARK_ORDER and options.severities == (1, 5)
    assert baseline is None
    with pytest.raises(ValueError, match="eval.corruptions: .*unknown \\['rain'\\]"):
        corruption_setup(cfg(names=["rain"]))
    with pytest.raises(ValueError, match="eval.corruptions.baseline=.*nowhere"):
        corruption_setup(cfg(names=["fog"], baseline=str(tmp_path / "nowhere")))
