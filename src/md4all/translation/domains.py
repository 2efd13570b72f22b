"""Unpaired image lists for translation training, from a dataset's own split::

    python -m md4all.translation.domains dataset=synthetic domains.out=outputs/translation/domains

Composes ``conf/domains.yaml``. The reader of ``domains.split`` (train) is opened once per group
of ``domains.groups`` with that group's conditions (day-clear; night = night-clear + night-rain;
rain = day-rain) and the key frame of every item is listed in ``<out>/<group>.txt``, one
absolute path a line: the ``translate.domain_a`` / ``domain_b`` inputs of
:mod:`md4all.translation.train`. The lists hold the very items depth training reads (same
split, static-frame filter, context requirement), so a translator learns on md4all's own frames.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from torch.utils.data import Dataset

from md4all.cli import hydra_entry_point
from md4all.io import write_bytes_atomic
from md4all.translation.batch import dataset_root, frame_filenames, prepared_split

log = logging.getLogger(__name__)


def key_frame_files(factory: Callable[..., Dataset], conditions: Sequence[str]) -> list[Path]:
    """The key-frame camera files of a reader split's items of ``conditions`` (sorted, unique)."""
    dataset = factory(conditions=list(conditions))
    root = dataset_root(dataset)
    files = set()
    for i in range(len(dataset)):  # type: ignore[arg-type]
        names = frame_filenames(dataset, i)
        if names is None:
            raise ValueError(f"{type(dataset).__name__} cannot name its items' files without "
                             "reading them (no filenames(i)); list its images by hand")
        files.add((root / names[0]).resolve())
    return sorted(files)


def write_domain_lists(factory: Callable[..., Dataset], groups: Mapping[str, Sequence[str]],
                       out: Path, overwrite: bool = False) -> dict[str, int]:
    """``<out>/<group>.txt`` for each group with frames; returns group -> number of images.

    Raises:
        FileExistsError: a list exists and ``overwrite`` is false (before anything is written).
        ValueError: a group names no condition.
    """
    out = Path(out)
    for group, conditions in groups.items():
        if not conditions:
            raise ValueError(f"domains.groups.{group} names no condition")
        if (out / f"{group}.txt").exists() and not overwrite:
            raise FileExistsError(f"{out / f'{group}.txt'} exists; pass domains.overwrite=true "
                                  "to rewrite it or choose another domains.out")
    counts = {}
    for group, conditions in groups.items():
        files = key_frame_files(factory, conditions)
        counts[group] = len(files)
        if not files:
            log.warning("domains.groups.%s (%s): the split has no such frames; no list written",
                        group, ", ".join(conditions))
            continue
        write_bytes_atomic(out / f"{group}.txt", "".join(f"{f}\n" for f in files).encode())
        log.info("%s: %d images (%s)", out / f"{group}.txt", len(files), ", ".join(conditions))
    return counts


def domain_lists(cfg: DictConfig) -> dict[str, int]:
    """Write the lists ``cfg.domains`` describes; returns group -> number of images."""
    options = cfg.domains
    out = Path(options.out)  # a missing domains.out fails before any data is touched
    factory = prepared_split(cfg, options.split, "domains.split")
    groups = OmegaConf.to_container(options.groups, resolve=True)
    return write_domain_lists(factory, groups, out, bool(options.overwrite))


@hydra_entry_point("md4all.translation.domains", "domains")
def main(cfg: DictConfig) -> None:
    """Hydra entry point."""
    domain_lists(cfg)


if __name__ == "__main__":
    sys.exit(main())
