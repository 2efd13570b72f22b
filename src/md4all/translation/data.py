"""Unpaired image folders for translation training (spec B.6, the port's ``unaligned`` mode).

Domain A (e.g. day / day-clear frames) and domain B (night or rain frames) are two folders of
images, searched recursively, or two ``.txt`` lists of image paths. One item pairs A image ``i`` with a random B image (the port's
default) or B image ``i`` (``serial_batches``). Each image is, independently: optionally cropped
to a fixed box (``source_crop``; RobotCar's bonnet: ``[0, 0, 768, 1280]``), resized to
``load_size``, randomly cropped to ``crop_size`` and flipped left-right, then scaled to [-1, 1].
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset
from typing_extensions import override

from md4all.io import read_image

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".tif", ".tiff", ".webp")


def list_images(folder: str | Path, key: str = "folder") -> list[Path]:
    """All image files under ``folder`` (recursive, sorted), or those a ``.txt`` list names.

    A list file holds one image path a line (relative paths are relative to the list's folder;
    blank lines and ``#`` comments are skipped), e.g. the domain lists of
    :mod:`md4all.translation.boreas`.

    Raises:
        FileNotFoundError: ``folder`` is missing or holds no image, or a listed image is missing
            (naming ``key``).
    """
    folder = Path(folder)
    if folder.is_file() and folder.suffix.lower() == ".txt":
        return _read_list(folder, key)
    if not folder.is_dir():
        raise FileNotFoundError(f"{key}={folder}: no such folder (expected a folder of images "
                                "or a .txt list of images)")
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES
                   and p.is_file() and not p.name.startswith("."))
    if not files:
        raise FileNotFoundError(f"{key}={folder}: no image files ({', '.join(IMAGE_SUFFIXES)}) "
                                "found in it or its sub-folders")
    return files


def _read_list(list_file: Path, key: str) -> list[Path]:
    files = []
    for number, line in enumerate(list_file.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        path = Path(line) if Path(line).is_absolute() else list_file.parent / line
        if not path.is_file():
            raise FileNotFoundError(f"{key}={list_file}: line {number} names {path}, which is "
                                    "not a file")
        files.append(path)
    if not files:
        raise FileNotFoundError(f"{key}={list_file}: the list names no image")
    return files


def resize(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """``[H,W,3]`` uint8 resized (area when shrinking, bicubic when enlarging)."""
    if image.shape[:2] == (height, width):
        return image
    shrink = height <= image.shape[0] and width <= image.shape[1]
    return cv2.resize(image, (width, height),
                      interpolation=cv2.INTER_AREA if shrink else cv2.INTER_CUBIC)


def to_signed_tensor(image: np.ndarray) -> Tensor:
    """``[H,W,3]`` uint8 -> ``[3,H,W]`` float32 in [-1, 1] (Normalize(0.5, 0.5))."""
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 127.5 - 1.0


def _size(value: Sequence[int] | None, key: str) -> tuple[int, int] | None:
    if value is None:
        return None
    if len(value) != 2 or min(value) <= 0:
        raise ValueError(f"{key} must be [height, width] with positive entries, got {list(value)}")
    return int(value[0]), int(value[1])


class UnpairedImages(Dataset):
    """Items ``{"a": [3,h,w], "b": [3,h,w]}`` in [-1, 1] plus their paths (``a_path``, ``b_path``).

    Args:
        domain_a, domain_b: folders of images or ``.txt`` lists of image paths.
        load_size: ``[H, W]`` every image is resized to.
        crop_size: ``[h, w]`` random crop after the resize (``None``: no crop); the output size
            (crop or load) must be a multiple of 4.
        source_crop: ``[top, left, height, width]`` cut from each source image before resizing.
        flip: random horizontal flips.
        serial_batches: pair A ``i`` with B ``i`` instead of a random B image.
        length: items per epoch (``None``: ``max(|A|, |B|)``, the port's).
        config_key: the config group of the folders, for the error messages (``translate``,
            ``pretrain``).
    """

    def __init__(self, domain_a: str | Path, domain_b: str | Path,
                 load_size: Sequence[int] = (320, 576), crop_size: Sequence[int] | None = None,
                 source_crop: Sequence[int] | None = None, flip: bool = True,
                 serial_batches: bool = False, length: int | None = None,
                 config_key: str = "translate") -> None:
        self.files_a = list_images(domain_a, f"{config_key}.domain_a")
        self.files_b = list_images(domain_b, f"{config_key}.domain_b")
        self.load_size = _size(load_size, "translate.load_size")
        self.crop_size = _size(crop_size, "translate.crop_size")
        out = self.crop_size or self.load_size
        if out[0] % 4 or out[1] % 4:
            raise ValueError(f"the training image size {out[0]}x{out[1]} (translate.crop_size or "
                             "translate.load_size) must be a multiple of 4")
        if self.crop_size and (self.crop_size[0] > self.load_size[0]
                               or self.crop_size[1] > self.load_size[1]):
            raise ValueError(f"translate.crop_size {list(self.crop_size)} exceeds "
                             f"translate.load_size {list(self.load_size)}")
        if source_crop is not None and len(source_crop) != 4:
            raise ValueError(f"{config_key}.source_crop must be [top, left, height, width], got "
                             f"{list(source_crop)}")
        self.source_crop = tuple(int(v) for v in source_crop) if source_crop else None
        self.config_key = config_key
        self.flip, self.serial_batches = flip, serial_batches
        self.length = length or max(len(self.files_a), len(self.files_b))

    def __len__(self) -> int:
        return self.length

    def load(self, path: Path, train: bool = True) -> Tensor:
        """One image through the pipeline; ``train=False``: centre crop, no flip."""
        image = read_image(path)
        if self.source_crop is not None:
            top, left, height, width = self.source_crop
            if top + height > image.shape[0] or left + width > image.shape[1]:
                raise ValueError(f"{path}: {self.config_key}.source_crop "
                                 f"{list(self.source_crop)} does not fit the image "
                                 f"({image.shape[1]}x{image.shape[0]})")
            image = image[top:top + height, left:left + width]
        image = resize(image, *self.load_size)
        if self.crop_size is not None:
            h, w = self.crop_size
            if train:
                top = int(torch.randint(self.load_size[0] - h + 1, ()).item())
                left = int(torch.randint(self.load_size[1] - w + 1, ()).item())
            else:
                top, left = (self.load_size[0] - h) // 2, (self.load_size[1] - w) // 2
            image = image[top:top + h, left:left + w]
        if train and self.flip and torch.rand(()).item() < 0.5:
            image = image[:, ::-1]
        return to_signed_tensor(image)

    def __getitem__(self, i: int) -> dict[str, Any]:
        path_a = self.files_a[i % len(self.files_a)]
        if self.serial_batches:
            path_b = self.files_b[i % len(self.files_b)]
        else:
            path_b = self.files_b[int(torch.randint(len(self.files_b), ()).item())]
        return {"a": self.load(path_a), "b": self.load(path_b),
                "a_path": str(path_a), "b_path": str(path_b)}

    def preview(self, n: int) -> dict[str, Tensor]:
        """The first ``n`` images of each domain, without random crop or flip: ``[n,3,h,w]``."""
        n_a, n_b = min(n, len(self.files_a)), min(n, len(self.files_b))
        return {"a": torch.stack([self.load(p, train=False) for p in self.files_a[:n_a]]),
                "b": torch.stack([self.load(p, train=False) for p in self.files_b[:n_b]])}


class UnpairedDataModule(L.LightningDataModule):
    """Serves :class:`UnpairedImages` batches; :meth:`preview` gives the fixed sample-grid images.

    Args: those of :class:`UnpairedImages`, plus ``batch_size``, ``num_workers`` and
    ``preview_size`` (pairs shown in the per-epoch sample grid).
    """

    def __init__(self, domain_a: str | Path, domain_b: str | Path,
                 load_size: Sequence[int] = (320, 576), crop_size: Sequence[int] | None = None,
                 source_crop: Sequence[int] | None = None, flip: bool = True,
                 serial_batches: bool = False, length: int | None = None, batch_size: int = 1,
                 num_workers: int = 4, preview_size: int = 4, pin_memory: bool = True,
                 config_key: str = "translate") -> None:
        super().__init__()
        self.dataset = UnpairedImages(domain_a, domain_b, load_size, crop_size, source_crop, flip,
                                      serial_batches, length, config_key)
        self.batch_size, self.num_workers = batch_size, num_workers
        self.preview_size, self.pin_memory = preview_size, pin_memory
        log.info("unpaired training images: %d in domain A (%s), %d in domain B (%s)",
                 len(self.dataset.files_a), domain_a, len(self.dataset.files_b), domain_b)

    @override
    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.dataset, batch_size=self.batch_size, shuffle=True,
                          drop_last=len(self.dataset) > self.batch_size,
                          num_workers=self.num_workers,
                          pin_memory=self.pin_memory and torch.cuda.is_available(),
                          persistent_workers=self.num_workers > 0)

    def preview(self) -> dict[str, Tensor] | None:
        """Fixed images for the sample grids (``None`` when ``preview_size`` is 0)."""
        return self.dataset.preview(self.preview_size) if self.preview_size > 0 else None
