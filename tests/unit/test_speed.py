"""md4all.speed: run.channels_last / run.compile = auto, measured, cached, kept on resume."""

from __future__ import annotations

import json
import logging
import random
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from md4all.bench import synthetic_batch
from md4all.config import conf_dir
from md4all.methods.build import build_module
from md4all.speed import (
    ENV_OFF,
    SpeedChoice,
    candidates,
    choose_speed,
    parse_switch,
    time_training_steps,
)


@pytest.fixture
def measuring(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_OFF, raising=False)  # the suite sets it: here auto measures


def _batch(height: int = 64, width: int = 128):
    return lambda: synthetic_batch(1, height, width)


def _timer(seconds: dict[str, float], calls: list):
    def timer(configs, module, batch):
        calls.append(sorted(configs))
        return {name: seconds[name] for name in configs}
    return timer


def test_switches_parse_and_name_the_key() -> None:
    assert [parse_switch(v, "k") for v in (True, False, "auto", "True", "false")] == [
        True, False, "auto", True, False]
    with pytest.raises(ValueError, match="run.compile must be true, false or auto"):
        parse_switch("fast", "run.compile")
    assert candidates("auto", False) == ["NCHW", "channels_last"]
    assert candidates(True, "auto") == ["channels_last", "channels_last+compile"]


def test_explicit_switches_are_never_measured(measuring, tmp_path: Path) -> None:
    def never(*args):
        raise AssertionError("measured")
    choice = choose_speed(True, False, torch.nn.Linear(1, 1), never, cache=tmp_path / "s.json",
                          timer=never)
    assert (choice.channels_last, choice.compile, choice.source) == (True, False, "explicit")
    assert not (tmp_path / "s.json").exists()


def test_auto_takes_the_fastest_and_caches_it_per_shape(measuring, tmp_path: Path,
                                                        caplog: pytest.LogCaptureFixture) -> None:
    cache, calls = tmp_path / "speed.json", []
    timer = _timer({"NCHW": 0.9, "channels_last": 0.7}, calls)
    module = torch.nn.Linear(1, 1)
    with caplog.at_level(logging.INFO, logger="md4all.speed"):
        first = choose_speed("auto", False, module, _batch(), cache=cache, timer=timer)
    assert (first.name, first.source) == ("channels_last", "measured")
    assert first.seconds == {"NCHW": 0.9, "channels_last": 0.7}
    assert "channels_last (NCHW 900 ms, channels_last 700 ms per step)" in caplog.text
    again = choose_speed("auto", False, module, _batch(), cache=cache, timer=timer)
    assert (again.name, again.source, len(calls)) == ("channels_last", "cached", 1)
    # another input size is another entry; the first stays
    choose_speed("auto", False, module, _batch(128, 256), cache=cache,
                 timer=_timer({"NCHW": 0.5, "channels_last": 0.6}, calls))
    entries = json.loads(cache.read_text())
    assert len(calls) == 2 and sorted(e["choice"] for e in entries.values()) == [
        "NCHW", "channels_last"]
    assert all("torch " + torch.__version__ in key and "threads" in key for key in entries)


def test_an_unreadable_cache_is_measured_again(measuring, tmp_path: Path,
                                               caplog: pytest.LogCaptureFixture) -> None:
    cache, calls = tmp_path / "speed.json", []
    cache.write_text("{not json")
    with caplog.at_level(logging.WARNING, logger="md4all.speed"):
        choice = choose_speed("auto", "auto", torch.nn.Linear(1, 1), _batch(), cache=cache,
                              timer=_timer({"NCHW": 2.0, "channels_last": 1.5, "NCHW+compile":
                                            1.2, "channels_last+compile": 1.3}, calls))
    assert "unreadable" in caplog.text and choice.name == "NCHW+compile" and len(calls) == 1
    assert json.loads(cache.read_text())  # replaced by a readable cache


def test_off_and_resumed_measure_nothing(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def never(*args):
        raise AssertionError("measured")
    monkeypatch.setenv(ENV_OFF, "off")
    off = choose_speed("auto", "auto", torch.nn.Linear(1, 1), never, timer=never)
    assert (off.channels_last, off.compile, off.source) == (False, False, "off")
    monkeypatch.delenv(ENV_OFF)
    resumed = choose_speed("auto", False, torch.nn.Linear(1, 1), never, timer=never,
                           resumed=SpeedChoice(True, True))
    assert (resumed.channels_last, resumed.compile, resumed.source) == (True, False, "resumed")


def test_timing_real_steps_leaves_the_module_and_the_random_state_alone() -> None:
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["dataset=synthetic", "paths.run_dir=."])
    torch.manual_seed(0)
    module = build_module(cfg.model, cfg.method)
    before = {k: v.clone() for k, v in module.state_dict().items()}
    batch = synthetic_batch(1, 64, 128)
    torch.manual_seed(1), np.random.seed(1), random.seed(1)
    expected = (torch.rand(3), np.random.rand(3), random.random())
    torch.manual_seed(1), np.random.seed(1), random.seed(1)
    seconds = time_training_steps({"NCHW": (False, False), "channels_last": (True, False)},
                                  module, batch, steps=1, warmup=1)
    assert set(seconds) == {"NCHW", "channels_last"} and all(s > 0 for s in seconds.values())
    assert all(torch.equal(before[k], v) for k, v in module.state_dict().items())
    after = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(after[0], expected[0]) and np.array_equal(after[1], expected[1])
    assert after[2] == expected[2]


def test_the_inference_layout_is_the_faster_one_and_cached(measuring, tmp_path: Path) -> None:
    from md4all.speed import inference_layout, time_inference

    cache, calls = tmp_path / "speed.json", []

    def timer(model, image):
        calls.append(tuple(image.shape))
        return {"NCHW": 0.2, "channels_last": 0.1}

    net = torch.nn.Conv2d(3, 1, 3, padding=1)
    cpu = torch.device("cpu")
    assert inference_layout(net, (32, 64), cpu, cache, timer) == torch.channels_last
    assert inference_layout(net, (32, 64), cpu, cache, timer) == torch.channels_last  # cached
    assert calls == [(1, 3, 32, 64)]
    assert inference_layout(net, (64, 64), cpu, cache, lambda m, i: {
        "NCHW": 0.1, "channels_last": 0.2}) == torch.contiguous_format
    seconds = time_inference(net, torch.rand(1, 3, 32, 64), repeats=1, warmup=0)
    assert set(seconds) == {"NCHW", "channels_last"} and all(s > 0 for s in seconds.values())
    assert net.weight.is_contiguous()  # timed on copies
