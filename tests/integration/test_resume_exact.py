"""Exact resume from every kind of last.ckpt a training run writes.

The tiny synthetic world with batch 1 has 5 steps per epoch; a last.ckpt is written after every
step. A run is SIGKILLed right after the checkpoint of the kind under test, resumed from it,
and must end where an uninterrupted run ends: equal parameters, optimiser state (Adam moments
and step counts), scheduler state, epoch, global step and loop progress. See :data:`KINDS`.
"""

from __future__ import annotations

import copy
import functools
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch
from hydra import compose, initialize_config_dir

from helpers import KILL_AFTER_MODULE as KILLER
from helpers import TINY_TRAIN as FAST
from helpers import run_module
from md4all.callbacks import resume_as_last_step
from md4all.config import conf_dir
from md4all.data.sampling import EpochSampler, ResumableLoader
from md4all.train import train

STEPS = 12
# Bit-exact kernels, batch 1 (the tiny world's 5 training samples: 5 steps per epoch), a
# last.ckpt after every step, no sample images.
_run = functools.partial(run_module, timeout=900)
EXACT = [*(o for o in FAST if "batch_size" not in o), "data.batch_size=1",
         "trainer.deterministic=true", "trainer.benchmark=false", "trainer.log_every_n_steps=1",
         "callbacks.last_every_n_steps.every_n_train_steps=1"]
NO_VAL = ["+trainer.limit_val_batches=0"]
VAL_EVERY_EPOCH = ["trainer.val_check_interval=null", "trainer.check_val_every_n_epoch=1"]
VAL_EVERY_3_STEPS = ["trainer.val_check_interval=3", "trainer.check_val_every_n_epoch=null"]
VALIDATION = {"none": NO_VAL, "every_epoch": VAL_EVERY_EPOCH, "every_3_steps": VAL_EVERY_3_STEPS}


@dataclass(frozen=True)
class Kind:
    """One kind of last.ckpt: where it is written and how the run that writes it is set up."""

    validation: str  # a VALIDATION key (the uninterrupted reference run has the same)
    step: int  # the global step of the checkpoint; the run is killed when the next step starts
    last_batch: bool  # written after an epoch's last batch
    validated: bool  # written after a validation (the best-checkpoint callback's last.ckpt)
    hook: str = "epoch"  # written inside the epoch loop, in on_train_epoch_end or on_train_end
    extra: tuple[str, ...] = ()  # overrides that must not change the training
    finished: bool = False  # not killed: the run ends at max_steps=step, the resume goes on


KINDS = {
    "mid_epoch": Kind("none", 7, last_batch=False, validated=False),
    "last_step": Kind("none", 5, last_batch=True, validated=False),
    "post_validation": Kind("every_epoch", 5, last_batch=True, validated=True,
                            hook="epoch_end"),
    # the synthetic preset's schedule: validation every N steps, here inside epoch 0
    "post_validation_mid_epoch": Kind("every_3_steps", 3, last_batch=False, validated=True),
    # persistent workers start the val loader's iteration once per process
    "post_validation_workers": Kind("every_epoch", 5, last_batch=True, validated=True,
                                    hook="epoch_end", extra=("data.num_workers=1",)),
    # the best checkpoint and last.ckpt written in on_validation_end (by default
    # ModelCheckpoint writes them in on_train_epoch_end when validation runs every epoch)
    "validation_end": Kind("every_epoch", 5, last_batch=True, validated=True,
                           extra=("+callbacks.checkpoint.save_on_train_epoch_end=false",)),
    # the last.ckpt of a finished run (written in on_train_end), trained on to more steps
    "finished_run": Kind("none", 7, last_batch=False, validated=False, hook="train_end",
                         finished=True),
}


def _load(ckpt: Path) -> dict[str, Any]:
    return torch.load(ckpt, map_location="cpu", weights_only=True)


def assert_same_training_state(ours: dict[str, Any], reference: dict[str, Any]) -> None:
    """Parameters, optimiser and scheduler states, counters and loop progress all equal.

    The loop progress is compared as a resume reads it (:func:`resume_as_last_step`): the runs
    write their final last.ckpt in different hooks (the uninterrupted run's best-checkpoint
    callback has saved something, the resumed run's has not and saves in ``on_train_end``).
    """
    ours, reference = (_as_resumed(checkpoint) for checkpoint in (ours, reference))
    assert (ours["epoch"], ours["global_step"]) == (reference["epoch"], reference["global_step"])
    assert ours["state_dict"].keys() == reference["state_dict"].keys()
    different = [k for k, v in ours["state_dict"].items()
                 if not torch.equal(v, reference["state_dict"][k])]
    assert not different, f"{len(different)} tensors differ, e.g. {different[:3]}"
    for mine, theirs in zip(ours["optimizer_states"], reference["optimizer_states"], strict=True):
        assert mine["param_groups"] == theirs["param_groups"]
        assert mine["state"].keys() == theirs["state"].keys()
        for index, moments in mine["state"].items():
            for name, value in moments.items():
                assert torch.equal(value, theirs["state"][index][name]), (index, name)
    assert ours["lr_schedulers"] == reference["lr_schedulers"]
    assert ours["loops"] == reference["loops"]


def _as_resumed(checkpoint: dict[str, Any]) -> dict[str, Any]:
    progress = copy.deepcopy({key: checkpoint[key] for key in ("epoch", "loops")})
    resume_as_last_step(progress)
    return {**checkpoint, **progress}


def _val_batches_this_epoch(checkpoint: dict[str, Any]) -> int:
    return checkpoint["loops"]["fit_loop"]["epoch_loop.val_loop.batch_progress"]["total"][
        "completed"]


def _check_kind(kind: Kind, checkpoint: dict[str, Any]) -> None:
    """The killed run's last.ckpt is of the kind under test."""
    progress = checkpoint["loops"]["fit_loop"]["epoch_loop.batch_progress"]
    epochs = checkpoint["loops"]["fit_loop"]["epoch_progress"]["current"]
    assert checkpoint["global_step"] == kind.step
    hook = {(1, 0): "epoch", (0, 1): "epoch_end", (0, 0): "train_end"}[
        (epochs["started"] - epochs["processed"], epochs["processed"] - epochs["completed"])]
    assert hook == kind.hook
    assert progress["is_last_batch"] == kind.last_batch
    assert (_val_batches_this_epoch(checkpoint) > 0) == kind.validated


class TestResumableLoader:
    def loader(self, samples: int = 5) -> ResumableLoader:
        return ResumableLoader(torch.utils.data.TensorDataset(torch.arange(samples)),
                               batch_size=1, seed=3)

    @staticmethod
    def order(batches: Any) -> list[int]:
        return [int(batch[0]) for batch in batches]

    def test_state_counts_the_batches_handed_out(self) -> None:
        loader = self.loader()
        batches = iter(loader)
        assert loader.state_dict() == {"epoch": 0, "samples": 0}
        next(batches), next(batches)
        assert loader.state_dict() == {"epoch": 0, "samples": 2}
        list(batches)
        assert loader.state_dict() == {"epoch": 0, "samples": 5}  # the epoch is exhausted
        loader.epoch_sampler.set_epoch(1)
        assert loader.state_dict() == {"epoch": 1, "samples": 0}  # nothing drawn from it yet

    def test_resumes_mid_epoch_and_after_the_last_batch(self) -> None:
        reference = self.loader()
        epochs = []
        for epoch in (0, 1):
            reference.epoch_sampler.set_epoch(epoch)
            epochs.append(self.order(reference))
        for drawn in (2, 5):
            resumed = self.loader()
            resumed.load_state_dict({"epoch": 0, "samples": drawn})
            assert self.order(resumed) == epochs[0][drawn:]
        # Lightning resuming after the last batch: set_epoch(1) starts the next epoch afresh
        resumed = self.loader()
        resumed.load_state_dict({"epoch": 0, "samples": 5})
        resumed.epoch_sampler.set_epoch(1)
        assert self.order(resumed) == epochs[1] != epochs[0]

    def test_an_iterator_reads_the_sampler_at_its_first_batch(self) -> None:
        """Lightning makes a resumed run's iterator before it calls set_epoch."""
        loader = self.loader()
        loader.load_state_dict({"epoch": 0, "samples": 5})
        batches = iter(loader)
        loader.epoch_sampler.set_epoch(1)
        expected = EpochSampler(5, seed=3)
        expected.set_epoch(1)
        assert self.order(batches) == [index for _, index in expected]


def _progress(ready: int, started: int, processed: int, completed: int) -> dict[str, int]:
    return {"ready": ready, "started": started, "processed": processed, "completed": completed}


def _checkpoint(epoch: dict[str, int], batch: dict[str, int], last_batch: bool,
                stepped: int) -> dict[str, Any]:
    """The progress entries of a Lightning checkpoint (one epoch so far)."""
    return {"epoch": epoch["completed"], "loops": {"fit_loop": {
        "epoch_progress": {"current": dict(epoch), "total": dict(epoch)},
        "epoch_loop.batch_progress": {"current": dict(batch), "total": dict(batch),
                                      "is_last_batch": last_batch},
        "epoch_loop.state_dict": {"_batches_that_stepped": stepped}}}}


@pytest.mark.parametrize(("epoch", "batch", "last_batch"), [
    # on_train_epoch_end of epoch 0 after its 5 batches: processed counted, completed not yet
    (_progress(1, 1, 1, 0), _progress(5, 5, 5, 5), True),
    # on_train_end after max_steps=2 stopped epoch 0: Lightning counts the epoch as done
    (_progress(1, 1, 1, 1), _progress(2, 2, 2, 2), False),
])
def test_checkpoints_after_the_epoch_loop_record_the_last_step(
        epoch: dict[str, int], batch: dict[str, int], last_batch: bool) -> None:
    checkpoint = _checkpoint(epoch, batch, last_batch, stepped=batch["completed"])
    assert resume_as_last_step(checkpoint)
    done = batch["completed"]
    # == on_train_batch_end of that last step: epoch 0 not processed, the batch not completed,
    # its logger step not counted
    assert checkpoint == _checkpoint(_progress(1, 1, 0, 0),
                                     _progress(done, done, done, done - 1), last_batch,
                                     stepped=done - 1)


@pytest.mark.parametrize("epoch", [
    _progress(1, 1, 0, 0),  # mid-epoch: on_train_batch_end or after a validation
    _progress(2, 2, 1, 1),
])
def test_checkpoints_inside_an_epoch_are_left_alone(epoch: dict[str, int]) -> None:
    checkpoint = _checkpoint(epoch, _progress(3, 3, 3, 2), False, stepped=2)
    assert not resume_as_last_step(checkpoint)
    assert checkpoint == _checkpoint(epoch, _progress(3, 3, 3, 2), False, stepped=2)


class _Killed(Exception):
    pass


def _cfg(tiny_world: Path, run_dir: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose("train", overrides=[
            *EXACT, f"paths.data_dir={tiny_world.parents[1]}", f"paths.root_dir={run_dir.parent}",
            f"paths.run_dir={run_dir}", *overrides])


def test_post_validation_checkpoint_resumes_exactly_in_process(
        tiny_world: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Fast twin of the SIGKILL tests (an exception stops the first run): the post-validation
    last.ckpt at the end of epoch 0.

    The runs go on past the next validation and epoch start: until then the validation batch
    counters of a run resumed at an epoch's end differ (Lightning fast-forwards them at its
    first batch); nothing else does.
    """
    steps, kill = STEPS, 5
    full = train(_cfg(tiny_world, tmp_path / "full", *VAL_EVERY_EPOCH, f"trainer.max_steps={steps}"))
    assert full.global_step == steps

    def stop(self: L.LightningModule, batch: Any, batch_idx: int) -> None:
        if self.trainer.global_step == kill:
            raise _Killed

    with monkeypatch.context() as patch:
        patch.setattr(type(full.lightning_module), "on_train_batch_start", stop, raising=False)
        with pytest.raises(_Killed):
            train(_cfg(tiny_world, tmp_path / "killed", *VAL_EVERY_EPOCH,
                       f"trainer.max_steps={steps}"))
    last = tmp_path / "killed" / "checkpoints" / "last.ckpt"
    _check_kind(KINDS["post_validation"], _load(last))
    train(_cfg(tiny_world, tmp_path / "resumed", *VAL_EVERY_EPOCH, f"trainer.max_steps={steps}",
               f"ckpt_path={last}"))
    assert_same_training_state(_load(tmp_path / "resumed" / "checkpoints" / "last.ckpt"),
                               _load(tmp_path / "full" / "checkpoints" / "last.ckpt"))


@pytest.fixture(scope="module")
def uninterrupted(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory,
                  ) -> dict[str, dict[str, Any]]:
    """The last.ckpt of an uninterrupted run per validation schedule (run when first asked)."""
    root = tmp_path_factory.mktemp("uninterrupted")
    data = f"paths.data_dir={tiny_world.parents[1]}"

    class Runs(dict):
        def __missing__(self, validation: str) -> dict[str, Any]:
            out = _run("md4all.train", *EXACT, *VALIDATION[validation], data,
                       f"trainer.max_steps={STEPS}", f"hydra.run.dir={root / validation}",
                       cwd=root)
            assert out.returncode == 0, out.stderr[-3000:]
            self[validation] = _load(root / validation / "checkpoints" / "last.ckpt")
            return self[validation]

    return Runs()


@pytest.mark.slow
@pytest.mark.parametrize("name", list(KINDS))
def test_sigkilled_run_resumes_bit_identically(name: str, tiny_world: Path, tmp_path: Path,
                                               uninterrupted: dict[str, dict[str, Any]]) -> None:
    kind = KINDS[name]
    setup = [*EXACT, *VALIDATION[kind.validation], *kind.extra,
             f"paths.data_dir={tiny_world.parents[1]}"]
    if kind.finished:
        first = _run("md4all.train", *setup, f"trainer.max_steps={kind.step}",
                     f"hydra.run.dir={tmp_path / 'first'}", cwd=tmp_path)
        assert first.returncode == 0, first.stderr[-3000:]
    else:
        (tmp_path / "killer.py").write_text(KILLER)
        first = _run("md4all.train", *setup, f"trainer.max_steps={STEPS}",
                     "+callbacks.killer._target_=killer.KillAfter",
                     f"+callbacks.killer.steps={kind.step}", f"hydra.run.dir={tmp_path / 'first'}",
                     cwd=tmp_path, extra_path=tmp_path)
        assert first.returncode == -9, first.stderr[-3000:]  # really SIGKILLed
    last = tmp_path / f"{name}.ckpt"  # the resumed run writes its own folder; keep the file
    shutil.copy(tmp_path / "first" / "checkpoints" / "last.ckpt", last)
    _check_kind(kind, _load(last))

    resumed = _run("md4all.train", *setup, f"trainer.max_steps={STEPS}", f"ckpt_path={last}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert_same_training_state(_load(tmp_path / "resumed" / "checkpoints" / "last.ckpt"),
                               uninterrupted[kind.validation])
