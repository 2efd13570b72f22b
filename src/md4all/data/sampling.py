"""Samplers and a loader that make training resumable exactly and distributable.

* :class:`EpochSampler` shuffles with a permutation derived from ``(seed, epoch)`` only, takes
  this rank's share (``perm[rank::world]``) and can start mid-epoch.
* :class:`SeededSamples` runs each sample's random augmentation (mixing choice, jitter, noise,
  erasing) under a generator seeded from ``(seed, epoch, index)``, so a sample's randomness does
  not depend on worker processes, ranks, or what happened before a resume.
* :class:`ResumableLoader` is a DataLoader with ``state_dict`` / ``load_state_dict``: Lightning
  stores its state in every checkpoint and restores it, so a run resumed from a mid-epoch
  ``last.ckpt`` continues with the very next batch.
* :class:`ShardSampler` splits val/test sets over ranks without padding duplicates, so metrics
  reduced across ranks equal a single-process evaluation.

Together with the optimiser/scheduler state (Lightning) and :class:`md4all.callbacks.ExactResume`
(the main process's random generators; epoch-end loop progress) a killed run resumes
bit-identically on the CPU from any ``last.ckpt`` (mid-epoch, the last step of an epoch, after a
validation).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, Sampler
from typing_extensions import override

_SEED_STRIDE = 1_000_003  # a prime: distinct (epoch, index) pairs give distinct seeds


def rank_and_world() -> tuple[int, int]:
    """This process's rank and the world size (``(0, 1)`` without torch.distributed)."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def sample_seed(seed: int, epoch: int, index: int) -> int:
    """The seed of one sample's augmentation in one epoch."""
    return (seed * _SEED_STRIDE**2 + epoch * _SEED_STRIDE + index) % 2**63


class EpochSampler(Sampler[tuple[int, int]]):
    """Yields ``(epoch, index)`` keys: this rank's share of a per-epoch permutation.

    Args:
        length: dataset size.
        seed: base seed; epoch ``e``'s order is ``randperm(length)`` seeded by ``(seed, e)``.
        shuffle: permute (training) or keep the dataset order.
        drop_last: trim every rank's share to a multiple of ``batch_size`` and to equal size.
        batch_size: used with ``drop_last``.
    """

    def __init__(self, length: int, seed: int, shuffle: bool = True, drop_last: bool = True,
                 batch_size: int = 1) -> None:
        self.length, self.seed, self.shuffle = length, seed, shuffle
        self.drop_last, self.batch_size = drop_last, batch_size
        self.epoch = 0
        self.skip = 0  # samples of this epoch already consumed (set on resume)

    def set_epoch(self, epoch: int) -> None:
        """Called by Lightning at the start of every epoch."""
        if epoch != self.epoch:
            self.skip = 0
        self.epoch = epoch

    def _share(self) -> list[int]:
        rank, world = rank_and_world()
        if self.shuffle:
            generator = torch.Generator().manual_seed(sample_seed(self.seed, self.epoch, 0))
            order = torch.randperm(self.length, generator=generator).tolist()
        else:
            order = list(range(self.length))
        share = order[rank::world]
        if self.drop_last:
            per_rank = self.length // world
            if self.length > self.batch_size * world:
                per_rank -= per_rank % self.batch_size
            share = share[:per_rank]
        return share

    def __len__(self) -> int:
        return len(self._share())

    def __iter__(self) -> Iterator[tuple[int, int]]:
        share = self._share()
        start, self.skip = self.skip, 0
        return iter([(self.epoch, index) for index in share[start:]])


class ShardSampler(Sampler[int]):
    """Rank ``r`` of ``w`` takes indices ``r, r+w, ...``: every sample exactly once overall."""

    def __init__(self, length: int) -> None:
        self.length = length

    def __len__(self) -> int:
        rank, world = rank_and_world()
        return len(range(rank, self.length, world))

    def __iter__(self) -> Iterator[int]:
        rank, world = rank_and_world()
        return iter(range(rank, self.length, world))


class SeededSamples(Dataset):
    """Wraps a dataset whose transform draws from torch's global generator.

    ``dataset[(epoch, index)]`` returns ``inner[index]`` computed under a forked global generator
    seeded with :func:`sample_seed`; the caller's generator state is left untouched.
    """

    def __init__(self, inner: Dataset, seed: int) -> None:
        self.inner, self.seed = inner, seed

    def __len__(self) -> int:
        return len(self.inner)  # type: ignore[arg-type]

    def __getitem__(self, key: tuple[int, int]) -> Any:
        epoch, index = key
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(sample_seed(self.seed, epoch, index))
            return self.inner[index]


class ResumableLoader(DataLoader):
    """A training DataLoader over :class:`SeededSamples` that Lightning can checkpoint.

    The loader counts the batches it hands out, so its state is its own (no trainer counter):
    ``state_dict`` gives the epoch being drawn and the samples drawn from it. Iterating is lazy:
    the sampler's epoch and start are read when the first batch is requested, not when
    ``iter()`` is called (Lightning creates the iterator of a resumed run before its
    ``set_epoch``; worker processes would otherwise prefetch from a stale epoch).

    Args:
        dataset: the training dataset (its transform may use torch's global generator).
        batch_size: samples per batch.
        seed: base seed of the order and the augmentations.
        **kwargs: further DataLoader arguments (workers, pinning, collate).
    """

    def __init__(self, dataset: Dataset, batch_size: int, seed: int, **kwargs: Any) -> None:
        sampler = EpochSampler(len(dataset), seed, shuffle=True,  # type: ignore[arg-type]
                               drop_last=True, batch_size=batch_size)
        # Its own generator: creating an iterator must not draw from the global one (that
        # would shift the training's random stream on a resume).
        kwargs.setdefault("generator", torch.Generator().manual_seed(seed))
        super().__init__(SeededSamples(dataset, seed), batch_size=batch_size, sampler=sampler,
                         drop_last=False, **kwargs)
        self.epoch_sampler = sampler
        self._drawn = (sampler.epoch, 0)  # (epoch, samples handed out in it)

    @override
    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]
        return self._batches()

    def _batches(self) -> Iterator[Any]:
        epoch, drawn = self.epoch_sampler.epoch, self.epoch_sampler.skip
        self._drawn = (epoch, drawn)
        for batch in super().__iter__():
            drawn += self.batch_size or 1  # EpochSampler(drop_last=True): whole batches only
            self._drawn = (epoch, drawn)
            yield batch

    def state_dict(self) -> dict[str, int]:
        """The epoch being drawn and the samples handed out from it so far."""
        epoch, drawn = self._drawn
        if self.epoch_sampler.epoch != epoch:  # a new epoch is set, nothing drawn from it yet
            epoch, drawn = self.epoch_sampler.epoch, self.epoch_sampler.skip
        return {"epoch": epoch, "samples": drawn}

    def load_state_dict(self, state: dict[str, int]) -> None:
        """Continue epoch ``state["epoch"]`` after its first ``state["samples"]`` samples."""
        self.epoch_sampler.epoch = int(state["epoch"])
        self.epoch_sampler.skip = int(state["samples"])
        self._drawn = (self.epoch_sampler.epoch, self.epoch_sampler.skip)
