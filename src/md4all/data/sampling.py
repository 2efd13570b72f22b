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

Together with the optimiser/scheduler state (Lightning) and :class:`ExactResume` (the main
process's random generators; epoch-end loop progress) a killed run resumes bit-identically on
the CPU from any ``last.ckpt`` (mid-epoch, the last step of an epoch, after a validation).
"""

from __future__ import annotations

import random
from collections.abc import Iterator
from typing import Any

import lightning as L
import numpy as np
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


def _rng_states() -> dict[str, Any]:
    states: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def resume_as_last_step(checkpoint: dict[str, Any]) -> bool:
    """Turn the loop progress of a checkpoint written after an epoch's training loop ended into
    that of one written at the end of its last training step (in place, before Lightning
    restores the loops; returns whether it changed anything).

    Lightning (2.6) resumes a checkpoint of the last step exactly: the epoch goes on (it was cut
    by ``max_steps``) or the next one starts, and no epoch-end hook or validation runs again
    (both ran before such a save). It does not resume exactly what it writes later:

    * in ``on_train_epoch_end`` (epoch counters ``processed == completed + 1``) it runs the end
      of that epoch again and counts it processed twice: the sampler epoch (``max_steps`` runs)
      or ``current_epoch`` (``max_epochs`` runs) is one ahead from then on;
    * in ``on_train_end`` (``ModelCheckpoint(save_last=True)`` when it has saved nothing else,
      or ``trainer.save_checkpoint`` after ``fit``; all epoch counters equal) it starts a new
      epoch after an epoch that ``max_steps`` cut short.

    The states differ in the epoch not yet processed (nor completed, nor in ``"epoch"``), the
    last batch not yet completed and the logger step of that batch not yet counted.

    Args:
        checkpoint: a Lightning checkpoint (its ``"loops"`` and ``"epoch"`` are updated).
    """
    fit = checkpoint.get("loops", {}).get("fit_loop", {})
    epochs, batches = fit.get("epoch_progress"), fit.get("epoch_loop.batch_progress")
    if epochs is None or batches is None or batches["current"]["completed"] == 0:
        return False  # no batch of this epoch completed: nothing to record
    current = epochs["current"]
    if current["processed"] == current["completed"] + 1:
        undone = ("processed",)
    elif current["started"] == current["processed"] == current["completed"]:
        undone = ("processed", "completed")
    else:
        return False
    for part in ("current", "total"):
        for counter in undone:
            epochs[part][counter] -= 1
        batches[part]["completed"] -= 1
    fit["epoch_loop.state_dict"]["_batches_that_stepped"] -= 1
    checkpoint["epoch"] = current["completed"]  # trainer.current_epoch
    return True


class ExactResume(L.Callback):
    """What Lightning's own checkpoint state lacks for a bit-identical resume.

    * The main process's random generator states, stored and restored (the per-sample
      augmentations do not need them: :class:`SeededSamples` seeds those). They are plain
      tensors, tuples and ints: the checkpoint still loads with ``weights_only=True``.
    * A checkpoint written after an epoch's training loop ended (in ``on_train_epoch_end``, e.g.
      the best checkpoint and ``last.ckpt`` after the validation at an epoch's end, or in
      ``on_train_end``) is resumed as one written at the end of the last training step
      (:func:`resume_as_last_step`; checkpoints written before this fix included).
    * A run resumed from the last training step of an epoch starts the next epoch as a new one.
      Lightning (2.6, ``FitLoop.reset``) counts the finished epoch as done but keeps calling the
      restart "mid-epoch", so the next epoch would begin without its ``on_train_epoch_start``
      hooks and without being counted as ready and started.
    """

    @override
    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        fit = trainer.fit_loop
        if (fit.restarted_mid_epoch and fit.epoch_loop.restarted_on_train_batch_end
                and fit.epoch_loop.batch_progress.is_last_batch):
            fit.reset_restart_stage()

    @override
    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule,
                           checkpoint: dict[str, Any]) -> None:
        states = _rng_states()
        numpy_state = states["numpy"]
        states["numpy"] = (numpy_state[0], torch.from_numpy(numpy_state[1].astype(np.int64)),
                           *numpy_state[2:])
        states["python"] = (states["python"][0], list(states["python"][1]), states["python"][2])
        checkpoint["md4all_rng_states"] = states

    @override
    def on_load_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule,
                           checkpoint: dict[str, Any]) -> None:
        resume_as_last_step(checkpoint)  # callbacks are restored before the loops
        states = checkpoint.get("md4all_rng_states")
        if states is None:
            return
        torch.set_rng_state(states["torch"])
        kind, keys, *rest = states["numpy"]
        np.random.set_state((kind, keys.numpy().astype(np.uint32), *rest))
        version, internal, gauss = states["python"]
        random.setstate((version, tuple(internal), gauss))
        if "cuda" in states and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(states["cuda"])
