"""Convert the authors' released checkpoints: ``python -m md4all.convert SRC.ckpt DST.ckpt``.

The authors' files (md4allDDa_nuscenes.ckpt, baseline_robotcar.ckpt, ...) are Lightning 1.9
checkpoints of their ``Md4All`` module (spec §11.1): weights under ``depth_model.*``,
``pose_model.*`` (and, for DD, the teacher under ``loss.supervised_loss.teacher_net.*``), and
their yacs ``CfgNode`` config pickled in ``hyper_parameters["cfg"]``.

The config is read without running any pickled code: first with ``torch.load(weights_only=True)``
where the yacs/fvcore ``CfgNode`` classes are allow-listed as a stand-in that builds a plain
mapping; if the file references other classes or functions, a restricted unpickler is used that
loads tensors and plain containers and replaces every other pickled global by an inert
placeholder (nothing is imported or called).

The output is an md4all checkpoint: our key names (``depth_net.*``, ``pose_net.*``), the
``build_config`` that :func:`md4all.methods.build.load_module` rebuilds the networks from
(ResNet depth, depth range, normalisation and pose settings taken from their config), and
``checkpoint["md4all"]`` with the training input size and where it came from. So

    python -m md4all.evaluate checkpoint=DST profile=official dataset=nuscenes

evaluates it, and ``md4all.predict`` / ``md4all.deploy.export`` accept it. The DD teacher and the
DD pose net (which gets no gradient in their code) are dropped and listed.
"""

from __future__ import annotations

import _compat_pickle
import argparse
import codecs
import io
import json
import logging
import pickle
import re
import sys
import types
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from md4all.cli import entry_point
from md4all.io import write_bytes_atomic
from md4all.models.weights import load_matching

log = logging.getLogger(__name__)

# Where the authors' config class can live in a pickle (their subclass and its bases).
CONFIG_CLASSES = (
    "config.config.CfgNode",
    "fvcore.common.config.CfgNode",
    "yacs.config.CfgNode",
    "detectron2.config.config.CfgNode",
)
KEY_RENAMES = (("depth_model.", "depth_net."), ("pose_model.", "pose_net."))
TEACHER_PREFIX = "loss.supervised_loss.teacher_net."
METHODS = ("auto", "baseline", "md2", "dd")
NORMALIZATION_MODES = {"dataset": "dataset", "daytime": "daytime", "image": "batch"}
ROTATION_MODES = {"euler": "euler", "rodrigues": "axisangle", "axisangle": "axisangle"}
_RESNET_CHANNELS = {18: [64, 64, 128, 256, 512], 34: [64, 64, 128, 256, 512],
                    50: [64, 256, 512, 1024, 2048]}


class ConversionError(ValueError):
    """The source is not an authors' checkpoint that can be converted."""


# --------------------------------------------------------------------------- safe loading
class _ConfigNodeStandIn:
    """Allow-listed for ``weights_only`` loading under the CfgNode names: builds an OrderedDict
    (the safe unpickler fills it and keeps yacs' flags in its ``__dict__``)."""

    def __new__(cls, *args: Any, **kwargs: Any) -> OrderedDict:  # type: ignore[misc]
        return OrderedDict()


class _ConfigNode(dict):
    """The restricted unpickler's CfgNode: a plain dict; yacs' flags (state) are dropped."""

    def __setstate__(self, state: Any) -> None:
        pass


class _Opaque(dict):
    """Inert placeholder for a pickled class or function outside the allow-list.

    "Calling" or instantiating it only records the arguments; nothing of the original runs.
    """

    pickled_name = "?"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__()
        self.pickled_args = args

    def __setstate__(self, state: Any) -> None:
        self.pickled_state = state

    def append(self, item: Any) -> None:
        self.setdefault("__items__", []).append(item)

    def extend(self, items: Any) -> None:
        for item in items:
            self.append(item)

    def __repr__(self) -> str:
        return f"<not loaded: {self.pickled_name}>"


def _allowed_globals() -> dict[str, Any]:
    """The globals the restricted unpickler resolves to real objects (tensor rebuilding)."""
    allowed: dict[str, Any] = {
        "collections.OrderedDict": OrderedDict,
        "torch._utils._rebuild_tensor": torch._utils._rebuild_tensor,
        "torch._utils._rebuild_tensor_v2": torch._utils._rebuild_tensor_v2,
        "torch._utils._rebuild_parameter": torch._utils._rebuild_parameter,
        "torch._utils._rebuild_parameter_with_state": torch._utils._rebuild_parameter_with_state,
        "torch.Size": torch.Size,
        "torch.device": torch.device,
        "builtins.set": set,
        "builtins.frozenset": frozenset,
        "builtins.complex": complex,
        "builtins.bytearray": bytearray,
        "_codecs.encode": codecs.encode,
    }
    for name in dir(torch):
        value = getattr(torch, name, None)
        if isinstance(value, torch.dtype):
            allowed[f"torch.{name}"] = value
    return allowed


class _RestrictedUnpickler(pickle.Unpickler):
    """Resolves only :func:`_allowed_globals`; CfgNode -> dict; anything else -> ``_Opaque``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.allowed = _allowed_globals()
        self.placeholders: dict[str, type] = {}

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _compat_pickle.NAME_MAPPING:
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        elif module in _compat_pickle.IMPORT_MAPPING:
            module = _compat_pickle.IMPORT_MAPPING[module]
        full = f"{module}.{name}"
        if full in CONFIG_CLASSES:
            return _ConfigNode
        if full in self.allowed:
            return self.allowed[full]
        if full not in self.placeholders:
            self.placeholders[full] = type(f"Opaque[{full}]", (_Opaque,), {"pickled_name": full})
        return self.placeholders[full]


_RESTRICTED_PICKLE = types.ModuleType("md4all_restricted_pickle")
_RESTRICTED_PICKLE.Unpickler = _RestrictedUnpickler  # type: ignore[attr-defined]
def _restricted_load(file: Any, **kwargs: Any) -> Any:
    return _RestrictedUnpickler(file, **kwargs).load()


_RESTRICTED_PICKLE.load = _restricted_load  # type: ignore[attr-defined]
_RESTRICTED_PICKLE.UnpicklingError = pickle.UnpicklingError  # type: ignore[attr-defined]


def plain(obj: Any) -> Any:
    """Config-like objects as JSON-able Python: mappings -> dict, sequences/sets -> list,
    placeholders -> ``"<not loaded: NAME>"``, small tensors -> lists."""
    if isinstance(obj, _Opaque):
        return repr(obj)
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (set, frozenset)):
        return sorted((plain(v) for v in obj), key=repr)
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, torch.Tensor):
        return obj.tolist() if obj.numel() <= 16 else f"<tensor {list(obj.shape)}>"
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    return repr(obj)


def read_authors_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load an authors' checkpoint without executing pickled code (see the module docstring).

    Returns:
        The checkpoint dict; ``hyper_parameters["cfg"]`` is a plain nested dict.

    Raises:
        FileNotFoundError: no such file.
        ConversionError: the file is not a readable torch checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    stand_ins = [(_ConfigNodeStandIn, name) for name in CONFIG_CLASSES]
    try:
        with torch.serialization.safe_globals(stand_ins):
            checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        log.info("%s references globals outside torch's weights-only allow-list (%s); reading "
                 "it with the restricted unpickler (placeholders, nothing is executed)",
                 path, str(error).splitlines()[0])
        try:
            checkpoint = torch.load(path, map_location="cpu", weights_only=False,
                                    pickle_module=_RESTRICTED_PICKLE)
        except Exception as inner:  # noqa: BLE001 - re-raised with the file named
            raise ConversionError(f"{path} cannot be read as a checkpoint: {inner}") from inner
    except Exception as error:  # noqa: BLE001 - re-raised with the file named
        raise ConversionError(f"{path} cannot be read as a checkpoint: {error}") from error
    if not isinstance(checkpoint, Mapping):
        raise ConversionError(f"{path} holds a {type(checkpoint).__name__}, expected a "
                              "Lightning checkpoint dict")
    checkpoint = dict(checkpoint)
    hyper = checkpoint.get("hyper_parameters")
    if isinstance(hyper, Mapping):
        checkpoint["hyper_parameters"] = {k: plain(v) if k == "cfg" else v
                                          for k, v in hyper.items()}
    return checkpoint


# --------------------------------------------------------------------------- their config
def _get(cfg: Mapping[str, Any], dotted: str, default: Any) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return default
        node = node[part]
    return node


def _resnet_layers(version: str, key: str) -> int:
    match = re.fullmatch(r"resnet-?(\d+)", str(version).strip().lower())
    if not match or int(match.group(1)) not in _RESNET_CHANNELS:
        raise ConversionError(f"{key}={version!r}: expected resnet-18, resnet-34 or resnet-50")
    return int(match.group(1))


def normalizer_config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Our ``InputNormalizer`` arguments from their ``DATASET.AUGMENTATION.NORMALIZE`` (§5.6)."""
    base = "DATASET.AUGMENTATION.NORMALIZE"
    mode = str(_get(cfg, f"{base}.MODE", "Dataset"))
    if mode.lower() not in NORMALIZATION_MODES:
        raise ConversionError(f"{base}.MODE={mode!r}: expected Dataset, Daytime or Image")

    def stats(key: str, mean: float, std: float) -> list:
        return [_get(cfg, f"{base}.{key}.MEAN", mean), _get(cfg, f"{base}.{key}.STD", std)]

    return {
        "_target_": "md4all.models.normalization.InputNormalizer",
        "mode": NORMALIZATION_MODES[mode.lower()],
        "dataset_stats": stats("DATASET", 0.45, 0.225),
        "day_stats": stats("DAYTIME.DAY", 0.4130, 0.2093),
        "night_stats": stats("DAYTIME.NIGHT", 0.1652, 0.1728),
    }


def infer_method(cfg: Mapping[str, Any], state_dict: Mapping[str, Any]) -> str:
    """``dd`` (distillation weight > 0 or teacher weights), ``md2`` (no velocity), else
    ``baseline``."""
    if float(_get(cfg, "LOSS.SUPERVISED.WEIGHT", 0.0) or 0.0) > 0 or any(
            k.startswith(TEACHER_PREFIX) for k in state_dict):
        return "dd"
    if float(_get(cfg, "LOSS.VELOCITY_WEIGHT", 0.02) or 0.0) == 0:
        return "md2"
    return "baseline"


def _set(tree: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``tree[a][b]... = value`` where the path exists (our configs may lack a key)."""
    *parents, last = dotted.split(".")
    node = tree
    for part in parents:
        node = node.get(part)
        if not isinstance(node, dict):
            return
    if last in node:
        node[last] = value


def build_configs(cfg: Mapping[str, Any], method: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Our resolved ``(model, method)`` configs for a checkpoint trained with their ``cfg``.

    Our ``conf/`` is composed (``method``, their dataset, ``profile=official``) and the
    architecture, depth range, normalisation, pose and optimisation settings are set from
    ``cfg``.
    """
    from hydra import compose, initialize_config_dir

    from md4all.config import conf_dir

    dataset = str(_get(cfg, "DATASET.NAME", "nuscenes")).lower()
    if dataset not in ("nuscenes", "robotcar"):
        log.warning("DATASET.NAME=%r: composing with dataset=nuscenes", dataset)
        dataset = "nuscenes"
    overrides = [f"dataset={dataset}", f"method={method}", "model=resnet18", "profile=official",
                 "paths.root_dir=.", "paths.run_dir=."]
    if method == "dd":
        overrides.append("teacher=null")
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        composed = compose("train", overrides=overrides)
    model = OmegaConf.to_container(composed.model, resolve=True)
    method_cfg = OmegaConf.to_container(composed.method, resolve=True)
    assert isinstance(model, dict) and isinstance(method_cfg, dict)

    depth_layers = _resnet_layers(_get(cfg, "MODEL.DEPTH.ENCODER.VERSION", "resnet-18"),
                                  "MODEL.DEPTH.ENCODER.VERSION")
    pose_layers = _resnet_layers(_get(cfg, "MODEL.POSE.ENCODER.VERSION", "resnet-18"),
                                 "MODEL.POSE.ENCODER.VERSION")
    rotation = str(_get(cfg, "MODEL.POSE.ROTATION_MODE", "euler")).lower()
    if rotation not in ROTATION_MODES:
        raise ConversionError(f"MODEL.POSE.ROTATION_MODE={rotation!r}: expected euler or "
                              "rodrigues")
    normalizer = normalizer_config(cfg)
    min_depth = float(_get(cfg, "MODEL.DEPTH.MIN_DEPTH", 0.1))
    max_depth = float(_get(cfg, "MODEL.DEPTH.MAX_DEPTH", 80.0))
    for net, layers in (("depth_net", depth_layers), ("pose_net", pose_layers)):
        _set(model, f"{net}.encoder.num_layers", layers)
        _set(model, f"{net}.encoder.stage_widths", [64, 64, 128, 256, 512])
        _set(model, f"{net}.encoder.blocks_per_stage", None)
        _set(model, f"{net}.encoder.weights", None)
        _set(model, f"{net}.decoder.num_ch_enc", _RESNET_CHANNELS[layers])
        _set(model, f"{net}.normalizer", dict(normalizer))
    _set(model, "encoder.num_layers", depth_layers)
    _set(model, "normalizer", dict(normalizer))
    for key, value in (("min_depth", min_depth), ("max_depth", max_depth)):
        _set(model, key, value)
        _set(model, f"depth_net.{key}", value)
    _set(model, "depth_net.decoder.disp_bias_init", None)
    _set(model, "pose_net.rotation_mode", ROTATION_MODES[rotation])
    _set(model, "pose.rotation_mode", ROTATION_MODES[rotation])
    _set(model, "pose_net.decoder.num_frames_to_predict_for",
         int(_get(cfg, "MODEL.POSE.DECODER.NUM_FRAMES_TO_PREDICT_FOR", 2)))
    pose = {"rotation_scale": 0.01, "translation_scale": 0.01, "translation_bias": [0.0] * 3}
    for key, value in pose.items():
        _set(model, f"pose_net.decoder.{key}", value)
        _set(model, f"pose.{key}", value)

    settings = {
        "optimizer.lr": _get(cfg, "OPTIMIZER.DEPTH_LR", None),
        "optimizer.weight_decay": _get(cfg, "OPTIMIZER.WEIGHT_DECAY", None),
        "scheduler.step_size": _get(cfg, "OPTIMIZER.STEP_SIZE", None),
        "scheduler.gamma": _get(cfg, "OPTIMIZER.GAMMA", None),
        "flip_probability": _get(cfg, "DATASET.AUGMENTATION.HORIZONTAL_FLIP_PROBABILITY", None),
        "eval_min_depth": _get(cfg, "EVALUATION.DEPTH.MIN_DEPTH", None),
        "eval_max_depth": _get(cfg, "EVALUATION.DEPTH.MAX_DEPTH", None),
    }
    if method != "dd":
        settings.update({
            "pose_temporal_ordering": _get(cfg, "MODEL.POSE.TEMPORAL_ORDERING", None),
            "loss.photometric_weight": _get(cfg, "LOSS.PHOTOMETRIC.WEIGHT", None),
            "loss.smoothness_weight": _get(cfg, "LOSS.SMOOTHNESS_WEIGHT", None),
            "loss.velocity_weight": _get(cfg, "LOSS.VELOCITY_WEIGHT", None),
            "loss.ssim_weight": _get(cfg, "LOSS.PHOTOMETRIC.SSIM.WEIGHT", None),
            "loss.automask": _get(cfg, "LOSS.PHOTOMETRIC.AUTOMASK", None),
            "loss.padding_mode": _get(cfg, "LOSS.PHOTOMETRIC.PADDING_MODE", None),
        })
    for key, value in settings.items():
        if value is not None:
            _set(method_cfg, key, value)
    return model, method_cfg


# --------------------------------------------------------------------------- weights
def convert_state_dict(state_dict: Mapping[str, torch.Tensor], keep_pose: bool
                       ) -> tuple[dict[str, torch.Tensor], dict[str, int]]:
    """Rename their keys to ours; returns ``(state_dict, {dropped prefix: tensor count})``.

    Raises:
        ConversionError: a key outside ``depth_model.``, ``pose_model.`` and the DD teacher.
    """
    converted: dict[str, torch.Tensor] = {}
    dropped: dict[str, int] = {}
    unknown = []
    for key, value in state_dict.items():
        if key.startswith(TEACHER_PREFIX):
            dropped[TEACHER_PREFIX] = dropped.get(TEACHER_PREFIX, 0) + 1
            continue
        for theirs, ours in KEY_RENAMES:
            if key.startswith(theirs):
                if ours == "pose_net." and not keep_pose:
                    dropped[theirs] = dropped.get(theirs, 0) + 1
                else:
                    converted[ours + key[len(theirs):]] = value
                break
        else:
            unknown.append(key)
    if unknown:
        raise ConversionError(f"{len(unknown)} state_dict keys are not the authors' depth_model./"
                              f"pose_model./teacher keys, e.g. {unknown[:5]}")
    if not any(k.startswith("depth_net.") for k in converted):
        raise ConversionError("no depth_model.* weights in the state_dict: not an md4all "
                              "(authors') checkpoint")
    return converted, dropped


def _json_hparams(hparams: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON-able hyper-parameters (plain types only, so ``weights_only`` loading works)."""
    out = {}
    for key, value in hparams.items():
        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
        try:
            json.dumps(value)
        except (TypeError, ValueError):
            continue
        out[key] = value
    return out


def write_checkpoint(module: L.LightningModule, path: str | Path, *,
                     extra: Mapping[str, Any] | None = None, overwrite: bool = False,
                     epoch: int = 0, global_step: int = 0) -> Path:
    """Write an md4all checkpoint (state_dict + ``build_config``) that ``load_module`` reads.

    Args:
        module: a module built by :func:`md4all.methods.build.build_module`.
        extra: stored under ``checkpoint["md4all"]`` (plain JSON-able values).

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
    """
    hparams = _json_hparams(module.hparams)
    if not isinstance(hparams.get("build_config"), str):
        raise ConversionError(f"{type(module).__name__} has no build_config hyper-parameter: "
                              "build it with md4all.methods.build.build_module")
    payload = {
        "epoch": int(epoch),
        "global_step": int(global_step),
        "pytorch-lightning_version": L.__version__,
        "state_dict": module.state_dict(),
        "hyper_parameters": hparams,
        "md4all": json.loads(json.dumps(dict(extra or {}))),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return write_bytes_atomic(path, buffer.getvalue(), overwrite=overwrite)


def convert(src: str | Path, dst: str | Path, method: str = "auto") -> dict[str, Any]:
    """Convert the authors' checkpoint ``src`` into the md4all checkpoint ``dst``.

    Args:
        method: ``auto`` (from their config, :func:`infer_method`) or ``baseline``/``md2``/``dd``.

    Returns:
        A summary: method, normalisation, input size, converted and dropped tensor counts.

    Raises:
        FileExistsError: ``dst`` exists (it is never overwritten).
        ConversionError: ``src`` is not a convertible authors' checkpoint.
    """
    from md4all.methods.build import build_module

    src, dst = Path(src), Path(dst)
    if dst.exists():
        raise FileExistsError(f"{dst} exists; refusing to overwrite it")
    if method not in METHODS:
        raise ConversionError(f"method must be one of {METHODS}, got {method!r}")
    checkpoint = read_authors_checkpoint(src)
    hyper = checkpoint.get("hyper_parameters") or {}
    if isinstance(hyper, Mapping) and isinstance(hyper.get("build_config"), str):
        raise ConversionError(f"{src} is already an md4all checkpoint (it has a build_config)")
    cfg = hyper.get("cfg") if isinstance(hyper, Mapping) else None
    if not isinstance(cfg, dict):
        raise ConversionError(f"{src} has no authors' config in hyper_parameters['cfg'] (their "
                              "Md4All module saves it with save_hyperparameters)")
    state_dict = checkpoint.get("state_dict")
    if not isinstance(state_dict, Mapping):
        raise ConversionError(f"{src} has no state_dict")
    chosen = infer_method(cfg, state_dict) if method == "auto" else method
    model_cfg, method_cfg = build_configs(cfg, chosen)
    module = build_module(model_cfg, method_cfg)
    converted, dropped = convert_state_dict(state_dict, keep_pose=hasattr(module, "pose_net")
                                            and module.pose_net is not None)
    load_matching(module, converted, strict=True, what=f"converted weights of {src}")
    size = [int(_get(cfg, "DATASET.AUGMENTATION.RESIZE.HEIGHT", 320)),
            int(_get(cfg, "DATASET.AUGMENTATION.RESIZE.WIDTH", 576))]
    summary = {
        "method": chosen,
        "normalization": model_cfg["depth_net"]["normalizer"]["mode"],
        "input_size": size,
        "dataset": str(_get(cfg, "DATASET.NAME", "nuscenes")),
        "converted_tensors": len(converted),
        "dropped_tensors": dropped,
    }
    extra = {
        **summary,
        "converted_from": str(src),
        "source_lightning_version": str(checkpoint.get("pytorch-lightning_version", "")),
        "authors_config": json.dumps(cfg, sort_keys=True),
    }
    write_checkpoint(module, dst, extra=extra, epoch=int(checkpoint.get("epoch") or 0),
                     global_step=int(checkpoint.get("global_step") or 0))
    return summary


@entry_point("md4all.convert")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m md4all.convert",
        description="Convert an authors' md4all checkpoint (Lightning 1.9) into an md4all one.")
    parser.add_argument("src", type=Path, help="the authors' .ckpt")
    parser.add_argument("dst", type=Path, help="the md4all .ckpt to write (must not exist)")
    parser.add_argument("--method", choices=METHODS, default="auto",
                        help="method the weights belong to (default: from their config)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    summary = convert(args.src, args.dst, args.method)
    dropped = ", ".join(f"{k}* ({n} tensors)" for k, n in summary["dropped_tensors"].items())
    height, width = summary["input_size"]
    print(f"written: {args.dst} (method {summary['method']}, {summary['normalization']} "
          f"normalisation, trained at {width}x{height}, {summary['converted_tensors']} tensors)")
    if dropped:
        print(f"dropped: {dropped} (not needed to evaluate or deploy the depth net)")
    dataset = summary["dataset"] if summary["dataset"] in ("nuscenes", "robotcar") else "nuscenes"
    print(f"evaluate: python -m md4all.evaluate checkpoint={args.dst} profile=official "
          f"dataset={dataset}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
