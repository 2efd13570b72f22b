"""Export the depth net for deployment: ``python -m md4all.deploy.export CHECKPOINT --format onnx``.

The exported model takes an RGB image batch ``[B,3,H,W]`` float32 in [0, 1] and returns depth in
metres ``[B,1,H,W]`` (scale 0); the batch axis is dynamic, ``H`` and ``W`` are fixed at export.
The input normalisation is part of the graph: a time-dependent ("daytime") model is exported for
one condition (``--condition day|night``). Formats:

- ``onnx`` (needs the ``export`` extra: onnx, onnxruntime): opset 18, BatchNorm folded into the
  convolutions; :class:`~md4all.deploy.runtime.OnnxRunner` runs it with all of onnxruntime's
  graph optimisations.
- ``torchscript``: traced and frozen (BatchNorm folded, constants propagated);
  :class:`~md4all.deploy.runtime.TorchScriptRunner` loads it (channels_last inside, frozen).
- ``aoti`` (``.pt2``): ``torch.export`` + AOTInductor, compiled ahead of time with freezing
  (BatchNorm folded, weights pre-packed, activations and padding fused into oneDNN
  convolutions); exporting needs a C++ compiler, running needs only PyTorch
  (:class:`~md4all.deploy.runtime.AotiRunner`). CPU only. The fastest on the CPU, then
  TorchScript, then ONNX Runtime (README, Benchmark).

TorchScript and AOTInductor export the decoder folded (:class:`FoldedDepthDecoder`: the nearest
upsamplings folded into transposed convolutions, the same values with ~10 % fewer FLOPs; see
:data:`FOLDED_FORMATS`). Every file carries a JSON description (input size, depth range,
normalisation, condition, source; :class:`~md4all.deploy.model.ExportInfo`). After writing, the
exported model is run against the PyTorch network on random images and the largest absolute
depth difference (metres) is printed and returned.

:func:`md4all.bench.export_latency` times eager PyTorch and the exported models side by side.
"""

from __future__ import annotations

import argparse
import copy
import io
import logging
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from md4all.cli import entry_point
from md4all.deploy.model import (
    CONDITIONS,
    DEFAULT_SIZE,
    INPUT_NAME,
    METADATA_KEY,
    OUTPUT_NAME,
    DeployedDepthNet,
    ExportError,
    ExportInfo,
    check_input_size,
    checkpoint_input_size,
    example_images,
    load_depth_net,
)
from md4all.deploy.runtime import AOTI_SUFFIX, load_exported, parity_error
from md4all.deploy.temporal import export_pose, pose_export_path
from md4all.io import write_bytes_atomic
from md4all.temporal import DEFAULT_FUSION
from md4all.timing import PeakSampler, side_by_side

log = logging.getLogger(__name__)

FORMATS = ("onnx", "torchscript", "aoti")
DEFAULT_OPSET = 18
SUFFIXES = {"onnx": ".onnx", "torchscript": ".pt", "aoti": AOTI_SUFFIX}
# Formats whose graph gets the folded decoder (FoldedDepthDecoder): faster with TorchScript and
# AOTInductor (oneDNN transposed convolutions), slower with ONNX Runtime (its ConvTranspose),
# measured side by side at 576x320 on 2 cores.
FOLDED_FORMATS = ("torchscript", "aoti")


def deployed_model(depth_net: nn.Module, fmt: str, condition: str | None = None
                   ) -> DeployedDepthNet:
    """The :class:`DeployedDepthNet` that format ``fmt`` exports (folded per
    :data:`FOLDED_FORMATS`)."""
    return DeployedDepthNet(depth_net, condition, fold=fmt in FOLDED_FORMATS)


def onnx_bytes(model: DeployedDepthNet, input_size: tuple[int, int], info: ExportInfo,
               opset: int = DEFAULT_OPSET) -> bytes:
    """The ONNX serialisation of ``model`` (dynamic batch, fixed ``input_size``), with ``info``."""
    try:
        import onnx
    except ImportError as error:
        raise ExportError("ONNX export needs the 'export' extra: pip install -e '.[export]' "
                          "(onnx, onnxruntime)") from error
    buffer = io.BytesIO()
    with torch.no_grad(), _quiet_tracing():
        torch.onnx.export(
            model, (example_images(1, input_size),), buffer, dynamo=False, opset_version=opset,
            input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
            do_constant_folding=True,
        )
    proto = onnx.load_from_string(buffer.getvalue())
    proto.doc_string = "md4all depth: image [B,3,H,W] RGB in [0,1] -> depth [B,1,H,W] in metres"
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, info.to_json()
    onnx.checker.check_model(proto)
    return proto.SerializeToString()


class _ChannelsLast(nn.Module):
    """Runs ``inner`` (converted to channels_last) on a channels_last copy of the input: on the
    CPU oneDNN's convolutions are much faster in that layout (same values)."""

    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        self.inner = copy.deepcopy(inner).to(memory_format=torch.channels_last)

    def forward(self, image: Tensor) -> Tensor:
        return self.inner(image.contiguous(memory_format=torch.channels_last)).contiguous()


def torchscript_bytes(model: DeployedDepthNet, input_size: tuple[int, int],
                      info: ExportInfo) -> bytes:
    """A traced, frozen, channels_last TorchScript serialisation of ``model`` with ``info`` as
    an extra file (measured faster than NCHW, and than ``optimize_for_inference``, on 2 CPU
    cores: README, Export)."""
    with torch.no_grad(), _quiet_tracing():
        traced = torch.jit.trace(_ChannelsLast(model).eval(), (example_images(1, input_size),))
    frozen = torch.jit.freeze(traced.eval())
    buffer = io.BytesIO()
    torch.jit.save(frozen, buffer, _extra_files={METADATA_KEY: info.to_json()})
    return buffer.getvalue()


def aoti_bytes(model: DeployedDepthNet, input_size: tuple[int, int], info: ExportInfo) -> bytes:
    """An AOTInductor package (``.pt2``) of ``model`` for the CPU: dynamic batch, fixed
    ``input_size``, frozen weights, ``info`` in the package metadata.

    Raises:
        ExportError: ``torch.export`` or the ahead-of-time compilation failed (it needs a C++
            compiler, e.g. g++).
    """
    from torch._inductor import aoti_compile_and_package

    batch = torch.export.Dim("batch", min=1)
    buffer = io.BytesIO()
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            program = torch.export.export(model, (example_images(2, input_size),),
                                          dynamic_shapes={"image": {0: batch}})
            aoti_compile_and_package(program, package_path=buffer, inductor_configs={
                "freezing": True, "aot_inductor.metadata": {METADATA_KEY: info.to_json()}})
    except Exception as error:  # noqa: BLE001 - export and inductor raise many error types
        raise ExportError(f"AOTInductor export failed (it needs a C++ compiler such as g++): "
                          f"{type(error).__name__}: {error}") from error
    return buffer.getvalue()


@contextmanager
def _quiet_tracing() -> Iterator[None]:
    """Silence the tracer's warnings about the forward's shape checks (they hold) and the
    deprecation notice of the TorchScript-based ONNX exporter."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=torch.jit.TracerWarning)
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", module="torch.onnx")
        yield


@dataclass
class ExportResult:
    """What :func:`export` wrote and how close it is to PyTorch."""

    path: Path
    info: ExportInfo
    max_abs_error: float  # metres, on ``parity_images`` random images
    parity_images: int
    format: str = ""  # the format written (``--format auto``: the fastest here)
    timings: dict[str, float] = field(default_factory=dict)  # ``auto``: median ms per format
    extras: dict[str, Any] = field(default_factory=dict)


def _resolve_size(checkpoint: str | Path, input_size: Sequence[int] | None) -> tuple[int, int]:
    if input_size is not None:
        return check_input_size(input_size)
    stored = checkpoint_input_size(checkpoint)
    if stored is None:
        log.info("no input size recorded for %s: using %dx%d (pass --height/--width)",
                 checkpoint, *DEFAULT_SIZE)
    return stored or DEFAULT_SIZE


def export(checkpoint: str | Path, fmt: str, out: str | Path, *, condition: str | None = None,
           input_size: Sequence[int] | None = None, opset: int = DEFAULT_OPSET,
           overwrite: bool = False, parity_batch: int = 2,
           with_pose: bool = False) -> ExportResult:
    """Export the depth net of ``checkpoint`` to ``out`` and check it against PyTorch.

    Args:
        checkpoint: a training checkpoint (.ckpt) or run folder.
        fmt: ``onnx``, ``torchscript`` or ``aoti``.
        out: the file to write (never overwritten unless ``overwrite``).
        condition: ``day``/``night`` for a daytime-normalised net.
        input_size: ``(H, W)``; default: the checkpoint's training size, else 320x576.
        opset: ONNX opset.
        parity_batch: random images the parity check runs (also checks the dynamic batch).
        with_pose: also write the checkpoint's pose net (a DD student: its teacher's) as
            TorchScript beside ``out`` (:func:`md4all.deploy.temporal.pose_export_path`), for
            ``md4all.predict --temporal`` with the exported model.

    Raises:
        FileExistsError: ``out`` exists and ``overwrite`` is False.
        ExportError: the format, condition or exported model is unusable.
    """
    if fmt not in FORMATS and fmt != "auto":
        raise ExportError(f"format must be one of {FORMATS} or auto, got {fmt!r}")
    out = Path(out)
    size = _resolve_size(checkpoint, input_size)
    depth_net = load_depth_net(checkpoint)
    timings: dict[str, float] = {}
    if fmt == "auto":  # the fastest here; --out takes its suffix
        fmt, timings = fastest_format(lambda f: deployed_model(depth_net, f, condition), size)
        out = out.with_suffix(SUFFIXES[fmt]) if out.suffix in SUFFIXES.values() else Path(
            f"{out}{SUFFIXES[fmt]}")
    for path in [out] + ([pose_export_path(out)] if with_pose else []):
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path} exists; refusing to overwrite (pass --overwrite)")
    model = deployed_model(depth_net, fmt, condition)
    if condition is not None and model.condition is None:
        log.warning("--condition %s ignored: the depth net normalises with mode %r",
                    condition, model.normalization)
    info = model.info(size, source=str(checkpoint), fmt=fmt)
    data = serialize(model, fmt, size, info, opset)
    write_bytes_atomic(out, data, overwrite=overwrite)
    runner = load_exported(out)
    # against the network as trained (the exported graph may have its decoder folded)
    reference = DeployedDepthNet(depth_net, model.condition, fold=False)
    error = parity_error(reference, runner, example_images(parity_batch, size, seed=1))
    if with_pose:
        from md4all.methods.build import load_module, pose_net_of

        pose_net = pose_net_of(load_module(checkpoint), None, "the checkpoint")
        pose_size = tuple(v // DEFAULT_FUSION.pose_downscale for v in size)
        pose_error = export_pose(pose_net, pose_export_path(out), pose_size, model.condition,
                                 overwrite)
        log.info("pose net: %s (TorchScript; max abs error vs PyTorch %.3e)",
                 pose_export_path(out), pose_error)
    return ExportResult(out, info, error, parity_batch, fmt, timings)


#: ``--format auto``: the candidates, timed side by side on this machine (AOTInductor needs a
#: C++ compiler and ONNX Runtime the export extra: a candidate that cannot be built is skipped).
AUTO_FORMATS = FORMATS


def exported_runner(model: DeployedDepthNet, fmt: str, size: tuple[int, int], folder: Path,
                    threads: int | None = None) -> Callable[[Tensor], Tensor]:
    """``model`` serialised as ``fmt`` into ``folder`` and loaded with its runtime."""
    info = model.info(size, source=f"{fmt} timing", fmt=fmt)
    path = write_bytes_atomic(folder / f"depth{SUFFIXES[fmt]}", serialize(model, fmt, size, info))
    return load_exported(path, threads=threads)


def fastest_format(model_for: Callable[[str], DeployedDepthNet], size: tuple[int, int],
                   formats: Sequence[str] | None = None, repeats: int = 5,
                   timer: Callable[[dict[str, Callable[[], object]]], dict[str, float]]
                   | None = None) -> tuple[str, dict[str, float]]:
    """The format whose exported depth net runs fastest here, and each one's median ms.

    Every format is serialised, loaded with its runtime and timed round-robin (batch 1, the
    export size); a format that fails to build or load is logged and left out.

    Args:
        model_for: the deployed model of a format (folded or not, :func:`deployed_model`).
        formats: the candidates (default :data:`AUTO_FORMATS`).
        timer: ``calls -> median seconds`` (default :func:`md4all.timing.side_by_side`).
    """
    image = example_images(1, size, seed=3)
    runners: dict[str, Callable[[], object]] = {}
    with tempfile.TemporaryDirectory(prefix="md4all-export-auto-") as folder:
        for fmt in formats or AUTO_FORMATS:
            try:
                runner = exported_runner(model_for(fmt), fmt, size, Path(folder))
            except Exception as error:  # noqa: BLE001 - a missing runtime/compiler: skip it
                log.warning("--format auto: %s left out (%s)", fmt, str(error).splitlines()[0])
                continue
            runners[fmt] = (lambda r=runner: r(image))
        if not runners:
            raise ExportError("--format auto: no format could be exported here")
        if timer is None:
            timed = side_by_side(runners, repeats, warmup=2, sampler=PeakSampler(scale=0.05))
            seconds = {fmt: t["seconds"] for fmt, t in timed.items()}
        else:
            seconds = timer(runners)
    best = min(seconds, key=seconds.__getitem__)
    log.info("--format auto: %s (%s, median of %d calls each, batch 1, %dx%d)", best,
             ", ".join(f"{f} {t * 1e3:.1f} ms" for f, t in seconds.items()), repeats, *size)
    return best, {fmt: t * 1e3 for fmt, t in seconds.items()}


def serialize(model: DeployedDepthNet, fmt: str, size: tuple[int, int], info: ExportInfo,
              opset: int = DEFAULT_OPSET) -> bytes:
    """The bytes of ``model`` exported as ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "onnx":
        return onnx_bytes(model, size, info, opset)
    if fmt == "torchscript":
        return torchscript_bytes(model, size, info)
    if fmt == "aoti":
        return aoti_bytes(model, size, info)
    raise ExportError(f"format must be one of {FORMATS}, got {fmt!r}")


@entry_point("md4all.deploy.export")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m md4all.deploy.export",
        description="Export the depth net of a checkpoint to ONNX, TorchScript or an "
                    "AOTInductor package: image "
                    "[B,3,H,W] RGB in [0,1] -> depth [B,1,H,W] in metres.")
    parser.add_argument("checkpoint", help="training checkpoint (.ckpt) or run folder")
    parser.add_argument("--format", choices=(*FORMATS, "auto"), required=True,
                        help="auto: time every format here and write the fastest (--out takes "
                             "its suffix)")
    parser.add_argument("--out", required=True, type=Path, help="file to write (.onnx / .pt / .pt2)")
    parser.add_argument("--condition", choices=CONDITIONS, default=None,
                        help="statistics of a time-dependent (daytime) normalisation")
    parser.add_argument("--height", type=int, default=None,
                        help="input height (default: the checkpoint's training size, else 320)")
    parser.add_argument("--width", type=int, default=None,
                        help="input width (default: the checkpoint's training size, else 576)")
    parser.add_argument("--opset", type=int, default=DEFAULT_OPSET)
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--with-pose", action="store_true",
                        help="also export the pose net (TorchScript, <out stem>_pose.pt) for "
                             "md4all.predict --temporal")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if (args.height is None) != (args.width is None):
        parser.error("give both --height and --width, or neither")
    size = None if args.height is None else (args.height, args.width)
    result = export(args.checkpoint, args.format, args.out, condition=args.condition,
                    input_size=size, opset=args.opset, overwrite=args.overwrite,
                    with_pose=args.with_pose)
    height, width = result.info.input_size
    print(f"written: {result.path} ({result.format}, input [B,3,{height},{width}], normalisation "
          f"{result.info.normalization}"
          + (f" for {result.info.condition}" if result.info.condition else "") + ")")
    print(f"max abs error vs PyTorch: {result.max_abs_error:.3e} m "
          f"({result.parity_images} random images)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
