"""md4all.translation.boreas: tags, conditions, camera frames, the domain lists and the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest

from fixtures.boreas import SEQUENCES, write_boreas
from md4all.translation.boreas import (
    camera_frames,
    condition_of,
    domain_lists,
    main,
    read_tags,
    write_lists,
)
from md4all.translation.data import list_images


@pytest.fixture(scope="module")
def boreas(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("boreas")
    return root, write_boreas(root)


def test_conditions_from_tags() -> None:
    assert condition_of(["sun"]) == "day-clear"
    assert condition_of([]) == "day-clear"
    assert condition_of(["snow", "overcast"]) == "snow"
    assert condition_of(["rain"]) is None
    assert condition_of(["snow", "night"]) is None
    assert condition_of(["night"]) is None


def test_read_tags(boreas: tuple[Path, Path], tmp_path: Path) -> None:
    tags = read_tags(boreas[1])
    assert tags["boreas-2021-01-26-11-22"] == {"snow"}  # a plain string tag
    assert tags["boreas-2021-01-26-10-59"] == {"snow", "overcast"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("sequence-1: [snow]\n")
    with pytest.raises(ValueError, match="not a Boreas sequence name"):
        read_tags(bad)
    bad.write_text("boreas-2021-01-26-10-59: {snow: 1}\n")
    with pytest.raises(ValueError, match="must be a string or a list"):
        read_tags(bad)
    with pytest.raises(FileNotFoundError, match="--tags"):
        read_tags(tmp_path / "none.yaml")


def test_camera_frames_in_time_order(boreas: tuple[Path, Path]) -> None:
    frames = camera_frames(boreas[0] / "boreas-2020-11-26-13-58")
    stamps = [int(p.stem) for p in frames]
    assert len(frames) == 5 and stamps == sorted(stamps)
    assert len(str(stamps[0])) < len(str(stamps[1]))  # numeric, not lexicographic order


def test_domain_lists(boreas: tuple[Path, Path]) -> None:
    root, tags_file = boreas
    lists = domain_lists(root, read_tags(tags_file))
    n = {name: spec[1] for name, spec in SEQUENCES.items()}
    assert len(lists["day-clear"]) == n["boreas-2020-11-26-13-58"]
    assert len(lists["snow"]) == n["boreas-2021-01-26-10-59"] + n["boreas-2021-01-26-11-22"]
    assert {p.parent.parent.name for p in lists["snow"]} == {"boreas-2021-01-26-10-59",
                                                             "boreas-2021-01-26-11-22"}
    every = domain_lists(root, read_tags(tags_file), every=2)
    assert len(every["snow"]) == 2 + 2  # frames 0, 2 of 4 and 0, 2 of 3
    assert every["day-clear"] == lists["day-clear"][::2]


def test_untagged_sequences_are_left_out(boreas: tuple[Path, Path]) -> None:
    tags = read_tags(boreas[1])
    del tags["boreas-2020-11-26-13-58"]
    assert domain_lists(boreas[0], tags)["day-clear"] == []


def test_missing_files_are_named(boreas: tuple[Path, Path], tmp_path: Path) -> None:
    tags = read_tags(boreas[1])
    with pytest.raises(FileNotFoundError, match="boreas-2030-01-01-00-00: the tag file names"):
        domain_lists(boreas[0], {**tags, "boreas-2030-01-01-00-00": {"sun"}})
    with pytest.raises(FileNotFoundError, match="--root"):
        domain_lists(tmp_path / "none", tags)
    (tmp_path / "boreas-2030-01-01-00-00" / "lidar").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match=r"camera: no such folder"):
        camera_frames(tmp_path / "boreas-2030-01-01-00-00")
    (tmp_path / "boreas-2030-01-01-00-00" / "camera").mkdir()
    (tmp_path / "boreas-2030-01-01-00-00" / "camera" / "frame.png").write_bytes(b"")
    with pytest.raises(ValueError, match="frame.png: expected a camera image named"):
        camera_frames(tmp_path / "boreas-2030-01-01-00-00")
    with pytest.raises(ValueError, match="no Boreas frames for day-clear"):
        write_lists({"day-clear": [], "snow": [Path("x.png")]}, tmp_path)


def test_cli_writes_lists_the_translation_data_reads(boreas: tuple[Path, Path], tmp_path: Path,
                                                     capsys: pytest.CaptureFixture) -> None:
    root, tags_file = boreas
    assert main(["--root", str(root), "--tags", str(tags_file), "--out", str(tmp_path)]) == 0
    assert "snow: 7 frames" in capsys.readouterr().out
    expected = domain_lists(root, read_tags(tags_file))
    for condition in ("day-clear", "snow"):
        assert list_images(tmp_path / f"{condition}.txt") == expected[condition]
    assert main(["--root", str(tmp_path / "none"), "--tags", str(tags_file),
                 "--out", str(tmp_path)]) == 2
