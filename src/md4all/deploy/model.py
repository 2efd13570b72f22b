"""The deployed depth model: a trained depth net with its normalisation fixed, ready to export.

:class:`DeployedDepthNet` takes an RGB image batch ``[B,3,H,W]`` float32 in [0, 1] and returns
depth in metres ``[B,1,H,W]`` (scale 0). The input normalisation is part of it: a
time-dependent ("daytime") net is deployed for one condition (:func:`fixed_normalizer`). With
``fold`` the decoder's nearest upsamplings are folded into transposed convolutions
(:func:`inference_copy`). :class:`ExportInfo` is what every exported file says about its model;
:func:`load_depth_net` and :func:`checkpoint_input_size` read a training checkpoint.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from md4all.models.depth_decoder import DepthDecoder, FoldedDepthDecoder
from md4all.models.depth_net import MIN_SIZE, STRIDE
from md4all.models.normalization import InputNormalizer
from md4all.ops import ReflectionPad1

CONDITIONS = ("day", "night")
DEFAULT_SIZE = (320, 576)  # nuScenes network input (H, W), spec §5.1
METADATA_KEY = "md4all"  # ONNX metadata_props key / TorchScript extra file name (JSON)
INPUT_NAME, OUTPUT_NAME = "image", "depth"  # the exported graph's input and output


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
    """The depth net (``DepthMethod.depth_net``) of a training checkpoint (a .ckpt file or a run
    folder), in eval mode.

    Raises:
        ExportError: an authors' checkpoint (convert it first), or no :class:`DepthMethod`.
    """
    from md4all.methods.base import DepthMethod
    from md4all.methods.build import load_module

    try:
        module = load_module(checkpoint)
    except ValueError as error:
        if "CfgNode" in str(error) or "build_config" in str(error):
            raise ExportError(f"{error}\nIf this is one of the authors' released checkpoints, "
                              "convert it first: python -m md4all.convert SRC.ckpt DST.ckpt"
                              ) from error
        raise
    if not isinstance(module, DepthMethod):
        raise ExportError(f"{checkpoint} holds no md4all depth method ({type(module).__name__})")
    return module.depth_net.eval()


def example_images(batch: int, size: tuple[int, int], seed: int = 0) -> Tensor:
    """Random images ``[batch,3,H,W]`` in [0, 1] from ``seed`` (tracing and parity checks)."""
    generator = torch.Generator().manual_seed(seed)
    return torch.rand(batch, 3, *size, generator=generator)
