"""The one LightningDataModule every md4all method trains and evaluates with."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Mapping
from typing import Any

import lightning as L
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset
from typing_extensions import override

from md4all.data.augment import HeavyNoise, RandomErasing
from md4all.data.mixing import ConditionMixer
from md4all.data.sampling import ResumableLoader, ShardSampler
from md4all.data.transforms import ColorJitter, SampleTransform

log = logging.getLogger(__name__)

DatasetFactory = Callable[..., Dataset]


def split_reader(reader: DatasetFactory, split_args: Mapping[str, Any] | None = None,
                 **split_kwargs: Any) -> DatasetFactory:
    """Bind one split's arguments (``split``, ``conditions`` ...) to a dataset reader factory.

    Configs define the reader once (root, cache, quirk switches); ``split_args`` are the
    dataset's own arguments of the split (``dataset.splits.<split>``: ``split``, ``version``,
    ``drop_static`` ...) and ``split_kwargs`` the DataModule's (``conditions``, ``frame_ids``,
    ``load_depth``); the DataModule adds ``transform=...``.

    Raises:
        ValueError: a key given by both (names it).
    """
    args = dict(split_args or {})
    both = sorted(set(args) & set(split_kwargs))
    if both:
        raise ValueError(f"split argument(s) {both} set both in dataset.splits and in data.*")
    return functools.partial(reader, **args, **split_kwargs)


class DepthDataModule(L.LightningDataModule):
    """Builds train / val / test datasets from reader factories and serves batches.

    Args:
        train, val, test: factories ``f(transform=...) -> Dataset`` (``None``: split unused).
        height, width: network input size.
        batch_size: training batch size; ``eval_batch_size`` for val/test.
        num_workers: DataLoader worker processes.
        repeat: the training set is concatenated this many times per epoch (authors: 2).
        color_jitter: keyword arguments of :class:`ColorJitter` (``None``: no jitter).
        mixing: keyword arguments of :class:`ConditionMixer` (md4all's x % of translated
            inputs; ``None`` or no conditions: the baseline).
        noise: keyword arguments of :class:`HeavyNoise` (``None``: none).
        erasing: keyword arguments of :class:`RandomErasing` for translated inputs.
        prepare: called once in :meth:`prepare_data` (e.g. generate the synthetic world).
        pin_memory: pin host memory when a GPU is used.
        seed: base seed of the training order and of every sample's augmentation
            (:mod:`md4all.data.sampling`: exact resume, rank-independent randomness).
    """

    def __init__(
        self,
        train: DatasetFactory | None,
        val: DatasetFactory | None,
        test: DatasetFactory | None,
        height: int,
        width: int,
        batch_size: int = 16,
        eval_batch_size: int = 16,
        num_workers: int = 4,
        repeat: int = 1,
        color_jitter: Mapping[str, Any] | None = None,
        mixing: Mapping[str, Any] | None = None,
        noise: Mapping[str, Any] | None = None,
        erasing: Mapping[str, Any] | None = None,
        prepare: Callable[[], Any] | None = None,
        pin_memory: bool = True,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if height % 32 or width % 32:
            raise ValueError(f"dataset height/width must be multiples of 32, got {height}x{width}")
        self.factories = {"train": train, "val": val, "test": test}
        self.height, self.width = height, width
        self.batch_size, self.eval_batch_size = batch_size, eval_batch_size
        self.num_workers, self.repeat = num_workers, repeat
        self.color_jitter = ColorJitter(**color_jitter) if color_jitter else None
        self.mixer = ConditionMixer(**mixing) if mixing else None
        self.noise = HeavyNoise(**noise) if noise else None
        self.erasing = RandomErasing(**erasing) if erasing else None
        self.prepare = prepare
        self.pin_memory = pin_memory
        self.seed = seed
        self.datasets: dict[str, Dataset] = {}

    @override
    def prepare_data(self) -> None:
        if self.prepare is not None:
            self.prepare()

    def dataset(self, split: str) -> Dataset:
        """The dataset of ``split`` (built on first use)."""
        if split not in self.datasets:
            factory = self.factories.get(split)
            if factory is None:
                raise ValueError(f"this dataset config defines no '{split}' split")
            if split == "train":
                transform = SampleTransform(self.height, self.width, self.color_jitter,
                                            self.mixer, self.noise, self.erasing)
            else:
                transform = SampleTransform(self.height, self.width)
            self.datasets[split] = factory(transform=transform)
            log.info("%s split: %d samples", split, len(self.datasets[split]))
        return self.datasets[split]

    @override
    def setup(self, stage: str) -> None:
        splits = {
            "fit": ("train", "val"),
            "validate": ("val",),
            "test": ("test",),
            "predict": ("test",),
        }[stage]
        for split in splits:
            if self.factories.get(split) is not None:
                self.dataset(split)

    def _loader_options(self) -> dict[str, Any]:
        return {
            "num_workers": self.num_workers,
            "pin_memory": self.pin_memory and torch.cuda.is_available(),
            "persistent_workers": self.num_workers > 0,
        }

    def _eval_loader(self, dataset: Dataset) -> DataLoader:
        """Dataset order; with several ranks each sample goes to exactly one rank.

        Its own generator: a DataLoader draws worker seeds whenever it starts an iteration, and
        persistent workers start theirs once per process, so drawing from the global generator
        would make a validation after a resume shift the training's random stream.
        """
        return DataLoader(dataset, batch_size=self.eval_batch_size,
                          sampler=ShardSampler(len(dataset)),  # type: ignore[arg-type]
                          generator=torch.Generator().manual_seed(self.seed),
                          **self._loader_options())

    @override
    def train_dataloader(self) -> DataLoader:
        dataset = self.dataset("train")
        if self.repeat > 1:
            dataset = ConcatDataset([dataset] * self.repeat)
        return ResumableLoader(dataset, self.batch_size, self.seed, **self._loader_options())

    @override
    def val_dataloader(self) -> DataLoader:
        return self._eval_loader(self.dataset("val"))

    @override
    def test_dataloader(self) -> DataLoader:
        return self._eval_loader(self.dataset("test"))
