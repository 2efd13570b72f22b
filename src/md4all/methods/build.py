"""Build a method's LightningModule from (model, method) configs, and rebuild it from a checkpoint."""

from __future__ import annotations

import copy
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn

log = logging.getLogger(__name__)


def _plain(config: DictConfig | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(config, DictConfig):
        return OmegaConf.to_container(config, resolve=True)  # type: ignore[return-value]
    return copy.deepcopy(dict(config))


def build_module(model: DictConfig | Mapping[str, Any], method: DictConfig | Mapping[str, Any],
                 **method_overrides: Any) -> L.LightningModule:
    """Instantiate the networks of ``model`` and the LightningModule of ``method``.

    The resolved configs are stored in the module's hyper-parameters (``build_config``) so a
    checkpoint alone is enough to rebuild it (:func:`load_module`).
    """
    model_cfg, method_cfg = _plain(model), _plain(method)
    method_cfg.update(method_overrides)
    # Depth net first (the random initialisation order); a model without a pose net
    # (model=adabins for method=supervised) passes only its depth net.
    nets = {"depth_net": instantiate(model_cfg["depth_net"])}
    if "pose_net" in model_cfg:
        nets["pose_net"] = instantiate(model_cfg["pose_net"])
    return instantiate(
        method_cfg,
        **nets,
        # JSON text, so Hydra does not instantiate it and checkpoints stay weights_only-safe.
        build_config=json.dumps({"model": model_cfg, "method": method_cfg}),
        _recursive_=True,
    )


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint file safely (no pickled code is executed)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - re-raised with the file named
        raise ValueError(f"{path} is not a loadable md4all checkpoint: {error}") from error


_SELF_SUPERVISED = "md4all.methods.self_supervised.SelfSupervised"
_DISTILLATION = "md4all.methods.distillation.DayDistillation"
_SUPERVISED = "md4all.methods.supervised.Supervised"
#: Arguments that the build_config of checkpoints written by earlier versions holds and that the
#: objects no longer take, by ``_target_`` (of the method or of a config nested in it).
#: :func:`load_module` drops them. ``sample_images_per_condition`` is now the sample-pictures
#: callback's ``callbacks.samples.images_per_condition``; Supervised's ``pose_temporal_ordering``
#: and OneCycle's ``step_size`` came from the synthetic preset's self-supervised keys.
RETIRED_KEYS: dict[str, tuple[str, ...]] = {
    _SELF_SUPERVISED: ("sample_images_per_condition",),
    _DISTILLATION: ("sample_images_per_condition",),
    _SUPERVISED: ("sample_images_per_condition", "pose_temporal_ordering"),
    "md4all.methods.supervised.one_cycle": ("step_size",),
}


def drop_retired_keys(config: Any) -> Any:
    """Remove :data:`RETIRED_KEYS` from every ``_target_`` node of a plain config, in place."""
    if isinstance(config, dict):
        for key in RETIRED_KEYS.get(config.get("_target_"), ()):
            config.pop(key, None)
        for value in config.values():
            drop_retired_keys(value)
    elif isinstance(config, list):
        for value in config:
            drop_retired_keys(value)
    return config


#: Which checkpoint of a run folder: its ``last.ckpt`` (the authors' teacher, spec §9; the end
#: of training) or the best by ``method.monitor`` (chosen on the val split, which the nuScenes
#: tables also report: optimistic there).
CHECKPOINT_CHOICES = ("last", "best")


def resolve_checkpoint(path: str | Path, which: str = "last") -> Path:
    """A checkpoint file from a file, a run folder or its ``checkpoints/`` folder.

    For a folder, ``which="last"`` gives ``last.ckpt``; ``which="best"`` the best checkpoint
    recorded by the ModelCheckpoint callback in ``last.ckpt`` (``last.ckpt`` if none is recorded).
    A file is returned as it is.

    Raises:
        ValueError: ``which`` is not one of :data:`CHECKPOINT_CHOICES`.
        FileNotFoundError: no file and no ``last.ckpt`` in the folder.
    """
    if which not in CHECKPOINT_CHOICES:
        raise ValueError(f"checkpoint choice must be one of {CHECKPOINT_CHOICES}, got {which!r}")
    path = Path(path)
    if path.is_file():
        return path
    folder = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    last = folder / "last.ckpt"
    if not last.is_file():
        raise FileNotFoundError(f"no checkpoint at {path} (expected a .ckpt file or a run folder "
                                f"holding checkpoints/last.ckpt)")
    if which == "last":
        return last
    for key, state in read_checkpoint(last).get("callbacks", {}).items():
        if key.startswith("ModelCheckpoint") and state.get("best_model_path"):
            best = Path(state["best_model_path"])
            best = best if best.is_file() else folder / best.name
            if best.is_file():
                return best
    return last


def load_module(path: str | Path, which: str = "last", **method_overrides: Any
                ) -> L.LightningModule:
    """Rebuild the LightningModule stored in a checkpoint written by ``md4all.train``.

    ``path`` is a file or a run folder (``which``: see :func:`resolve_checkpoint`). ImageNet
    initialisation is skipped (the checkpoint holds the trained weights); arguments that older
    versions stored and the methods no longer take are dropped (:data:`RETIRED_KEYS`).
    """
    path = resolve_checkpoint(path, which)
    checkpoint = read_checkpoint(path)
    build = checkpoint.get("hyper_parameters", {}).get("build_config")
    if not isinstance(build, str):
        raise ValueError(
            f"{path} has no md4all build_config in its hyper_parameters: was it written by "
            "md4all.train? (authors' checkpoints: convert them first)"
        )
    build = json.loads(build)
    drop_retired_keys(build["method"])
    model_cfg = build["model"]
    for net in ("depth_net", "pose_net"):
        if net in model_cfg:
            model_cfg[net]["encoder"]["weights"] = None
    module = build_module(model_cfg, build["method"], **method_overrides)
    module.load_state_dict(checkpoint["state_dict"], strict=True)
    return module


def pose_net_of(module: nn.Module, pose_checkpoint: str | Path | None = None,
                key: str = "pose_checkpoint") -> nn.Module:
    """The pose net for temporal fusion (:mod:`md4all.temporal`), in eval mode:
    ``pose_checkpoint``'s, else ``module``'s own, else its DD teacher's (a DD student has none).

    Raises:
        ValueError: none of them has a pose net (the message names ``key``, the option that
            sets ``pose_checkpoint``).
    """
    sources = [pose_checkpoint] if pose_checkpoint else []
    if not sources and getattr(module, "pose_net", None) is not None:
        return module.pose_net.eval()
    if not sources and getattr(module, "teacher_path", None):
        sources = [module.teacher_path]
    for source in sources:
        pose_net = getattr(load_module(source), "pose_net", None)
        if pose_net is not None:
            log.info("temporal fusion: the pose net of %s", source)
            return pose_net.eval()
    raise ValueError("temporal fusion needs a pose net: the checkpoint has none"
                     + (f" and neither has {sources[0]}" if sources else "")
                     + f"; set {key}=<a baseline/AD run folder or .ckpt>")
