"""Export the depth net for deployment: ``python -m md4all.export CHECKPOINT --format onnx``.

The exported model takes an RGB image batch ``[B,3,H,W]`` float32 in [0, 1] and returns depth in
metres ``[B,1,H,W]`` (scale 0); the batch axis is dynamic, ``H`` and ``W`` are fixed at export.
The input normalisation is part of the graph: a time-dependent ("daytime") model is exported for
one condition (``--condition day|night``). Formats:

- ``onnx`` (needs the ``export`` extra: onnx, onnxruntime): opset 18, BatchNorm folded into the
  convolutions; :class:`OnnxRunner` runs it with all of onnxruntime's graph optimisations.
- ``torchscript``: traced and frozen (BatchNorm folded, constants propagated);
  :class:`TorchScriptRunner` loads it (channels_last inside, frozen).
- ``aoti`` (``.pt2``): ``torch.export`` + AOTInductor, compiled ahead of time with freezing
  (BatchNorm folded, weights pre-packed, activations and padding fused into oneDNN
  convolutions); exporting needs a C++ compiler, running needs only PyTorch
  (:class:`AotiRunner`). CPU only. The fastest on the CPU, then TorchScript, then ONNX Runtime
  (README, Benchmark).

TorchScript and AOTInductor export the decoder folded (:class:`FoldedDepthDecoder`: the nearest
upsamplings folded into transposed convolutions, the same values with ~10 % fewer FLOPs; see
:data:`FOLDED_FORMATS`). Every file carries a JSON description (input size, depth range,
normalisation, condition, source; :class:`ExportInfo`). After writing, the exported model is run
against the PyTorch network on random images and the largest absolute depth difference (metres)
is printed and returned.

:func:`export_latency` times eager PyTorch and the exported models side by side (bench).
"""

from __future__ import annotations

import argparse
import copy
import io
import json
import logging
import statistics
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from md4all.cli import entry_point
from md4all.data.io import write_bytes_atomic
from md4all.models.depth_decoder import DepthDecoder, FoldedDepthDecoder
from md4all.models.depth_net import MIN_SIZE, STRIDE
from md4all.models.normalization import InputNormalizer
from md4all.ops import ReflectionPad1

log = logging.getLogger(__name__)

FORMATS = ("onnx", "torchscript", "aoti")
CONDITIONS = ("day", "night")
DEFAULT_OPSET = 18
DEFAULT_SIZE = (320, 576)  # nuScenes network input (H, W), spec §5.1
METADATA_KEY = "md4all"  # ONNX metadata_props key / TorchScript extra file name (JSON)
INPUT_NAME, OUTPUT_NAME = "image", "depth"
TORCHSCRIPT_SUFFIXES = (".pt", ".pts", ".ts", ".torchscript")
AOTI_SUFFIX = ".pt2"
EXPORTED_SUFFIXES = (".onnx", AOTI_SUFFIX, *TORCHSCRIPT_SUFFIXES)


class ExportError(RuntimeError):
    """An export or an exported model cannot be used as asked."""


@dataclass(frozen=True)
class ExportInfo:
    """What an exported depth model needs to be used correctly (stored inside the file).

    Attributes:
        input_size: network input ``(H, W)``; the batch is dynamic.
        min_depth, max_depth: output range in metres.
        normalization: the depth net's own normalisation mode (``InputNormalizer.mode``).
        condition: ``day``/``night`` for a daytime-normalised net (the stats baked in), else None.
        source: the checkpoint it was exported from.
        format: ``onnx``, ``torchscript`` or ``aoti``.
    """

    input_size: tuple[int, int]
    min_depth: float
    max_depth: float
    normalization: str
    condition: str | None = None
    source: str = ""
    format: str = ""
    md4all_export_version: int = 1

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str, where: str) -> ExportInfo:
        try:
            data = json.loads(text)
            data["input_size"] = tuple(int(v) for v in data["input_size"])
            return cls(**data)
        except (ValueError, KeyError, TypeError) as error:
            raise ExportError(f"{where}: unreadable md4all export metadata ({error})") from error


def fixed_normalizer(normalizer: InputNormalizer, condition: str | None) -> InputNormalizer:
    """A normaliser that needs no per-sample conditions, equal to ``normalizer`` for ``condition``.

    "daytime" becomes "dataset" with the day or night statistics; every other mode is kept.

    Raises:
        ExportError: a daytime normaliser without a condition, or an unknown condition.
    """
    if condition is not None and condition not in CONDITIONS:
        raise ExportError(f"condition must be one of {CONDITIONS}, got {condition!r}")
    if normalizer.mode != "daytime":
        return copy.deepcopy(normalizer)
    if condition is None:
        raise ExportError(
            "this depth net uses time-dependent (daytime) normalisation: choose the statistics "
            "with --condition day or --condition night"
        )
    stats = normalizer.day_stats if condition == "day" else normalizer.night_stats
    return InputNormalizer("dataset", dataset_stats=stats)


def inference_copy(depth_net: nn.Module, fold: bool = True) -> nn.Module:
    """An eval-mode copy of ``depth_net`` whose layers trace and export.

    With ``fold`` a :class:`DepthDecoder` becomes a :class:`FoldedDepthDecoder` (scale 0 only,
    the nearest upsamplings folded into transposed convolutions: the same values with ~10 % fewer
    FLOPs). The training-only autograd functions (:class:`md4all.ops.ReflectionPad1`, a cheaper
    backward) become ``nn.ReflectionPad2d(1)``, which computes the same values.
    (:func:`md4all.ops.stem_max_pool` takes PyTorch's own operation by itself while tracing or
    exporting.)
    """
    net = copy.deepcopy(depth_net).eval()
    if fold and isinstance(getattr(net, "decoder", None), DepthDecoder):
        net.decoder = FoldedDepthDecoder(net.decoder)
    for module in list(net.modules()):
        for name, child in list(module.named_children()):
            if isinstance(child, ReflectionPad1):
                setattr(module, name, nn.ReflectionPad2d(1))
    return net


class DeployedDepthNet(nn.Module):
    """A depth net with a fixed normalisation: RGB ``[B,3,H,W]`` in [0,1] -> depth in metres.

    Args:
        depth_net: a trained depth network (a :class:`DepthNet`, or any module with
            ``normalizer``, ``min_depth``, ``max_depth`` and ``predict_depth(image, conditions)``
            such as AdaBins); it is copied, the original is left alone.
        condition: ``day``/``night`` for a daytime-normalised net (see :func:`fixed_normalizer`).
        fold: fold the decoder's upsamplings into its convolutions (:func:`inference_copy`).
    """

    def __init__(self, depth_net: nn.Module, condition: str | None = None,
                 fold: bool = True) -> None:
        super().__init__()
        self.normalization = depth_net.normalizer.mode
        self.condition = condition if self.normalization == "daytime" else None
        net = inference_copy(depth_net, fold)
        net.normalizer = fixed_normalizer(depth_net.normalizer, condition)
        self.net = net
        self.min_depth = float(net.min_depth)
        self.max_depth = float(net.max_depth)
        self.eval()

    def forward(self, image: Tensor) -> Tensor:
        """``[B,3,H,W]`` in [0, 1] -> depth in metres ``[B,1,H,W]``."""
        return self.net.predict_depth(image, ())

    def info(self, input_size: tuple[int, int], source: str = "", fmt: str = "") -> ExportInfo:
        return ExportInfo(tuple(input_size), self.min_depth, self.max_depth, self.normalization,
                          self.condition, source, fmt)


def check_input_size(size: Sequence[int]) -> tuple[int, int]:
    """``(H, W)`` as ints, both multiples of 32 and at least 64, else a ValueError."""
    height, width = (int(v) for v in size)
    if any(n % STRIDE or n < MIN_SIZE for n in (height, width)):
        raise ValueError(f"the network input size must be multiples of {STRIDE} and at least "
                         f"{MIN_SIZE}, got {height}x{width} (HxW)")
    return height, width


def checkpoint_input_size(path: str | Path) -> tuple[int, int] | None:
    """The input size a checkpoint was trained at, when it records one.

    Converted authors' checkpoints store it (``checkpoint["md4all"]["input_size"]``); checkpoints
    of ``md4all.train`` are found through their run's ``config.yaml`` (``dataset.height/width``).
    """
    from md4all.methods.build import read_checkpoint, resolve_checkpoint

    path = resolve_checkpoint(path)
    extra = read_checkpoint(path).get(METADATA_KEY)
    if isinstance(extra, dict) and extra.get("input_size"):
        return check_input_size(extra["input_size"])
    for folder in (path.parent, path.parent.parent):
        config = folder / "config.yaml"
        if config.is_file():
            from omegaconf import OmegaConf

            dataset = OmegaConf.load(config).get("dataset") or {}
            if dataset.get("height") and dataset.get("width"):
                return check_input_size((dataset["height"], dataset["width"]))
    return None


def load_depth_net(checkpoint: str | Path) -> nn.Module:
    """The depth net of a training checkpoint (a .ckpt file or a run folder), in eval mode."""
    from md4all.methods.build import load_module

    try:
        module = load_module(checkpoint)
    except ValueError as error:
        if "CfgNode" in str(error) or "build_config" in str(error):
            raise ExportError(f"{error}\nIf this is one of the authors' released checkpoints, "
                              "convert it first: python -m md4all.convert SRC.ckpt DST.ckpt"
                              ) from error
        raise
    depth_net = getattr(module, "depth_net", None)
    if not isinstance(depth_net, nn.Module) or not all(
            hasattr(depth_net, a) for a in ("predict_depth", "normalizer", "max_depth")):
        raise ExportError(f"{checkpoint} holds no md4all depth net ({type(module).__name__})")
    return depth_net.eval()


def _example(batch: int, size: tuple[int, int], seed: int = 0) -> Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.rand(batch, 3, *size, generator=generator)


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
            model, (_example(1, input_size),), buffer, dynamo=False, opset_version=opset,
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
        traced = torch.jit.trace(_ChannelsLast(model).eval(), (_example(1, input_size),))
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
            program = torch.export.export(model, (_example(2, input_size),),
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


def default_threads() -> int:
    """Intra-op threads for exported models: the same as PyTorch uses (``torch.get_num_threads``,
    i.e. the available cores unless ``OMP_NUM_THREADS`` says otherwise)."""
    return max(1, torch.get_num_threads())


class OnnxRunner:
    """Run an exported ``.onnx`` depth model with onnxruntime.

    Args:
        path: the ``.onnx`` file (with md4all metadata).
        device: ``cpu`` or ``cuda[:N]`` (needs onnxruntime's CUDA provider).
        threads: intra-op threads; default :func:`default_threads`.
    """

    def __init__(self, path: str | Path, device: str = "cpu", threads: int | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError as error:
            raise ExportError("running .onnx models needs the 'export' extra: pip install -e "
                              "'.[export]' (onnx, onnxruntime)") from error
        self.path = Path(path)
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.intra_op_num_threads = threads or default_threads()
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        providers = ["CPUExecutionProvider"]
        if device.startswith("cuda"):
            if "CUDAExecutionProvider" not in ort.get_available_providers():
                raise ExportError("onnxruntime has no CUDA provider here: install "
                                  "onnxruntime-gpu or use --device cpu")
            index = int(device.split(":")[1]) if ":" in device else 0
            providers = [("CUDAExecutionProvider", {"device_id": index}), "CPUExecutionProvider"]
        try:
            self.session = ort.InferenceSession(str(self.path), options, providers=providers)
        except Exception as error:  # noqa: BLE001 - onnxruntime raises its own exception types
            raise ExportError(f"onnxruntime cannot load {self.path}: {error}") from error
        meta = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in meta:
            raise ExportError(f"{self.path} has no md4all metadata: export it with md4all.export")
        self.info = ExportInfo.from_json(meta[METADATA_KEY], str(self.path))

    def __call__(self, images: Tensor) -> Tensor:
        """``[B,3,H,W]`` float32 in [0,1] -> depth (m) ``[B,1,H,W]`` on the CPU."""
        array = images.detach().to("cpu", torch.float32).contiguous().numpy()
        return torch.from_numpy(self.session.run([OUTPUT_NAME], {INPUT_NAME: array})[0])


class TorchScriptRunner:
    """Run an exported TorchScript depth model.

    Args:
        path: the TorchScript file (with md4all metadata).
        device: a torch device string.
        optimize: apply ``torch.jit.optimize_for_inference`` (CPU only; off by default: on the
            channels_last export it measured slower).
    """

    def __init__(self, path: str | Path, device: str = "cpu", optimize: bool = False) -> None:
        self.path = Path(path)
        self.device = torch.device(device)
        extra = {METADATA_KEY: ""}
        try:
            module = torch.jit.load(str(self.path), map_location=self.device, _extra_files=extra)
        except Exception as error:  # noqa: BLE001 - TorchScript raises RuntimeError subclasses
            raise ExportError(f"cannot load {self.path} as TorchScript: {error}") from error
        if not extra[METADATA_KEY]:
            raise ExportError(f"{self.path} has no md4all metadata: export it with md4all.export")
        self.info = ExportInfo.from_json(extra[METADATA_KEY], str(self.path))
        module.eval()
        if optimize and self.device.type == "cpu":
            module = torch.jit.optimize_for_inference(module)
        self.module = module

    def __call__(self, images: Tensor) -> Tensor:
        """``[B,3,H,W]`` float32 in [0,1] -> depth (m) ``[B,1,H,W]`` on the model's device."""
        with torch.inference_mode():
            return self.module(images.to(self.device, torch.float32))


class AotiRunner:
    """Run an exported AOTInductor package (``.pt2``) on the CPU.

    Args:
        path: the ``.pt2`` file (with md4all metadata).
        device: ``cpu`` (the package is compiled for the CPU).
    """

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        from torch._inductor import aoti_load_package

        self.path = Path(path)
        if torch.device(device).type != "cpu":
            raise ExportError(f"{self.path} is compiled for the CPU; use --device cpu, or the "
                              "onnx / torchscript format on a GPU")
        try:
            self.model = aoti_load_package(str(self.path))
            meta = self.model.get_metadata()
        except Exception as error:  # noqa: BLE001 - the loader raises RuntimeError and others
            raise ExportError(f"cannot load {self.path} as an AOTInductor package: "
                              f"{error}") from error
        if METADATA_KEY not in meta:
            raise ExportError(f"{self.path} has no md4all metadata: export it with md4all.export")
        self.info = ExportInfo.from_json(meta[METADATA_KEY], str(self.path))

    def __call__(self, images: Tensor) -> Tensor:
        """``[B,3,H,W]`` float32 in [0,1] -> depth (m) ``[B,1,H,W]`` on the CPU."""
        with torch.inference_mode():
            return self.model(images.detach().to("cpu", torch.float32).contiguous())


def load_exported(path: str | Path, device: str = "cpu", threads: int | None = None
                  ) -> OnnxRunner | TorchScriptRunner | AotiRunner:
    """An :class:`OnnxRunner` for ``.onnx``, an :class:`AotiRunner` for ``.pt2`` files, else a
    :class:`TorchScriptRunner`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"exported model not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".onnx":
        return OnnxRunner(path, device, threads)
    if suffix == AOTI_SUFFIX:
        return AotiRunner(path, device)
    return TorchScriptRunner(path, device)


def parity_error(reference: Callable[[Tensor], Tensor], exported: Callable[[Tensor], Tensor],
                 images: Tensor) -> float:
    """Largest absolute depth difference (metres) between two models on ``images [B,3,H,W]``."""
    with torch.inference_mode():
        expected = reference(images).float().cpu()
        actual = exported(images).float().cpu()
    if actual.shape != expected.shape:
        raise ExportError(f"exported model returns {list(actual.shape)}, PyTorch "
                          f"{list(expected.shape)}")
    return float((actual - expected).abs().max())


@dataclass
class ExportResult:
    """What :func:`export` wrote and how close it is to PyTorch."""

    path: Path
    info: ExportInfo
    max_abs_error: float  # metres, on ``parity_images`` random images
    parity_images: int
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
           overwrite: bool = False, parity_batch: int = 2) -> ExportResult:
    """Export the depth net of ``checkpoint`` to ``out`` and check it against PyTorch.

    Args:
        checkpoint: a training checkpoint (.ckpt) or run folder.
        fmt: ``onnx``, ``torchscript`` or ``aoti``.
        out: the file to write (never overwritten unless ``overwrite``).
        condition: ``day``/``night`` for a daytime-normalised net.
        input_size: ``(H, W)``; default: the checkpoint's training size, else 320x576.
        opset: ONNX opset.
        parity_batch: random images the parity check runs (also checks the dynamic batch).

    Raises:
        FileExistsError: ``out`` exists and ``overwrite`` is False.
        ExportError: the format, condition or exported model is unusable.
    """
    if fmt not in FORMATS:
        raise ExportError(f"format must be one of {FORMATS}, got {fmt!r}")
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; refusing to overwrite (pass --overwrite)")
    size = _resolve_size(checkpoint, input_size)
    depth_net = load_depth_net(checkpoint)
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
    error = parity_error(reference, runner, _example(parity_batch, size, seed=1))
    return ExportResult(out, info, error, parity_batch)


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


def _exported_runner(model: DeployedDepthNet, fmt: str, size: tuple[int, int], folder: Path,
                     threads: int) -> Callable[[Tensor], Tensor]:
    info = model.info(size, source="export_latency", fmt=fmt)
    path = write_bytes_atomic(folder / f"depth{SUFFIXES[fmt]}", serialize(model, fmt, size, info))
    return load_exported(path, threads=threads)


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
    by matmul peak samples (:func:`md4all.bench.side_by_side`), so that load changes on a shared
    machine hit every backend and the peak alike; times are medians over ``repeats``, fractions
    the medians of each call's GFLOP/s over its bracketing peak. Eager is
    ``depth_net(image, conditions)`` under ``torch.inference_mode`` (as ``md4all.bench``).

    Args:
        depth_net: the network (any normalisation; daytime uses ``condition``).
        height, width, batch: the input ``[batch,3,height,width]``.
        formats: exported formats to time.
        threads: intra-op threads of onnxruntime; default PyTorch's (``torch.get_num_threads``).
        peak_gflops: a fixed matmul peak for the ``*_of_peak`` fractions (tests); default the
            bracketing samples.

    Returns:
        ``{"eager_ms", "<fmt>_ms" (medians), "eager_best_ms", "<fmt>_best_ms" (fastest call),
        "<fmt>_speedup" (eager / exported, medians), "<fmt>_best_speedup" (fastest calls),
        "<fmt>_max_abs_error" (metres, against the network as trained), "eager_gflop",
        "<fmt>_gflop" (the FLOPs each runs; lower where the decoder is folded), "peak_gflops"
        (median sample), "eager_of_peak", "<fmt>_of_peak" (of its own FLOPs), "threads",
        "size", "batch"}``.
    """
    from md4all.bench import PeakSampler, count_flops, fraction_of_peak, side_by_side

    size = check_input_size((height, width))
    threads = threads or default_threads()
    depth_net = depth_net.eval()
    models = {fmt: deployed_model(depth_net, fmt, condition) for fmt in formats}
    image = _example(batch, size, seed=2)
    conditions = [condition] * batch
    reference = DeployedDepthNet(depth_net, condition, fold=False)
    with torch.inference_mode():
        flops = {"eager": count_flops(lambda: depth_net(image, conditions))}
        flops.update({fmt: count_flops(lambda m=m: m(image)) for fmt, m in models.items()})
    with tempfile.TemporaryDirectory(prefix="md4all-export-") as folder:
        runners = {fmt: _exported_runner(m, fmt, size, Path(folder), threads)
                   for fmt, m in models.items()}
        result: dict[str, Any] = {"size": list(size), "batch": batch, "threads": threads}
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
        f"{result['threads']} threads, median matmul peak {result['peak_gflops']:.0f} GFLOP/s; "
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
                     f"{gflop / ms * 1e3:.1f} | {100 * result[f'{name}_of_peak']:.0f} % "
                     f"| {error} |")
    return "\n".join(lines)


@entry_point("md4all.export")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m md4all.export",
        description="Export the depth net of a checkpoint to ONNX, TorchScript or an "
                    "AOTInductor package: image "
                    "[B,3,H,W] RGB in [0,1] -> depth [B,1,H,W] in metres.")
    parser.add_argument("checkpoint", help="training checkpoint (.ckpt) or run folder")
    parser.add_argument("--format", choices=FORMATS, required=True)
    parser.add_argument("--out", required=True, type=Path, help="file to write (.onnx / .pt / .pt2)")
    parser.add_argument("--condition", choices=CONDITIONS, default=None,
                        help="statistics of a time-dependent (daytime) normalisation")
    parser.add_argument("--height", type=int, default=None,
                        help="input height (default: the checkpoint's training size, else 320)")
    parser.add_argument("--width", type=int, default=None,
                        help="input width (default: the checkpoint's training size, else 576)")
    parser.add_argument("--opset", type=int, default=DEFAULT_OPSET)
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if (args.height is None) != (args.width is None):
        parser.error("give both --height and --width, or neither")
    size = None if args.height is None else (args.height, args.width)
    result = export(args.checkpoint, args.format, args.out, condition=args.condition,
                    input_size=size, opset=args.opset, overwrite=args.overwrite)
    height, width = result.info.input_size
    print(f"written: {result.path} ({args.format}, input [B,3,{height},{width}], normalisation "
          f"{result.info.normalization}"
          + (f" for {result.info.condition}" if result.info.condition else "") + ")")
    print(f"max abs error vs PyTorch: {result.max_abs_error:.3e} m "
          f"({result.parity_images} random images)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
