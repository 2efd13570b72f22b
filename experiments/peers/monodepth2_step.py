"""Monodepth2's own training step, timed beside ``python -m md4all.bench`` (README, Benchmark).

Runs the ``Trainer`` of a checkout of nianticlabs/monodepth2 (not part of md4all: fetch it
yourself; its licence is its own) on a synthetic batch in Monodepth2's batch format and times
what its ``run_epoch`` does per batch: ``process_batch``, ``zero_grad``, ``backward`` and the
Adam ``step``. What a step never touches (tensorboardX, its KITTI reader, IPython, skimage) is
stubbed, so only torch and torchvision (for its ResNet) are needed::

    python experiments/peers/monodepth2_step.py --repo /path/to/monodepth2 [--channels-last]

It prints the median and the fastest of ``--steps`` steps after two warm-up steps.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import types

import torch


class _NoData(torch.utils.data.Dataset):
    """Stands in for Monodepth2's KITTI readers (its Trainer builds loaders it never reads)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        pass

    def __len__(self) -> int:
        return 4


def _stub_modules() -> None:
    stubs = {"tensorboardX": {"SummaryWriter": lambda *a, **k: None},
             "IPython": {"embed": lambda: None}, "skimage": {}, "skimage.transform": {},
             "datasets": {"KITTIRAWDataset": _NoData, "KITTIOdomDataset": _NoData}}
    for name, attributes in stubs.items():
        module = types.ModuleType(name)
        for key, value in attributes.items():
            setattr(module, key, value)
        sys.modules[name] = module


def monodepth2_batch(frame_ids: list[int], height: int, width: int, batch: int) -> dict:
    """Monodepth2's training batch: ``("color"|"color_aug", frame, scale)`` images at scales
    0-3 and ``("K"|"inv_K", scale)``, random images, KITTI-like intrinsics."""
    generator = torch.Generator().manual_seed(0)
    inputs: dict = {}
    K = torch.tensor([[0.58 * width, 0, 0.5 * width, 0], [0, 1.92 * height, 0.5 * height, 0],
                      [0, 0, 1, 0], [0, 0, 0, 1.0]])
    for scale in range(4):
        scaled = K.clone()
        scaled[:2] /= 2**scale
        inputs[("K", scale)] = scaled[None].repeat(batch, 1, 1)
        inputs[("inv_K", scale)] = torch.linalg.inv(scaled)[None].repeat(batch, 1, 1)
    for frame in frame_ids:
        full = torch.rand(batch, 3, height, width, generator=generator)
        for scale in range(4):
            image = full if scale == 0 else torch.nn.functional.interpolate(
                full, size=(height // 2**scale, width // 2**scale), mode="area")
            inputs[("color", frame, scale)], inputs[("color_aug", frame, scale)] = image, image
    return inputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repo", required=True, help="a checkout of nianticlabs/monodepth2")
    parser.add_argument("--height", type=int, default=320)
    parser.add_argument("--width", type=int, default=576)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--channels-last", action="store_true")
    parser.add_argument("--inference", action="store_true",
                        help="time the depth net's forward instead (encoder + decoder, eval, "
                             "no_grad), as its test_simple.py runs it")
    args = parser.parse_args()
    sys.path.insert(0, args.repo)
    _stub_modules()
    from options import MonodepthOptions  # Monodepth2's modules, from --repo
    import trainer as monodepth2

    opts = MonodepthOptions().parser.parse_args([
        "--height", str(args.height), "--width", str(args.width), "--batch_size",
        str(args.batch), "--no_cuda", "--weights_init", "scratch", "--num_workers", "0",
        "--log_dir", "/tmp/monodepth2-step"])
    monodepth2.Trainer.save_opts = lambda self: None
    runner = monodepth2.Trainer(opts)
    runner.set_train()
    inputs = monodepth2_batch(opts.frame_ids, args.height, args.width, args.batch)
    if args.channels_last:
        for model in runner.models.values():
            model.to(memory_format=torch.channels_last)
        inputs = {k: v.contiguous(memory_format=torch.channels_last) if v.dim() == 4 else v
                  for k, v in inputs.items()}

    def step() -> float:
        start = time.perf_counter()
        _, losses = runner.process_batch(inputs)
        runner.model_optimizer.zero_grad()
        losses["loss"].backward()
        runner.model_optimizer.step()
        return time.perf_counter() - start

    def infer() -> float:
        start = time.perf_counter()
        with torch.no_grad():
            runner.models["depth"](runner.models["encoder"](inputs[("color", 0, 0)]))
        return time.perf_counter() - start

    if args.inference:
        for model in runner.models.values():
            model.eval()
        step = infer

    for _ in range(2):
        step()
    times = [step() for _ in range(args.steps)]
    layout = "channels_last" if args.channels_last else "NCHW"
    what = "depth inference" if args.inference else "training step"
    print(f"monodepth2 {what}, {layout}, {args.width}x{args.height}, batch {args.batch}, "
          f"{torch.get_num_threads()} threads: median {statistics.median(times) * 1e3:.0f} ms, "
          f"fastest {min(times) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
