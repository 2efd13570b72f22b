"""Exact resume after SIGKILL, 2-process DDP (gloo) training and evaluation, NaN handling."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from helpers import KILL_AFTER_MODULE as KILLER
from helpers import TINY_RUN, run_module
from helpers import TINY_TRAIN as FAST
from md4all.config import conf_dir
from md4all.data.sampling import EpochSampler, SeededSamples, sample_seed
from md4all.train import train

# No validation, a last.ckpt after every step, bit-exact kernels.
RESUMABLE = ["+trainer.limit_val_batches=0", "trainer.deterministic=true",
             "trainer.benchmark=false", "callbacks.last_every_n_steps.every_n_train_steps=1",
             "trainer.log_every_n_steps=1"]

#: Subprocess runs of this file may take long (DDP start-up, several trainings).
_run = functools.partial(run_module, timeout=900)


def _state(ckpt: Path) -> dict[str, torch.Tensor]:
    return torch.load(ckpt, map_location="cpu", weights_only=True)["state_dict"]


class TestSampling:
    def test_epoch_sampler_resumes_mid_epoch(self) -> None:
        full = list(EpochSampler(10, seed=3, batch_size=2))
        resumed = EpochSampler(10, seed=3, batch_size=2)
        resumed.skip = 4
        assert list(resumed) == full[4:]
        assert list(resumed) == full  # the skip applies once
        resumed.set_epoch(1)
        assert [i for _, i in resumed] != [i for _, i in full]  # a new permutation

    def test_ranks_share_an_epoch_without_overlap(self, monkeypatch: pytest.MonkeyPatch) -> None:
        import md4all.data.sampling as sampling

        shares = []
        for rank in (0, 1):
            monkeypatch.setattr(sampling, "rank_and_world", lambda r=rank: (r, 2))
            shares.append([i for _, i in EpochSampler(11, seed=0, batch_size=2)])
        assert len(shares[0]) == len(shares[1]) == 4  # 5 per rank, trimmed to whole batches
        assert not set(shares[0]) & set(shares[1])

    def test_sample_randomness_depends_only_on_epoch_and_index(self) -> None:
        class Noise(torch.utils.data.Dataset):
            def __len__(self) -> int:
                return 4

            def __getitem__(self, i: int) -> torch.Tensor:
                return torch.rand(3)

        data = SeededSamples(Noise(), seed=7)
        first = data[(0, 2)]
        torch.rand(100)  # whatever the caller's generator did in between
        before = torch.get_rng_state()
        assert torch.equal(data[(0, 2)], first)
        assert torch.equal(torch.get_rng_state(), before)  # the caller's state is untouched
        assert not torch.equal(data[(1, 2)], first)
        assert sample_seed(7, 0, 2) != sample_seed(7, 1, 2)


def test_killed_run_resumes_bit_identically(tiny_world: Path, tmp_path: Path) -> None:
    data = f"paths.data_dir={tiny_world.parents[1]}"
    steps = 7  # the tiny world has 4 batches per epoch: the resume crosses an epoch boundary
    full = _run("md4all.train", *FAST, *RESUMABLE, data, f"trainer.max_steps={steps}",
                f"hydra.run.dir={tmp_path / 'full'}", cwd=tmp_path)
    assert full.returncode == 0, full.stderr[-3000:]

    (tmp_path / "killer.py").write_text(KILLER)
    killed = _run("md4all.train", *FAST, *RESUMABLE, data, f"trainer.max_steps={steps}",
                  "+callbacks.killer._target_=killer.KillAfter", "+callbacks.killer.steps=3",
                  f"hydra.run.dir={tmp_path / 'killed'}", cwd=tmp_path, extra_path=tmp_path)
    assert killed.returncode == -9, killed.stderr[-3000:]  # really SIGKILLed
    last = tmp_path / "killed" / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=True)["global_step"] == 3

    resumed = _run("md4all.train", *FAST, *RESUMABLE, data, f"trainer.max_steps={steps}",
                   f"ckpt_path={last}", f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    ours = _state(tmp_path / "resumed" / "checkpoints" / "last.ckpt")
    reference = _state(tmp_path / "full" / "checkpoints" / "last.ckpt")
    assert ours.keys() == reference.keys()
    different = [k for k in ours if not torch.equal(ours[k], reference[k])]
    assert not different, f"{len(different)} tensors differ, e.g. {different[:3]}"


def test_ddp_two_processes_train_and_evaluate_like_one(tiny_world: Path, tmp_path: Path) -> None:
    data = f"paths.data_dir={tiny_world.parents[1]}"
    ddp = ["trainer=ddp", "trainer.devices=2", "trainer.accelerator=cpu"]
    trained = _run("md4all.train", *FAST, *ddp, data, "trainer.max_steps=2",
                   "trainer.val_check_interval=2", f"hydra.run.dir={tmp_path / 'train'}",
                   cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr[-4000:]
    ckpt = tmp_path / "train" / "checkpoints" / "last.ckpt"
    assert torch.load(ckpt, weights_only=True)["global_step"] == 2
    metrics = {}
    for name, extra in (("one", []), ("two", ddp)):
        out = _run("md4all.evaluate", *TINY_RUN, *extra, data, f"checkpoint={ckpt}", "split=val",
                   f"hydra.run.dir={tmp_path / name}", cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-4000:]
        metrics[name] = json.loads((tmp_path / name / "metrics.json").read_text())
    assert metrics["one"].keys() == metrics["two"].keys()
    for key, value in metrics["one"].items():
        assert metrics["two"][key] == pytest.approx(value, rel=1e-9, abs=1e-12), key


def _cfg(tiny_world: Path, run_dir: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose("train", overrides=[
            *FAST, f"paths.data_dir={tiny_world.parents[1]}", f"paths.root_dir={run_dir.parent}",
            f"paths.run_dir={run_dir}", "+trainer.limit_val_batches=0", *overrides,
        ])


class TestNonFiniteLoss:
    @staticmethod
    def poison(monkeypatch: pytest.MonkeyPatch, at_call: int) -> None:
        from md4all.methods.self_supervised import SelfSupervised

        original = SelfSupervised.training_losses
        calls = {"n": 0}

        def losses(self, batch):  # type: ignore[no-untyped-def]
            out = original(self, batch)
            calls["n"] += 1
            if calls["n"] == at_call:
                out["loss"] = out["loss"] * float("nan")
            return out

        monkeypatch.setattr(SelfSupervised, "training_losses", losses)

    def test_stops_naming_step_and_samples(self, tiny_world: Path, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
        self.poison(monkeypatch, at_call=2)
        with pytest.raises(FloatingPointError, match=r"step 1, batch 1, samples \['"):
            train(_cfg(tiny_world, tmp_path / "run", "trainer.max_steps=3"))

    def test_skips_and_counts(self, tiny_world: Path, tmp_path: Path,
                              monkeypatch: pytest.MonkeyPatch) -> None:
        self.poison(monkeypatch, at_call=2)
        trainer = train(_cfg(tiny_world, tmp_path / "run", "trainer.max_steps=3",
                             "run.skip_nonfinite=true"))
        assert trainer.global_step == 3  # the skipped batch made no optimiser step
        assert trainer.lightning_module.skipped_nonfinite == 1
        state = trainer.lightning_module.state_dict()
        assert all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point())


POISON = '''
import lightning as L

class PoisonRankOne(L.Callback):
    """Makes rank 1's training loss NaN at step `step`; rank 0's stays finite."""
    def __init__(self, step: int) -> None:
        self.step = step
    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_rank != 1 or trainer.global_step != self.step:
            return
        original = pl_module.training_losses
        def once(batch):
            out = original(batch)
            out["loss"] = out["loss"] * float("nan")
            pl_module.training_losses = original
            return out
        pl_module.training_losses = once
'''


def test_ddp_ranks_skip_a_nonfinite_batch_together(tiny_world: Path, tmp_path: Path) -> None:
    (tmp_path / "poison.py").write_text(POISON)
    out = _run("md4all.train", *FAST, "trainer=ddp", "trainer.devices=2",
               "trainer.accelerator=cpu", f"paths.data_dir={tiny_world.parents[1]}",
               "trainer.max_steps=3", "+trainer.limit_val_batches=0",
               "run.skip_nonfinite=true", "+callbacks.poison._target_=poison.PoisonRankOne",
               "+callbacks.poison.step=1", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path,
               extra_path=tmp_path)
    assert out.returncode == 0, out.stderr[-4000:]
    # both ranks skipped the step (rank 0's own loss was finite), then trained on
    logged = out.stdout + out.stderr
    assert logged.count("skipping a batch with a non-finite loss at step 1") == 2, logged[-4000:]
    checkpoint = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)
    # the skipped step counts as a step under DDP, but no parameter and no Adam moment moved
    assert checkpoint["global_step"] == 3
    adam_steps = {float(state["step"]) for state in
                  checkpoint["optimizer_states"][0]["state"].values()}
    assert adam_steps == {2.0}
    assert all(torch.isfinite(v).all() for v in checkpoint["state_dict"].values()
               if v.is_floating_point())


def test_channels_last_gives_the_same_loss_and_gradients() -> None:
    """run.channels_last only changes the memory layout of networks and batches."""
    from md4all.bench import synthetic_batch
    from md4all.methods.base import channels_last_batch
    from md4all.methods.build import build_module

    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["dataset=synthetic", "paths.run_dir=."])
    torch.manual_seed(0)
    module = build_module(cfg.model, cfg.method)
    module.flip_probability = 0.0
    batch = synthetic_batch(2, 64, 128)
    results = []
    for layout in ("NCHW", "channels_last"):
        if layout == "channels_last":
            module = module.to(memory_format=torch.channels_last)
            batch = channels_last_batch(batch)
            assert batch["image_input"].is_contiguous(memory_format=torch.channels_last)
        module.zero_grad()
        loss = module.training_losses(batch)["loss"]
        loss.backward()
        results.append((loss.item(), {n: p.grad.clone() for n, p in module.named_parameters()
                                      if p.grad is not None}))
    assert results[1][0] == pytest.approx(results[0][0], rel=1e-5)
    for name, grad in results[0][1].items():
        # fp32 sums in another order (and batch norm amplifying them) move a gradient by a few
        # per mille of its norm; a layout bug would move it by O(1).
        error = (results[1][1][name] - grad).norm() / (grad.norm() + 1e-12)
        assert error.item() < 3e-2, name


def test_channels_last_training_runs(tiny_world: Path, tmp_path: Path) -> None:
    trainer = train(_cfg(tiny_world, tmp_path / "cl", "trainer.max_steps=2",
                         "run.channels_last=true"))
    conv = trainer.lightning_module.depth_net.encoder.encoder.conv1.weight
    assert trainer.global_step == 2 and conv.is_contiguous(memory_format=torch.channels_last)


def test_auto_layout_is_measured_recorded_and_kept_on_resume(
        tiny_world: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """run.channels_last=auto (the default): timed once (cached), saved in the checkpoints,
    and a resumed run keeps it whatever the cache says now."""
    from md4all.speed import CHECKPOINT_KEY, ENV_OFF

    monkeypatch.delenv(ENV_OFF)
    monkeypatch.setenv("MD4ALL_CACHE", str(tmp_path / "cache"))
    every_step = "callbacks.last_every_n_steps.every_n_train_steps=1"
    first = train(_cfg(tiny_world, tmp_path / "auto", "trainer.max_steps=2", every_step))
    chosen = first.lightning_module.speed
    assert chosen.source == "measured" and set(chosen.seconds) == {"NCHW", "channels_last"}
    cache = json.loads((tmp_path / "cache" / "speed.json").read_text())
    assert [entry["choice"] for entry in cache.values()] == [chosen.name]
    ckpt = tmp_path / "auto" / "checkpoints" / "last.ckpt"
    recorded = torch.load(ckpt, map_location="cpu", weights_only=True)[CHECKPOINT_KEY]
    assert recorded == {"channels_last": chosen.channels_last, "compile": False}
    # the cache now names the other layout: a resumed run still keeps its own
    other = "NCHW" if chosen.channels_last else "channels_last"
    (tmp_path / "cache" / "speed.json").write_text(json.dumps(
        {key: {"choice": other, "seconds": {}} for key in cache}))
    resumed = train(_cfg(tiny_world, tmp_path / "auto-resumed", "trainer.max_steps=3",
                         every_step, f"ckpt_path={ckpt}"))
    assert resumed.lightning_module.speed.source == "resumed"
    assert resumed.lightning_module.channels_last == chosen.channels_last


def test_bf16_mixed_precision_trains(tiny_world: Path, tmp_path: Path) -> None:
    trainer = train(_cfg(tiny_world, tmp_path / "bf16", "trainer.max_steps=2",
                         "trainer.precision=bf16-mixed"))
    assert trainer.global_step == 2
    state = trainer.lightning_module.state_dict()
    assert all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point())


@pytest.mark.slow
def test_compiled_networks_train_with_unchanged_keys(tiny_world: Path, tmp_path: Path) -> None:
    trainer = train(_cfg(tiny_world, tmp_path / "compiled", "trainer.max_steps=1",
                         "run.compile=true"))
    assert trainer.global_step == 1
    assert not any("_orig_mod" in key for key in trainer.lightning_module.state_dict())
    assert trainer.lightning_module.loss.compiled  # the photometric loss on compiled kernels
