"""Translate every easy training frame of a dataset into the md4all translated layout.

For each item of a reader split (the same items training uses: the split, conditions,
static-frame filter and context requirement of the dataset config) whose condition is the
easy ``source_condition``, the key frame (``frames="all"``: every context frame too, for
ablations A2/A6/A7) is resized to the network size exactly as the reader's images are (the
RobotCar reader has already cropped the bonnet: 1280x960 -> 1280x768 -> 544x320), translated
and written to ``<dataroot>/translated/<name>/<the frame's relative path>`` in the frame's own
format (``.jpg`` nuScenes, ``.png`` RobotCar) — the path :mod:`md4all.data.mixing` reads.

- Resumable: an existing output is skipped (``overwrite`` re-translates); every image is written
  atomically (temporary file + rename), so a killed run leaves no partial file.
- Reproducible: randomness (ForkGAN noise if enabled, the image-space translators' noise) is
  seeded per frame from ``seed`` and the frame's path, independent of batching and order.
- ``<dataroot>/translated/<name>/manifest.json`` records the translator (for GANs the
  generator file's path and SHA-256), the size, the dataset and every file produced. A folder
  whose manifest names another translator is refused (choose another ``name``).
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig
from PIL import Image
from torch.utils.data import DataLoader, Dataset, Subset
from tqdm import tqdm

from md4all.data import keys
from md4all.data.conditions import DAY_CLEAR
from md4all.data.mixing import translated_path
from md4all.data.transforms import resize_image
from md4all.io import write_image_atomic, write_json_atomic
from md4all.translation.translators import Translator, frame_seed

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "md4all-translations/1"
FRAMES = ("key", "all")
INTERPOLATIONS = ("area", "lanczos")


def resize_frame(image: np.ndarray, height: int, width: int, interpolation: str = "area") -> np.ndarray:
    """``[H,W,3]`` uint8 at the network size: ``area`` = the readers' resize (what the depth
    net's easy input gets), ``lanczos`` = PIL's, as the authors' ``translate_simple.py``."""
    if interpolation == "area":
        return resize_image(image, height, width)
    if interpolation == "lanczos":
        if image.shape[:2] == (height, width):
            return image
        return np.asarray(Image.fromarray(image).resize((width, height), Image.Resampling.LANCZOS))
    raise ValueError(f"translate.interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")


class FrameExtractor:
    """Reader transform: raw item -> ``{"images": [N,H,W,3] uint8, "names": [N relative paths]}``.

    Items whose condition is not ``source_condition`` yield no frame.
    """

    def __init__(self, height: int, width: int, frames: str = "key",
                 source_condition: str = DAY_CLEAR, interpolation: str = "area") -> None:
        if frames not in FRAMES:
            raise ValueError(f"translate.frames must be one of {FRAMES}, got {frames!r}")
        resize_frame(np.zeros((4, 4, 3), np.uint8), 4, 4, interpolation)  # validates the name
        self.height, self.width = height, width
        self.frames, self.source_condition = frames, source_condition
        self.interpolation = interpolation

    def __call__(self, item: Mapping[str, Any]) -> dict[str, Any]:
        if item[keys.CONDITION] != self.source_condition:
            return {"images": torch.zeros(0, self.height, self.width, 3, dtype=torch.uint8),
                    "names": []}
        fids = [0] if self.frames == "key" else sorted(item[keys.IMAGE])
        images = [resize_frame(item[keys.IMAGE][f], self.height, self.width, self.interpolation)
                  for f in fids]
        return {"images": torch.from_numpy(np.stack(images)),
                "names": [str(item[keys.FILENAME][f]) for f in fids]}


def collate_frames(items: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Concatenate the frames of several items."""
    return {"images": torch.cat([it["images"] for it in items]),
            "names": [n for it in items for n in it["names"]]}


def prepared_split(cfg: DictConfig, split: str, key: str) -> Callable[..., Dataset]:
    """The reader factory of the dataset config's ``split`` (``cfg.data``), its data prepared
    (e.g. the synthetic world generated on first use).

    Raises:
        ValueError: the dataset defines no such split (naming the config ``key``).
    """
    datamodule = instantiate(cfg.data)
    factory = datamodule.factories.get(split)
    if factory is None:
        raise ValueError(f"dataset={cfg.dataset.name} defines no '{split}' split ({key})")
    datamodule.prepare_data()
    return factory


def dataset_root(dataset: Dataset) -> Path:
    """The folder that holds ``translated/`` (nuScenes: the version's dataroot; RobotCar: root)."""
    for attribute in ("dataroot", "root"):
        value = getattr(dataset, attribute, None)
        if value is not None:
            return Path(value)
    raise ValueError(f"{type(dataset).__name__} has neither .dataroot nor .root: cannot tell "
                     "where translated/ belongs")


def frame_filenames(dataset: Dataset, i: int) -> dict[int, str] | None:
    """Frame id -> path (relative to the dataroot) of item ``i`` without reading images: the
    reader's ``filenames(i)`` (NuScenesDepth, RobotCarDepth); None for a reader without it."""
    filenames = getattr(dataset, "filenames", None)
    if not callable(filenames):
        return None
    return {int(f): str(name) for f, name in filenames(i).items()}


def _chunks(seq: Sequence[int], size: int) -> Iterator[Sequence[int]]:
    for start in range(0, len(seq), size):
        yield seq[start:start + size]


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The manifest of a translated folder, or None if it has none.

    Raises:
        ValueError: the manifest exists but is unreadable.
    """
    path = folder / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: unreadable translation manifest ({error}); move it away to "
                         "start over") from error


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def translate_split(
    factory: Callable[..., Dataset],
    translator: Translator,
    name: str,
    height: int,
    width: int,
    *,
    frames: str = "key",
    source_condition: str = DAY_CLEAR,
    batch_size: int = 8,
    num_workers: int = 4,
    device: str | torch.device = "cpu",
    seed: int = 0,
    interpolation: str = "area",
    jpeg_quality: int = 95,
    overwrite: bool = False,
    limit: int | None = None,
    dataset_info: Mapping[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Translate one reader split into ``<dataroot>/translated/<name>/`` (see the module docstring).

    Args:
        factory: ``f(transform=...) -> Dataset``, a reader split (e.g. ``DepthDataModule.factories
            ["train"]``); the raw items must carry ``IMAGE``, ``FILENAME`` and ``CONDITION``.
        translator: produces the images (moved to ``device``).
        name: the output folder under ``translated/`` (``night``, ``rain``, ``night-cyclegan``...).
        height, width: the network input size the translations are stored at.
        frames: ``key`` (md4all) or ``all`` (context frames too).
        source_condition: only items of this condition are translated.
        batch_size: frames per translator call; ``num_workers``: DataLoader processes.
        seed: per-frame seeds derive from it.
        interpolation: ``area`` or ``lanczos`` (see :func:`resize_frame`).
        overwrite: re-translate existing outputs (and accept a manifest of another translator).
        limit: translate at most this many items (smoke runs).
        dataset_info: recorded in the manifest (dataset name, split).

    Returns:
        The manifest (also written to ``translated/<name>/manifest.json``).
    """
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name or ""):
        raise ValueError(f"translate.name must be one folder name under translated/ (letters, "
                         f"digits, '.', '_', '-'), got {name!r}")
    if height % translator.multiple or width % translator.multiple:
        raise ValueError(f"{type(translator).__name__} needs sizes that are multiples of "
                         f"{translator.multiple}; the dataset size is {width}x{height}")
    extractor = FrameExtractor(height, width, frames, source_condition, interpolation)
    dataset = factory(transform=extractor)
    root = dataset_root(dataset)
    folder = root / "translated" / name
    identity = translator.identity()
    previous = read_manifest(folder)
    files: set[str] = set()
    same = False
    if previous is not None:
        same = previous.get("identity") == identity and previous.get("size") == [height, width]
        if same:
            files = set(previous.get("files", []))
        elif not overwrite:
            raise FileExistsError(
                f"{folder} holds translations by another translator or size (manifest: "
                f"{json.dumps(previous.get('identity'))} at {previous.get('size')}; now: "
                f"{json.dumps(identity)} at {[height, width]}); choose another translate.name "
                "or pass translate.overwrite=true to re-translate")

    def output(rel: str) -> Path:
        return translated_path(root, name, rel)

    conditions = (dataset.conditions_of_items() if hasattr(dataset, "conditions_of_items")
                  else None)
    todo: list[int] = []
    existing: set[str] = set()  # outputs found on disk (unique names)
    for i in range(len(dataset)):  # type: ignore[arg-type]
        if conditions is not None and conditions[i] != source_condition:
            continue
        names = frame_filenames(dataset, i)
        if names is not None and not overwrite:
            wanted = [names[0]] if frames == "key" else list(names.values())
            if all(output(n).exists() for n in wanted):
                existing.update(wanted)
                continue
        todo.append(i)
    complete = limit is None or limit >= len(todo)
    if limit is not None:
        todo = todo[:limit]
    per_item = 1 if frames == "key" else max(1, len(getattr(dataset, "frame_ids", (0,))))
    log.info("translating %d %s frames of %d items into %s (%d already there)",
             len(todo) * per_item, frames, len(todo), folder, len(existing))

    translator.to(device)
    run = {"started": _now(), "device": str(device), "written": 0, "skipped_existing": 0,
           "items": len(todo)}
    manifest = {
        "format": MANIFEST_FORMAT, "name": name, "size": [height, width], "frames": frames,
        "source_condition": source_condition, "interpolation": interpolation, "seed": seed,
        "dataset": dict(dataset_info or {}), "translator": translator.describe(),
        "identity": identity, "complete": False,
        "runs": [*(previous.get("runs", []) if previous is not None and same else []), run],
    }
    done: set[str] = set()
    loader = DataLoader(Subset(dataset, todo), batch_size=max(1, batch_size // per_item),
                        num_workers=num_workers, collate_fn=collate_frames,
                        pin_memory=torch.device(device).type == "cuda")
    bar = tqdm(total=len(todo) * per_item, unit="frame", desc=f"translate -> {name}",
               disable=not progress)
    try:
        for batch in loader:
            names = batch["names"]
            keep = []
            for j, n in enumerate(names):  # context frames repeat across neighbouring items
                if n in done:
                    continue
                done.add(n)
                if not overwrite and output(n).exists():
                    existing.add(n)
                else:
                    keep.append(j)
            for chunk in _chunks(keep, max(1, batch_size)):
                images = batch["images"][list(chunk)].permute(0, 3, 1, 2).float().div_(255.0)
                seeds = [frame_seed(seed, names[j]) for j in chunk]
                out = translator.translate(images.to(device, non_blocking=True), seeds)
                rgb = (out * 255.0 + 0.5).clamp_(0, 255).to(torch.uint8)
                rgb = rgb.permute(0, 2, 3, 1).cpu().numpy()
                for j, image in zip(chunk, rgb, strict=True):
                    write_image_atomic(output(names[j]), np.ascontiguousarray(image), jpeg_quality)
                    files.add(names[j])
                    run["written"] += 1
            bar.update(len(names))
        manifest["complete"] = complete
    finally:
        bar.close()
        run["finished"] = _now()
        run["skipped_existing"] = len(existing)
        manifest["files"] = sorted(files)
        manifest["counts"] = {"files": len(files), "written": run["written"],
                              "skipped_existing": run["skipped_existing"]}
        untracked = len(existing - files)
        if untracked:
            log.warning("%d images already in %s were kept although no manifest says this "
                        "translator made them (e.g. the synthetic world's own translations); "
                        "choose another translate.name or translate.overwrite=true",
                        untracked, folder)
        if files or previous is not None:  # nothing produced into an untracked folder: no claim
            folder.mkdir(parents=True, exist_ok=True)
            write_json_atomic(folder / MANIFEST, manifest, indent=1)
    log.info("wrote %d translations to %s (%d skipped: already there)", run["written"], folder,
             run["skipped_existing"])
    return manifest
