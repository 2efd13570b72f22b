"""Benchmark: ``python -m md4all.bench [--height 320 --width 576 --batch 1]``.

Prints, for the baseline (ResNet-18 depth + pose, Monodepth2 losses + velocity) in fp32:
seconds per training step (forward + backward + optimiser), depth-net inference latency, the
FLOPs of each (convolutions and matmuls, counted by ``torch.utils.flop_counter``) and the
achieved fraction of a dense-kernel GFLOP/s peak measured in the same run (the best of
several fp32 GEMMs and oneDNN channels_last 3x3 convolutions, :class:`md4all.timing.
PeakSampler`; a fraction above 100 % prints as a probe failure), and samples/s; the table
header names the CPU model and its vector ISA (AVX2, AVX-512, AMX).
``--device cuda --batch 16 --precision bf16-mixed`` (``make bench-gpu``) measures the training
step and inference on a GPU instead: step time, samples/s, GPU utilisation and peak memory.
``--data-pipeline`` adds the samples/s of a dataset config's training DataLoader (reading,
resizing, mixing, augmenting, collating with its workers), to compare with the step's: the
model is never starved while the pipeline delivers more. On the CPU it also times the exported
depth net next to eager PyTorch (:func:`export_latency`: ONNX Runtime, TorchScript, AOTInductor).
``--kernels`` instead compares the loss's fast and reference kernels (:func:`kernels_table`).

Timings on shared machines are noisy, and the machine's peak itself moves from minute to
minute (on the 2-core development VM between ~180 and ~430 GFLOP/s). Every fraction is therefore
measured side by side: each timed call is bracketed by peak samples, its fraction is its
GFLOP/s over the mean of the two peaks around it, and the table reports medians over the calls.
"""

from __future__ import annotations

import argparse
import functools
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from torch import nn

from md4all.cli import UserError, entry_point
from md4all.config import conf_dir
from md4all.data import keys
from md4all.deploy.export import FORMATS, deployed_model, exported_runner
from md4all.deploy.model import DeployedDepthNet, check_input_size, example_images
from md4all.deploy.runtime import default_threads, parity_error
from md4all.geometry.warping import warp_image
from md4all.losses.photometric import key_statistics, photometric_error
from md4all.losses.self_supervised import SelfSupervisedLoss
from md4all.methods.base import channels_last_batch
from md4all.methods.build import build_module
from md4all.ops import KERNELS
from md4all.timing import (
    PeakSampler,
    count_flops,
    cpu_description,
    format_fraction,
    fraction_of_peak,
    median_seconds,
    side_by_side,
)


def train_config(overrides: list[str], dataset: str | None = "nuscenes") -> DictConfig:
    """``conf/train.yaml`` composed outside a Hydra run (paths relative to the working dir);
    ``dataset`` first, so that ``overrides`` may replace it."""
    first = [f"dataset={dataset}", "weights=none"] if dataset else []  # speed: random weights
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose("train", overrides=[*first, f"paths.root_dir={Path.cwd()}",
                                           "paths.run_dir=.", *overrides])


def data_pipeline_samples_per_second(overrides: list[str], batches: int = 20) -> tuple[float, str]:
    """Samples/s of the training DataLoader of ``dataset=...`` (after one warm-up batch).

    Returns the rate and a description (dataset, batch size, workers).
    """
    from hydra.utils import instantiate

    cfg = train_config(overrides, dataset=None)
    datamodule = instantiate(cfg.data)
    datamodule.prepare_data()
    loader = datamodule.train_dataloader()
    iterator = iter(loader)
    next(iterator)
    count, start = 0, time.perf_counter()
    for _ in range(batches):
        try:
            batch = next(iterator)
        except StopIteration:
            iterator = iter(loader)
            batch = next(iterator)
        count += batch[keys.IMAGE_INPUT].shape[0]
    rate = count / (time.perf_counter() - start)
    what = (f"{cfg.dataset.name}, {datamodule.height}x{datamodule.width}, batch "
            f"{datamodule.batch_size}, {datamodule.num_workers} workers")
    return rate, what


def synthetic_batch(batch: int, height: int, width: int) -> dict:
    """A random batch in the batch contract (3 frames, K, pose GT)."""
    K = torch.eye(4)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = 0.8 * width, 1.6 * height, width / 2, height / 2
    frames = {fid: torch.rand(batch, 3, height, width) for fid in (0, -1, 1)}
    pose = torch.eye(4).repeat(batch, 1, 1)
    pose[:, 2, 3] = 0.8
    return {
        keys.IMAGE: frames,
        keys.IMAGE_POSE: frames,
        keys.IMAGE_INPUT: frames[0],
        keys.CONDITION: ["day-clear"] * batch,
        keys.INPUT_CONDITION: ["day-clear"] * batch,
        keys.K: K.repeat(batch, 1, 1),
        keys.INV_K: torch.linalg.inv(K).repeat(batch, 1, 1),
        keys.POSE_GT: {-1: pose, 1: pose},
    }


LAYOUTS = ("NCHW", "channels_last", "channels_last+compile")


def _optimizer(module: torch.nn.Module) -> torch.optim.Optimizer:
    """The optimiser of a method's ``configure_optimizers`` (with or without a scheduler)."""
    configured = module.configure_optimizers()
    return configured["optimizer"] if isinstance(configured, dict) else configured


def _rows(module: torch.nn.Module, data: dict, batch: int, repeats: int, layout: str,
          compile_module: bool = False) -> list[str]:
    """Training-step and inference rows of one memory layout (``compile_module``: after the
    FLOPs are counted, :meth:`compile_for_training`, as ``run.compile=true``; the first
    calls, which compile, are warm-up)."""
    optimizer = _optimizer(module)

    def train_step() -> None:
        optimizer.zero_grad(set_to_none=True)
        module.training_losses(data)["loss"].backward()
        optimizer.step()

    depth_net = module.depth_net
    image, conditions = data[keys.IMAGE_INPUT], data[keys.CONDITION]

    @torch.inference_mode()
    def infer() -> None:
        depth_net(image, conditions)

    flop_counts = {}
    for name, fn, training in (("training step", train_step, True),
                               ("depth inference", infer, False)):
        module.train(training)
        flop_counts[name] = count_flops(fn)
    if compile_module:
        module.compile_for_training()
    rows = []
    for name, fn, training in (("training step", train_step, True),
                               ("depth inference", infer, False)):
        module.train(training)
        timed = side_by_side({name: fn}, repeats, warmup=3 if compile_module else 2)[name]
        flops, seconds = flop_counts[name], timed["seconds"]
        fraction = fraction_of_peak(flops, timed["pairs"])
        rows.append(f"| {name} | {layout} | {seconds * 1e3:.1f} ms | {batch / seconds:.2f} | "
                    f"{flops / 1e9:.2f} | {flops / seconds / 1e9:.1f} | {timed['peak']:.0f} | "
                    f"{format_fraction(fraction)} |")
    return rows


PRECISIONS = ("32-true", "bf16-mixed")


def gpu_utilization_reader(device: torch.device) -> Callable[[], float | None] | None:
    """A function returning the GPU's current utilisation in % (NVML through
    ``torch.cuda.utilization``, else ``nvidia-smi``), or None where neither is available."""
    if device.type != "cuda":
        return None
    index = device.index if device.index is not None else torch.cuda.current_device()
    try:
        torch.cuda.utilization(index)
        return lambda: float(torch.cuda.utilization(index))
    except Exception:  # noqa: BLE001 - pynvml missing or NVML not usable
        pass
    smi = shutil.which("nvidia-smi")
    if smi is None:
        return None

    def query() -> float | None:
        done = subprocess.run([smi, "--query-gpu=utilization.gpu", "--format=csv,noheader,"
                               "nounits", "-i", str(index)], capture_output=True, text=True)
        try:
            return float(done.stdout.strip().splitlines()[0])
        except (ValueError, IndexError):
            return None
    return query


class UtilizationSampler:
    """Samples ``read()`` every ``interval`` seconds in a thread while in the ``with`` block;
    ``mean`` is the average of the samples (None without any)."""

    def __init__(self, read: Callable[[], float | None] | None, interval: float = 0.05) -> None:
        self.read, self.interval = read, interval
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _loop(self) -> None:
        while not self._stop.is_set():
            value = self.read() if self.read else None
            if value is not None:
                self.samples.append(value)
            self._stop.wait(self.interval)

    def __enter__(self) -> UtilizationSampler:
        if self.read is not None:
            self._thread = threading.Thread(target=self._loop, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    @property
    def mean(self) -> float | None:
        return statistics.mean(self.samples) if self.samples else None


def accelerator_table(device: str, precision: str, height: int, width: int, batch: int,
                      repeats: int, overrides: list[str]) -> str:
    """Training step and depth inference on ``device`` at ``precision`` (``bf16-mixed``:
    ``torch.autocast`` to bfloat16, as Lightning's ``precision=bf16-mixed``); a Markdown table of
    step time, samples/s, GPU utilisation (mean of samples taken while timing) and peak memory.
    """
    from lightning.fabric.utilities.apply_func import move_data_to_device

    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    target = torch.device(device)
    if target.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"--device {device} but no CUDA device is available")
    cfg = train_config(overrides)
    torch.manual_seed(0)
    module = build_module(cfg.model, cfg.method).to(target)
    data = move_data_to_device(synthetic_batch(batch, height, width), target)
    optimizer = _optimizer(module)

    def autocast() -> object:
        return (torch.autocast(target.type, dtype=torch.bfloat16)
                if precision == "bf16-mixed" else nullcontext())

    def sync() -> None:
        if target.type == "cuda":
            torch.cuda.synchronize(target)

    def train_step() -> None:
        optimizer.zero_grad(set_to_none=True)
        with autocast():
            loss = module.training_losses(data)["loss"]
        loss.backward()
        optimizer.step()
        sync()

    image, conditions = data[keys.IMAGE_INPUT], data[keys.CONDITION]

    @torch.inference_mode()
    def infer() -> None:
        with autocast():
            module.depth_net(image, conditions)
        sync()

    read = gpu_utilization_reader(target)
    lines = [f"md4all.bench on {_device_name(target)}: {width}x{height}, batch {batch}, "
             f"{precision}; medians over {repeats} calls", "",
             "| what | time | samples/s | GPU utilisation | peak memory |",
             "|---|---:|---:|---:|---:|"]
    for name, fn, training in (("training step", train_step, True),
                               ("depth inference", infer, False)):
        module.train(training)
        for _ in range(3):
            fn()
        if target.type == "cuda":
            torch.cuda.reset_peak_memory_stats(target)
        with UtilizationSampler(read) as util:
            seconds = median_seconds(fn, repeats, warmup=0)
        util_text = "-" if util.mean is None else f"{util.mean:.0f} %"
        memory = (f"{torch.cuda.max_memory_allocated(target) / 2**30:.1f} GiB"
                  if target.type == "cuda" else "-")
        lines.append(f"| {name} | {seconds * 1e3:.1f} ms | {batch / seconds:.1f} | {util_text} | "
                     f"{memory} |")
    return "\n".join(lines)


def _device_name(device: torch.device) -> str:
    return torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"


def run(height: int, width: int, batch: int, repeats: int, overrides: list[str],
        layouts: tuple[str, ...] = LAYOUTS) -> str:
    """Measure every row for each memory layout, side by side; returns a Markdown table.

    ``channels_last`` is what ``run.channels_last=true`` trains with (the networks and the
    image batches converted, :func:`md4all.methods.base.channels_last_batch`);
    ``channels_last+compile`` adds ``run.compile=true`` (compiles for ~1 min on 2 cores the
    first time; Inductor caches it).
    """
    cfg = train_config(overrides)
    rows = []
    for layout in layouts:
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        torch.manual_seed(0)
        module = build_module(cfg.model, cfg.method)
        data = synthetic_batch(batch, height, width)
        if layout.startswith("channels_last"):
            module = module.to(memory_format=torch.channels_last)
            data = channels_last_batch(data)
        rows += _rows(module, data, batch, repeats, layout, layout.endswith("+compile"))
    header = [
        f"md4all.bench: {width}x{height}, batch {batch}, fp32, {cpu_description()}; "
        "medians over the calls; each call's fraction is against the peak GFLOP/s (the best "
        "of the probe's GEMMs and oneDNN convolutions) sampled right before and after it",
        "",
        "| what | layout | time | samples/s | GFLOP | GFLOP/s | peak GFLOP/s | of peak |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    return "\n".join(header + rows)


def export_latency(
    depth_net: nn.Module,
    *,
    height: int = 320,
    width: int = 576,
    batch: int = 1,
    formats: Sequence[str] = FORMATS,
    repeats: int = 10,
    warmup: int = 3,
    threads: int | None = None,
    condition: str = "day",
    peak_gflops: float | None = None,
) -> dict[str, Any]:
    """Latency of eager PyTorch fp32 and of the exported models, measured side by side.

    The calls are interleaved (eager, onnx, torchscript, aoti, eager, ...) and each is bracketed
    by peak samples (:func:`side_by_side`), so that load changes on a shared
    machine hit every backend and the peak alike; times are medians over ``repeats``, fractions
    the medians of each call's GFLOP/s over its bracketing peak. Eager is
    ``depth_net(image, conditions)`` under ``torch.inference_mode`` (as :func:`run`).

    Args:
        depth_net: the network (any normalisation; daytime uses ``condition``).
        height, width, batch: the input ``[batch,3,height,width]``.
        formats: exported formats to time.
        threads: intra-op threads of onnxruntime; default PyTorch's (``torch.get_num_threads``).
        peak_gflops: a fixed peak for the ``*_of_peak`` fractions (tests); default the
            bracketing samples.

    Returns:
        ``{"eager_ms", "<fmt>_ms" (medians), "eager_best_ms", "<fmt>_best_ms" (fastest call),
        "<fmt>_speedup" (eager / exported, medians), "<fmt>_best_speedup" (fastest calls),
        "<fmt>_max_abs_error" (metres, against the network as trained), "eager_gflop",
        "<fmt>_gflop" (the FLOPs each runs; lower where the decoder is folded), "peak_gflops"
        (median sample), "eager_of_peak", "<fmt>_of_peak" (of its own FLOPs), "threads",
        "size", "batch"}``.
    """
    size = check_input_size((height, width))
    threads = threads or default_threads()
    depth_net = depth_net.eval()
    models = {fmt: deployed_model(depth_net, fmt, condition) for fmt in formats}
    image = example_images(batch, size, seed=2)
    conditions = [condition] * batch
    reference = DeployedDepthNet(depth_net, condition, fold=False)
    with torch.inference_mode():
        flops = {"eager": count_flops(lambda: depth_net(image, conditions))}
        flops.update({fmt: count_flops(lambda m=m: m(image)) for fmt, m in models.items()})
    with tempfile.TemporaryDirectory(prefix="md4all-export-") as folder:
        runners = {fmt: exported_runner(m, fmt, size, Path(folder), threads)
                   for fmt, m in models.items()}
        result: dict[str, Any] = {"size": list(size), "batch": batch, "threads": threads,
                                  "cpu": cpu_description()}
        for name, runner in runners.items():
            result[f"{name}_max_abs_error"] = parity_error(reference, runner, image)

        @torch.inference_mode()
        def eager() -> None:
            depth_net(image, conditions)

        calls: dict[str, Callable[[], object]] = {"eager": eager}
        calls.update({name: (lambda r=runner: r(image)) for name, runner in runners.items()})
        timed = side_by_side(calls, repeats, warmup, PeakSampler())
    peaks = [p for t in timed.values() for _, p in t["pairs"]]
    result["peak_gflops"] = peak_gflops or statistics.median(peaks)
    eager_s, eager_best = timed["eager"]["seconds"], timed["eager"]["best"]
    for name, t in timed.items():
        executed = flops[name]
        result[f"{name}_gflop"] = executed / 1e9
        result[f"{name}_ms"] = t["seconds"] * 1e3
        result[f"{name}_best_ms"] = t["best"] * 1e3
        result[f"{name}_of_peak"] = (executed / t["seconds"] / 1e9 / peak_gflops if peak_gflops
                                     else fraction_of_peak(executed, t["pairs"]))
        if name != "eager":
            result[f"{name}_speedup"] = eager_s / t["seconds"]
            result[f"{name}_best_speedup"] = eager_best / t["best"]
    return result


def latency_table(result: dict[str, Any]) -> str:
    """Markdown rows of an :func:`export_latency` result (one row per backend)."""
    height, width = result["size"]
    lines = [
        f"exported depth inference: {width}x{height}, batch {result['batch']}, fp32, "
        f"{result.get('cpu', cpu_description())}, median peak {result['peak_gflops']:.0f} "
        "GFLOP/s (the probe's best kernel); "
        "GFLOP/s and of peak count the FLOPs each backend runs (fewer where the decoder's "
        "upsampling is folded into its convolutions)",
        "",
        "| backend | median | fastest | vs eager (median / fastest) | GFLOP | GFLOP/s | of peak "
        "| max abs error (m) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    names = ["eager"] + [k[: -len("_speedup")] for k in result
                         if k.endswith("_speedup") and not k.endswith("_best_speedup")]
    for name in names:
        ms, best = result[f"{name}_ms"], result[f"{name}_best_ms"]
        speed = "1.00x" if name == "eager" else (
            f"{result[f'{name}_speedup']:.2f}x / {result[f'{name}_best_speedup']:.2f}x")
        error = "-" if name == "eager" else f"{result[f'{name}_max_abs_error']:.2e}"
        gflop = result[f"{name}_gflop"]
        lines.append(f"| {name} | {ms:.1f} ms | {best:.1f} ms | {speed} | {gflop:.2f} | "
                     f"{gflop / ms * 1e3:.1f} | {format_fraction(result[f'{name}_of_peak'])} "
                     f"| {error} |")
    return "\n".join(lines)


def exported_table(height: int, width: int, batch: int, repeats: int,
                   overrides: list[str]) -> str:
    """Latency of the exported depth net (ONNX Runtime, TorchScript, AOTInductor) next to eager
    PyTorch, side by side (:func:`export_latency`)."""
    cfg = train_config(overrides)
    torch.manual_seed(0)
    module = build_module(cfg.model, cfg.method)
    result = export_latency(module.depth_net, height=height, width=width, batch=batch,
                            repeats=max(repeats, 5))
    return latency_table(result)


@entry_point("md4all.bench")
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--height", type=int, default=320)
    parser.add_argument("--width", type=int, default=576)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu",
                        help="cpu (default: fractions of the probe's peak, all layouts, exported "
                             "models) or cuda[:N] (step time, samples/s, GPU utilisation)")
    parser.add_argument("--precision", choices=PRECISIONS, default="32-true",
                        help="with --device cuda: 32-true or bf16-mixed (autocast)")
    parser.add_argument("--layout", choices=LAYOUTS, action="append",
                        help="memory layout(s) to measure (default: all, side by side)")
    parser.add_argument("--data-pipeline", nargs="*", metavar="OVERRIDE", default=None,
                        help="also time the training DataLoader of these overrides "
                             "(default dataset=synthetic)")
    parser.add_argument("--no-exported", action="store_true",
                        help="skip the exported-model latency (needs the export extra)")
    parser.add_argument("--kernels", action="store_true",
                        help="only compare the loss's fast and reference kernels "
                             "(method.loss.kernels), forward + backward")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. model/size@model=resnet18_synthetic (the small nets)")
    args = parser.parse_args(argv)
    if args.kernels:
        print(kernels_table(args.height, args.width, args.batch, args.repeats))
        return
    layouts = tuple(args.layout) if args.layout else LAYOUTS
    if args.device != "cpu":
        print(accelerator_table(args.device, args.precision, args.height, args.width, args.batch,
                                args.repeats, args.overrides))
    else:
        if args.precision != "32-true":
            parser.error("--precision applies to --device cuda; the CPU bench is fp32")
        print(run(args.height, args.width, args.batch, args.repeats, args.overrides, layouts))
    if not args.no_exported and args.device == "cpu":
        print("\n" + exported_table(args.height, args.width, args.batch, args.repeats,
                                    args.overrides))
    if args.data_pipeline is not None:
        rate, what = data_pipeline_samples_per_second(args.data_pipeline or ["dataset=synthetic"])
        print(f"\ndata pipeline ({what}): {rate:.1f} samples/s")


def kernels_table(height: int, width: int, batch: int, repeats: int) -> str:
    """The loss's two kernel paths (``kernels`` of :class:`SelfSupervisedLoss`) side by side,
    forward + backward each: the photometric error of one image against a key, one warp, and the
    whole loss (4 decoder scales, 2 reference frames, automasking) at ``height x width``;
    returns a Markdown table: median times, their ratio reference / fast, and the ratio of
    each path's fastest call (the steadier one on a busy machine)."""
    torch.manual_seed(0)
    data = synthetic_batch(batch, height, width)
    frames, K, inv_K = data[keys.IMAGE], data[keys.K], data[keys.INV_K]
    poses = {fid: pose.clone().requires_grad_() for fid, pose in data[keys.POSE_GT].items()}
    disps = [(0.05 + 0.1 * torch.rand(batch, 1, height // 2**s, width // 2**s)).requires_grad_()
             for s in range(4)]
    pred = frames[-1].clone().requires_grad_()
    depth = (1 / disps[0]).detach().requires_grad_()
    key = frames[0]
    stats = key_statistics(key)
    losses = {kernels: SelfSupervisedLoss(kernels=kernels) for kernels in KERNELS}

    def photometric(kernels: str) -> None:
        target = stats if kernels == "fast" else key
        photometric_error(pred, target, kernels=kernels).sum().backward()

    def warp(kernels: str) -> None:
        warp_image(frames[-1], depth, poses[-1], K, inv_K, kernels=kernels).sum().backward()

    def loss(kernels: str) -> None:
        losses[kernels](frames, disps, poses, K, inv_K, data[keys.POSE_GT])["loss"].backward()

    rows, sampler = [], PeakSampler(scale=0.05)  # a token one: no fractions of the peak here
    for name, fn in (("photometric error (SSIM + L1)", photometric), ("warp", warp),
                     ("SelfSupervisedLoss", loss)):
        timed = side_by_side({kernels: functools.partial(fn, kernels) for kernels in KERNELS},
                             repeats, sampler=sampler)
        fast, reference = timed["fast"]["seconds"], timed["reference"]["seconds"]
        best = timed["reference"]["best"] / timed["fast"]["best"]
        rows.append(f"| {name} | {fast * 1e3:.1f} ms | {reference * 1e3:.1f} ms | "
                    f"{reference / fast:.2f}x | {best:.2f}x |")
    header = [
        f"md4all.bench --kernels: {width}x{height}, batch {batch}, fp32, "
        f"{torch.get_num_threads()} threads; forward + backward, medians of {repeats} calls "
        "taken round-robin",
        "",
        "| what | fast | reference | reference / fast | of the fastest calls |",
        "|---|---:|---:|---:|---:|",
    ]
    return "\n".join(header + rows)


if __name__ == "__main__":
    sys.exit(main())
