"""``run.channels_last=auto`` / ``run.compile=auto``: the fastest training configuration for
the machine, measured.

Which memory layout and whether ``torch.compile`` make a training step fastest depends on the
CPU: on a Xeon with AVX-512/AMX channels_last + compile won, on a 2-core AMD EPYC (AVX2) plain
NCHW beat both (issue 21). :func:`choose_speed` times a few training steps of each candidate
side by side (round-robin, on copies of the module: the run's weights, optimiser and random
state are untouched), keeps the fastest, and caches the choice per CPU model + ISA, torch
version, threads, device, method and batch shape in ``speed.json`` of the user's cache
directory (``$MD4ALL_CACHE``, else ``$XDG_CACHE_HOME/md4all``, else ``~/.cache/md4all``).
An explicit ``true``/``false`` always wins and is never measured.
"""

from __future__ import annotations

import copy
import json
import logging
import os
import random
import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lightning.fabric.utilities.apply_func import move_data_to_device
from torch import nn

from md4all.io import write_bytes_atomic
from md4all.methods.base import SPEED_CHECKPOINT_KEY, channels_last_batch
from md4all.timing import cpu_description

log = logging.getLogger(__name__)

AUTO = "auto"
#: The candidates, ``name -> (channels_last, compile)``, in the order they are listed.
CANDIDATES: dict[str, tuple[bool, bool]] = {
    "NCHW": (False, False),
    "channels_last": (True, False),
    "NCHW+compile": (False, True),
    "channels_last+compile": (True, True),
}


@dataclass(frozen=True)
class SpeedChoice:
    """The configuration a run trains with.

    Attributes:
        channels_last, compile: the switches.
        seconds: median seconds per training step of each measured candidate (empty when
            nothing was measured).
        source: ``"explicit"`` (both switches given), ``"measured"``, ``"cached"``,
            ``"resumed"`` (a resumed run's own) or ``"off"`` (``MD4ALL_SPEED_AUTO=off``).
    """

    channels_last: bool
    compile: bool
    seconds: dict[str, float] = field(default_factory=dict)
    source: str = "explicit"

    @property
    def name(self) -> str:
        return next(n for n, v in CANDIDATES.items() if v == (self.channels_last, self.compile))


def parse_switch(value: Any, key: str) -> bool | str:
    """``true``/``false``/``auto`` of a ``run.*`` switch, or a ValueError naming ``key``."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in (AUTO, "true", "false"):
        return AUTO if value.lower() == AUTO else value.lower() == "true"
    raise ValueError(f"{key} must be true, false or auto, got {value!r}")


def cache_file() -> Path:
    """``speed.json`` in the user's md4all cache directory."""
    root = os.environ.get("MD4ALL_CACHE")
    if root:
        return Path(root).expanduser() / "speed.json"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "md4all" / "speed.json"


def candidates(channels_last: bool | str, compile: bool | str) -> list[str]:
    """The candidates that agree with the explicit switches."""
    return [name for name, (cl, comp) in CANDIDATES.items()
            if channels_last in (AUTO, cl) and compile in (AUTO, comp)]


def machine_key(module: nn.Module, batch: Mapping[str, Any], device: torch.device) -> str:
    """What a cached choice holds for: the CPU and ISA (or GPU), torch version and threads, the
    method and the image batch's shape."""
    shapes = sorted(f"{k}{list(v.shape)}" for k, v in batch.items()
                    if isinstance(v, torch.Tensor) and v.dim() == 4)
    hardware = (torch.cuda.get_device_name(device) if device.type == "cuda"
                else cpu_description())
    return (f"{hardware} | torch {torch.__version__} | {type(module).__name__} | "
            f"{' '.join(shapes)}")


def _read_cache(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        log.warning("speed cache %s is unreadable (%s): measuring again", path, error)
        return {}
    return data if isinstance(data, dict) else {}


def _write_cache(path: Path, key: str, entry: dict[str, Any]) -> None:
    data = _read_cache(path)
    data[key] = entry
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


StepTimer = Callable[[dict[str, tuple[bool, bool]], nn.Module, Mapping[str, Any]],
                     dict[str, float]]


def time_training_steps(configs: dict[str, tuple[bool, bool]], module: nn.Module,
                        batch: Mapping[str, Any], steps: int = 3, warmup: int = 2,
                        device: torch.device | None = None) -> dict[str, float]:
    """Median seconds per training step (forward, backward, optimiser) of each configuration
    ``name -> (channels_last, compile)``, timed round-robin on copies of ``module``.

    The random state (torch, numpy, Python) is restored afterwards; ``module`` is unchanged.
    """
    device = device or torch.device("cpu")
    states = (torch.random.get_rng_state(), np.random.get_state(), random.getstate())
    runs = {}
    try:
        for name, (channels_last, compile) in configs.items():
            copy_ = copy.deepcopy(module).to(device).train()
            if channels_last:
                copy_.to(memory_format=torch.channels_last)
            if compile:
                copy_.compile_for_training()
            configured = copy_.configure_optimizers()
            optimizer = configured["optimizer"] if isinstance(configured, dict) else configured
            data = move_data_to_device(batch, device)
            runs[name] = (copy_, optimizer, channels_last_batch(data) if channels_last else data)

        def step(name: str) -> float:
            net, optimizer, data = runs[name]
            start = time.perf_counter()
            optimizer.zero_grad(set_to_none=True)
            net.training_losses(data)["loss"].backward()
            optimizer.step()
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            return time.perf_counter() - start

        for _ in range(warmup):
            for name in runs:
                step(name)
        times: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(steps):
            for name in runs:
                times[name].append(step(name))
    finally:
        torch.random.set_rng_state(states[0])
        np.random.set_state(states[1])
        random.setstate(states[2])
    return {name: statistics.median(t) for name, t in times.items()}


def recorded_speed(ckpt_path: str | Path | None) -> SpeedChoice | None:
    """The choice a resumed run was trained with (``md4all_speed`` of its checkpoint), or
    None: a resumed run keeps its layout and compile, so that it continues exactly."""
    if not ckpt_path or not Path(ckpt_path).is_file():
        return None
    try:  # memory-mapped where the format allows (the zip format), else read
        checkpoint = torch.load(ckpt_path, map_location="cpu", weights_only=True, mmap=True)
    except RuntimeError:
        checkpoint = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    entry = checkpoint.get(CHECKPOINT_KEY) if isinstance(checkpoint, dict) else None
    if not isinstance(entry, dict):
        return None
    return SpeedChoice(bool(entry["channels_last"]), bool(entry["compile"]), source="resumed")


#: The checkpoint key of the choice (written by the methods' ``on_save_checkpoint``).
CHECKPOINT_KEY = SPEED_CHECKPOINT_KEY
#: ``MD4ALL_SPEED_AUTO=off`` (the test suite, CI): ``auto`` means NCHW without compile and
#: nothing is measured.
ENV_OFF = "MD4ALL_SPEED_AUTO"


def _timing_off() -> bool:
    """``MD4ALL_SPEED_AUTO=off`` (or 0 / false): nothing is timed."""
    return os.environ.get(ENV_OFF, "").lower() in ("off", "0", "false")


def first_training_batch(datamodule: Any) -> Mapping[str, Any]:
    """One batch of the datamodule's training loader (the shapes the run trains on)."""
    return next(iter(datamodule.train_dataloader()))


def choose_speed(channels_last: Any, compile: Any, module: nn.Module,
                 batch: Callable[[], Mapping[str, Any]], device: torch.device | None = None,
                 cache: Path | None = None, timer: StepTimer | None = None,
                 resumed: SpeedChoice | None = None) -> SpeedChoice:
    """The run's ``(channels_last, compile)``: the explicit switches, else a resumed run's own
    (``resumed``), else the fastest candidate that agrees with the explicit ones (cached, else
    measured by ``timer``, :func:`time_training_steps`).

    Args:
        channels_last, compile: ``run.channels_last`` / ``run.compile``: true, false or auto.
        module: the method (a :class:`md4all.methods.base.DepthMethod`), not changed.
        batch: returns one training batch (called only when something is measured or keyed).
        device: where the run trains (default the CPU).
        cache: the cache file (default :func:`cache_file`).
        resumed: :func:`recorded_speed` of the checkpoint a run resumes from.
    """
    cl = parse_switch(channels_last, "run.channels_last")
    comp = parse_switch(compile, "run.compile")
    if cl != AUTO and comp != AUTO:
        return SpeedChoice(bool(cl), bool(comp))
    if resumed is not None:
        choice = SpeedChoice(resumed.channels_last if cl == AUTO else bool(cl),
                             resumed.compile if comp == AUTO else bool(comp), source="resumed")
        log.info("speed=auto: %s (the resumed run's)", choice.name)
        return choice
    if _timing_off():
        return SpeedChoice(False if cl == AUTO else bool(cl), False if comp == AUTO else bool(comp),
                           source="off")
    device = device or torch.device("cpu")
    names = candidates(cl, comp)
    states = (torch.random.get_rng_state(), np.random.get_state(), random.getstate())
    try:  # the loader draws its seeds from the global generators: the run's stay as they were
        data = batch()
    finally:
        torch.random.set_rng_state(states[0])
        np.random.set_state(states[1])
        random.setstate(states[2])
    key = f"{machine_key(module, data, device)} | {'/'.join(names)}"
    path = cache or cache_file()
    entry = _read_cache(path).get(key)
    if isinstance(entry, dict) and entry.get("choice") in names:
        choice = SpeedChoice(*CANDIDATES[entry["choice"]], dict(entry.get("seconds", {})),
                             "cached")
        log.info("speed=auto: %s (cached in %s: %s)", choice.name, path, _seconds(choice))
        return choice
    log.info("speed=auto: timing %s, a few training steps each (once per machine; cached in %s)",
             ", ".join(names), path)
    timer = timer or (lambda configs, net, data: time_training_steps(configs, net, data,
                                                                      device=device))
    seconds = timer({n: CANDIDATES[n] for n in names}, module, data)
    best = min(seconds, key=seconds.__getitem__)
    choice = SpeedChoice(*CANDIDATES[best], seconds, "measured")
    _write_cache(path, key, {"choice": best, "seconds": seconds,
                             "measured": time.strftime("%Y-%m-%d %H:%M:%S")})
    log.info("speed=auto: %s (%s)", choice.name, _seconds(choice))
    return choice


def _seconds(choice: SpeedChoice) -> str:
    return ", ".join(f"{n} {s * 1e3:.0f} ms" for n, s in choice.seconds.items()) + " per step"


def time_inference(model: nn.Module, image: torch.Tensor, repeats: int = 5, warmup: int = 2
                   ) -> dict[str, float]:
    """Median seconds of ``model(image)`` in NCHW and in channels_last, round-robin, on copies
    of ``model`` (inference mode)."""
    layouts = {"NCHW": torch.contiguous_format, "channels_last": torch.channels_last}
    copies = {name: copy.deepcopy(model).to(memory_format=layout).eval()
              for name, layout in layouts.items()}
    inputs = {name: image.contiguous(memory_format=layout) for name, layout in layouts.items()}
    times: dict[str, list[float]] = {name: [] for name in layouts}
    with torch.inference_mode():
        for round_ in range(warmup + repeats):
            for name, net in copies.items():
                start = time.perf_counter()
                net(inputs[name])
                if round_ >= warmup:
                    times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def inference_layout(model: nn.Module, size: tuple[int, int], device: torch.device,
                     cache: Path | None = None,
                     timer: Callable[[nn.Module, torch.Tensor], dict[str, float]] | None = None
                     ) -> torch.memory_format:
    """The memory layout ``md4all.predict`` runs ``model`` (``[B,3,H,W] -> [B,1,H,W]``) in:
    on the CPU the faster of NCHW and channels_last at ``size`` (timed once per CPU, torch,
    model class and size, cached with the training choices); elsewhere NCHW.
    ``MD4ALL_SPEED_AUTO=off``: channels_last on the CPU without timing."""
    if device.type != "cpu":
        return torch.contiguous_format
    if _timing_off():
        return torch.channels_last
    key = (f"inference | {cpu_description()} | torch {torch.__version__} | "
           f"{type(model).__name__} | {size[0]}x{size[1]}")
    path = cache or cache_file()
    entry = _read_cache(path).get(key)
    if isinstance(entry, dict) and entry.get("choice") in ("NCHW", "channels_last"):
        best, source = entry["choice"], "cached"
    else:
        image = torch.rand(1, 3, *size, generator=torch.Generator().manual_seed(0))
        seconds = (timer or time_inference)(model, image)
        best, source = min(seconds, key=seconds.__getitem__), "measured"
        _write_cache(path, key, {"choice": best, "seconds": seconds,
                                 "measured": time.strftime("%Y-%m-%d %H:%M:%S")})
        source = ", ".join(f"{n} {s * 1e3:.1f} ms" for n, s in seconds.items()) + " a frame"
    log.info("inference layout: %s (%s; %s)", best, source, path)
    return torch.channels_last if best == "channels_last" else torch.contiguous_format
