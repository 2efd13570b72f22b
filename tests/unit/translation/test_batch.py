"""md4all.translation.batch: the frame paths a translation run takes from the reader interface."""

from __future__ import annotations

from pathlib import Path

from md4all.data import keys
from md4all.data.nuscenes import NuScenesDepth
from md4all.translation.batch import frame_filenames


class _Reader:
    """A reader exposing ``filenames(i)`` with ``Path`` values and string frame ids."""

    def filenames(self, i: int) -> dict[str, Path]:
        return {"0": Path(f"cam/{i}.png"), "-1": Path(f"cam/{i - 1}.png")}


class _Plain:
    filenames = ["cam/0.png"]  # an attribute, not the reader method


def test_frame_filenames_come_from_the_reader_interface() -> None:
    assert frame_filenames(_Reader(), 3) == {0: "cam/3.png", -1: "cam/2.png"}
    assert frame_filenames(_Plain(), 0) is None
    assert frame_filenames(object(), 0) is None  # type: ignore[arg-type]


def test_frame_filenames_are_the_items_filenames(tiny_world: Path, tmp_path: Path) -> None:
    reader = NuScenesDepth(tiny_world, split="train", load_depth=False, cache_dir=tmp_path)
    for i in (0, len(reader) - 1):
        names = frame_filenames(reader, i)
        assert names == {f: str(n) for f, n in reader[i][keys.FILENAME].items()}
        assert all((reader.dataroot / n).is_file() for n in names.values())
