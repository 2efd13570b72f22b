"""Boreas camera frames as unpaired translation domains (spec dense_reference §14)::

    python -m md4all.translation.boreas --root BOREAS_ROOT --tags boreas_tags.yaml --out DIR

Boreas keeps one folder per sequence, ``boreas-YYYY-MM-DD-HH-MM/``, whose ``camera/`` holds the
rectified 2448x2048 PNGs named by their UTC timestamp in microseconds (10 Hz). The weather of a
sequence is a tag on the dataset's download page only (pyboreas ships no table), so the tags come
from a small YAML file, one sequence a line, e.g. ``boreas-2021-01-26-10-59: [snow, overcast]``
(a single tag may be a plain string). The tags decide the condition of every frame:

- ``day-clear``: none of the tags ``rain``, ``snow``, ``night``;
- ``snow``: tagged ``snow`` and not ``night``.

Sequences that are neither, or on disk but not in the tag file, are left out. ``--every N`` keeps
every N-th frame of a sequence (neighbouring 10 Hz frames are near duplicates). The output is one
``.txt`` list per condition (``day-clear.txt``, ``snow.txt``, absolute paths), which
``translate.domain_a/b`` and ``pretrain.domain_a/b`` accept in place of folders.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import yaml

from md4all.cli import entry_point
from md4all.io import write_bytes_atomic

log = logging.getLogger(__name__)

SEQUENCE = re.compile(r"boreas-\d{4}-\d{2}-\d{2}-\d{2}-\d{2}")
TIMESTAMP = re.compile(r"\d+")
# condition -> (tags it needs, tags it must not have)
CONDITIONS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "day-clear": (frozenset(), frozenset({"rain", "snow", "night"})),
    "snow": (frozenset({"snow"}), frozenset({"night"})),
}


def read_tags(path: str | Path) -> dict[str, frozenset[str]]:
    """Sequence name -> its lower-case tags, from the YAML tag file.

    Raises:
        FileNotFoundError: ``path`` is missing.
        ValueError: the file is not a mapping of ``boreas-YYYY-MM-DD-HH-MM`` names to a tag or
            a list of tags.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--tags {path}: no such file (expected a YAML mapping "
                                "boreas-YYYY-MM-DD-HH-MM: [tags])")
    content = yaml.safe_load(path.read_text())
    if not isinstance(content, dict) or not content:
        raise ValueError(f"{path}: expected a YAML mapping of sequence names to tags")
    tags = {}
    for name, value in content.items():
        if not isinstance(name, str) or not SEQUENCE.fullmatch(name):
            raise ValueError(f"{path}: {name!r} is not a Boreas sequence name "
                             "(boreas-YYYY-MM-DD-HH-MM)")
        values = [value] if isinstance(value, str) else value
        if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
            raise ValueError(f"{path}: the tags of {name} must be a string or a list of "
                             f"strings, got {value!r}")
        tags[name] = frozenset(v.strip().lower() for v in values)
    return tags


def condition_of(tags: Iterable[str]) -> str | None:
    """The condition (``day-clear``, ``snow``) a sequence's tags give, ``None`` for neither."""
    tags = frozenset(tags)
    for condition, (needed, excluded) in CONDITIONS.items():
        if needed <= tags and not tags & excluded:
            return condition
    return None


def camera_frames(sequence: Path) -> list[Path]:
    """The sequence's ``camera/<timestamp>.png`` files in time order.

    Raises:
        FileNotFoundError: ``camera/`` is missing or holds no PNG.
        ValueError: a PNG is not named by an integer timestamp.
    """
    camera = sequence / "camera"
    if not camera.is_dir():
        raise FileNotFoundError(f"{camera}: no such folder (a Boreas sequence keeps its "
                                "images in camera/<timestamp>.png)")
    frames = []
    for file in camera.glob("*.png"):
        if not TIMESTAMP.fullmatch(file.stem):
            raise ValueError(f"{file}: expected a camera image named <microseconds>.png")
        frames.append((int(file.stem), file))
    if not frames:
        raise FileNotFoundError(f"{camera}: no camera PNGs")
    return [file for _, file in sorted(frames)]


def domain_lists(root: str | Path, tags: Mapping[str, Iterable[str]],
                 every: int = 1) -> dict[str, list[Path]]:
    """Condition -> the camera frames of its tagged sequences (every ``every``-th frame).

    Raises:
        FileNotFoundError: ``root`` or a tagged sequence's folder is missing.
        ValueError: ``every`` < 1.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"--root {root}: no such folder (expected the Boreas root with "
                                "boreas-YYYY-MM-DD-HH-MM/ sequence folders)")
    if every < 1:
        raise ValueError(f"--every must be >= 1, got {every}")
    untagged = sorted(p.name for p in root.iterdir()
                      if p.is_dir() and SEQUENCE.fullmatch(p.name) and p.name not in tags)
    if untagged:
        log.info("%d sequences under %s have no tags and are left out: %s", len(untagged), root,
                 ", ".join(untagged))
    lists: dict[str, list[Path]] = {condition: [] for condition in CONDITIONS}
    for name in sorted(tags):
        condition = condition_of(tags[name])
        sequence = root / name
        if not sequence.is_dir():
            raise FileNotFoundError(f"{sequence}: the tag file names this sequence but its "
                                    "folder is missing")
        if condition is not None:
            lists[condition].extend(camera_frames(sequence)[::every])
    return lists


def write_lists(lists: Mapping[str, Sequence[Path]], out: str | Path) -> dict[str, Path]:
    """Write ``<out>/<condition>.txt`` (one absolute image path a line); returns the files.

    Raises:
        ValueError: a condition has no frame (its list would be useless for training).
    """
    out = Path(out)
    empty = [condition for condition, frames in lists.items() if not frames]
    if empty:
        raise ValueError(f"no Boreas frames for {', '.join(empty)}: tag at least one sequence "
                         "with that condition")
    files = {}
    for condition, frames in lists.items():
        text = "".join(f"{Path(frame).resolve()}\n" for frame in frames)
        files[condition] = write_bytes_atomic(out / f"{condition}.txt", text.encode())
    return files


@entry_point("md4all.translation.boreas")
def main(argv: Sequence[str] | None = None) -> int:
    """Command line: write the day-clear / snow image lists of a Boreas download."""
    parser = argparse.ArgumentParser(prog="python -m md4all.translation.boreas",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True, help="the Boreas root folder")
    parser.add_argument("--tags", type=Path, required=True, help="YAML: sequence -> tags")
    parser.add_argument("--out", type=Path, required=True, help="folder of the .txt lists")
    parser.add_argument("--every", type=int, default=1, help="keep every N-th frame (1)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    lists = domain_lists(args.root, read_tags(args.tags), args.every)
    for condition, file in write_lists(lists, args.out).items():
        print(f"{condition}: {len(lists[condition])} frames -> {file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
