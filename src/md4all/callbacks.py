"""Lightning callbacks of md4all's own that any method's run uses.

:class:`ExactResume` adds what Lightning's checkpoint state lacks for a bit-identical resume (the
main process's random generators; loop progress of checkpoints written at an epoch's end). With
the samplers of :mod:`md4all.data.sampling` and the optimiser/scheduler state it makes a killed
run resume bit-identically on the CPU from any ``last.ckpt``. Wired in through
``conf/callbacks/default.yaml``.
"""

from __future__ import annotations

import random
from typing import Any

import lightning as L
import numpy as np
import torch
from typing_extensions import override


def _rng_states() -> dict[str, Any]:
    """The main process's torch, NumPy and Python (and CUDA) random generator states."""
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
      augmentations do not need them: :class:`md4all.data.sampling.SeededSamples` seeds
      those). They are plain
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
