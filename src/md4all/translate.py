"""Batch translation entry point: every easy training frame of a dataset, translated::

    python -m md4all.translate dataset=nuscenes translate.checkpoint=outputs/translation/<run>
    python -m md4all.translate dataset=nuscenes \\
        translate.checkpoint=checkpoints/forkgan_nuscenes_day_rain      # the authors' weights
    python -m md4all.translate dataset=robotcar translate.checkpoint=<cyclegan run> \\
        translate.name=night-cyclegan                                   # the GAN-table rows
    python -m md4all.translate dataset=synthetic translator=image_night translate.name=night-image

Composes ``conf/translate.yaml``. The frames are those of the dataset config's training split
(``translate.split``) with condition ``translate.source_condition`` (day-clear), resized as the
reader resizes them (nuScenes 1600x900 -> 576x320; RobotCar 1280x960 -> bonnet crop 1280x768 ->
544x320), written to ``<dataroot>/translated/<name>/<relative path>``, which is where
``mixing=...`` reads them. ``translator=forkgan|cyclegan`` (GANs, ``translate.checkpoint``
required) or ``translator=image_night|image_rain`` (image space, no checkpoint). See
:mod:`md4all.translation.batch` for resuming, atomic writes and the manifest.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from md4all.cli import hydra_entry_point
from md4all.runs import resolve_device
from md4all.translation.batch import prepared_split, translate_split
from md4all.translation.translators import (
    GENERATOR_KEYS,
    GeneratorTranslator,
    Translator,
    load_generator,
)

log = logging.getLogger(__name__)


def build_translator(translator: DictConfig, options: DictConfig) -> Translator:
    """The translator of a ``translator`` config (``kind`` gan or image) and ``translate`` options.

    Raises:
        ValueError: a GAN translator without ``translate.checkpoint``, or an unknown kind.
    """
    kind = translator.get("kind")
    if kind == "image":
        if options.get("checkpoint"):
            log.warning("translate.checkpoint is ignored by image-space translators")
        return instantiate(translator.transform)
    if kind != "gan":
        raise ValueError(f"translator.kind must be 'gan' or 'image', got {kind!r}")
    if not options.get("checkpoint"):
        raise ValueError(
            "GAN translators need translate.checkpoint=<md4all.translation.train run folder, .ckpt"
            " or exported .pt, or the authors' ForkGAN folder / <name>_net_G_A.pth>; or choose "
            "translator=image_night / image_rain for GAN-free translations")
    module = translator.get("module") or {}
    architecture = {k: module[k] for k in GENERATOR_KEYS if k in module}
    generator, source, target = load_generator(options.checkpoint, options.direction, architecture)
    if source["format"] != "authors" and architecture.get("architecture") not in (
            None, source["architecture"].get("architecture")):
        log.info("the checkpoint holds a %s generator; using it (translator=%s describes "
                 "another)", source["architecture"]["architecture"], architecture["architecture"])
    return GeneratorTranslator(generator, source, target=target, noise=bool(options.noise),
                               amp=bool(options.amp))


@contextmanager
def deterministic_mode(enabled: bool) -> Iterator[None]:
    """Within the block: deterministic kernels and no cuDNN autotuning (restored afterwards)."""
    saved = (torch.are_deterministic_algorithms_enabled(),
             torch.is_deterministic_algorithms_warn_only_enabled(),
             torch.backends.cudnn.benchmark, torch.backends.cudnn.deterministic,
             os.environ.get("CUBLAS_WORKSPACE_CONFIG"))
    if enabled:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark, torch.backends.cudnn.deterministic = False, True
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(saved[0], warn_only=saved[1])
        torch.backends.cudnn.benchmark, torch.backends.cudnn.deterministic = saved[2:4]
        if saved[4] is None:
            os.environ.pop("CUBLAS_WORKSPACE_CONFIG", None)


def translate(cfg: DictConfig) -> dict[str, Any]:
    """Translate the configured dataset split; returns the manifest."""
    options = cfg.translate
    with deterministic_mode(bool(options.deterministic)):
        return _translate(cfg, options)


def _translate(cfg: DictConfig, options: DictConfig) -> dict[str, Any]:
    """:func:`translate` inside its deterministic-mode block."""
    translator = build_translator(cfg.translator, options)
    name = options.name or translator.target
    if not name:
        raise ValueError("this generator does not record which condition it produces: name the "
                         "output folder with translate.name=night (or rain, ...)")
    factory = prepared_split(cfg, options.split, "translate.split")
    info = {"name": cfg.dataset.name, "split": options.split,
            "config": OmegaConf.to_container(cfg.data[options.split], resolve=True)}
    manifest = translate_split(
        factory, translator, name, int(cfg.dataset.height), int(cfg.dataset.width),
        frames=options.frames, source_condition=options.source_condition,
        batch_size=int(options.batch_size), num_workers=int(options.num_workers),
        device=resolve_device(str(options.device), "translate.device"), seed=int(cfg.seed),
        interpolation=options.interpolation, jpeg_quality=int(options.jpeg_quality),
        overwrite=bool(options.overwrite), limit=options.limit, dataset_info=info,
        progress=bool(options.progress))
    log.info("translated/%s: %d files (%d written now)", name, manifest["counts"]["files"],
             manifest["counts"]["written"])
    return manifest


@hydra_entry_point("md4all.translate", "translate")
def main(cfg: DictConfig) -> None:
    """Hydra entry point."""
    translate(cfg)


if __name__ == "__main__":
    sys.exit(main())
