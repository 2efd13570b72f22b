"""The translation recipe's bookkeeping: job names, attempts and resume points; domain lists."""

from __future__ import annotations

from pathlib import Path

import pytest

from md4all.data.mixing import translated_label
from md4all.translation.domains import write_domain_lists
from md4all.translation.recipe import Job, attempts, read_finished, resume_point


def test_job_names() -> None:
    job = Job.parse("forkgan:night")
    assert (job.name, job.translation) == ("forkgan-night", "night-forkgan")
    assert Job.parse("cyclegan:rain").translation == "rain-cyclegan"
    for bad in ("forkgan", "stylegan:night", "forkgan:dusk"):
        with pytest.raises(ValueError, match="--job"):
            Job.parse(bad)


def test_translation_variants_keep_their_time_of_day() -> None:
    """``rain-forkgan`` is a day image (day normalisation statistics), ``night-cyclegan`` a night one."""
    assert translated_label("rain-forkgan") == "day-rain-forkgan-translated"
    assert translated_label("night-cyclegan") == "night-cyclegan-translated"
    assert translated_label("fog-x") == "day-fog-x-translated"
    assert translated_label("dusk-gan") == "dusk-gan-translated"


def test_attempts_and_resume_points(tmp_path: Path) -> None:
    job = Job.parse("forkgan:rain")
    assert resume_point(tmp_path, job) == (tmp_path / "forkgan-rain", None)
    (tmp_path / "forkgan-rain").mkdir()           # killed before its first checkpoint
    assert resume_point(tmp_path, job) == (tmp_path / "forkgan-rain-attempt2", None)
    last = tmp_path / "forkgan-rain-attempt2" / "checkpoints" / "last.ckpt"
    last.parent.mkdir(parents=True)
    last.write_bytes(b"x")
    (tmp_path / "forkgan-rain-attempt3").mkdir()  # killed again before a checkpoint
    assert attempts(tmp_path, job) == [tmp_path / "forkgan-rain",
                                      tmp_path / "forkgan-rain-attempt2",
                                      tmp_path / "forkgan-rain-attempt3"]
    assert resume_point(tmp_path, job) == (tmp_path / "forkgan-rain-attempt4", last)
    assert read_finished(tmp_path) == {}
    (tmp_path / "translators.json").write_text("{")
    with pytest.raises(ValueError, match="translators.json: unreadable"):
        read_finished(tmp_path)


class _Reader:
    """A reader split of three items: two day-clear (one repeated frame), one night."""

    def __init__(self, root: Path, conditions: list[str]) -> None:
        items = [("a.jpg", "day-clear"), ("b.jpg", "night-clear"), ("a.jpg", "day-clear"),
                 ("c.jpg", "day-clear")]
        self.dataroot = root
        self.items = [name for name, c in items if c in conditions]

    def __len__(self) -> int:
        return len(self.items)

    def filenames(self, i: int) -> dict[int, str]:
        return {-1: "prev.jpg", 0: self.items[i], 1: "next.jpg"}


def test_domain_lists_hold_each_key_frame_once_and_are_never_overwritten(tmp_path: Path) -> None:
    out = tmp_path / "lists"
    factory = lambda conditions: _Reader(tmp_path, conditions)  # noqa: E731
    groups = {"day-clear": ["day-clear"], "night": ["night-clear", "night-rain"], "rain": ["day-rain"]}
    counts = write_domain_lists(factory, groups, out)
    assert counts == {"day-clear": 2, "night": 1, "rain": 0}
    assert (out / "day-clear.txt").read_text().splitlines() == [
        str((tmp_path / "a.jpg").resolve()), str((tmp_path / "c.jpg").resolve())]
    assert not (out / "rain.txt").exists()  # no such frames: no list
    before = (out / "night.txt").read_text()
    with pytest.raises(FileExistsError, match="night.txt exists; pass domains.overwrite=true"):
        write_domain_lists(factory, {"night": ["day-clear"]}, out)
    assert (out / "night.txt").read_text() == before
    write_domain_lists(factory, {"night": ["day-clear"]}, out, overwrite=True)
    assert (out / "night.txt").read_text() != before
    with pytest.raises(ValueError, match="domains.groups.fog names no condition"):
        write_domain_lists(factory, {"fog": []}, out, overwrite=True)
