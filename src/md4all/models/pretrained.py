"""ImageNet initialisation per encoder family, checked before a run starts.

``conf/weights/imagenet.yaml`` names one public file per family (``weights.<family>``); the
model configs route it to the encoders of that family (``model.encoder.weights``). Real-data
runs take it by default, the synthetic world trains from scratch (``weights=none``). Before any
work, :func:`check_encoder_weights` fetches the file the run uses (torch's hub cache, SHA-256
checked) and checks every local file named for a family against that family's architecture, so
a wrong or corrupt file fails the first minute of a run, not its third day.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from md4all.models.efficientnet import EfficientNet
from md4all.models.resnet import ResNetEncoder
from md4all.models.weights import (
    WeightsError,
    WeightsMismatchError,
    cached_url_path,
    check_fit,
    fetch_url,
    is_url,
    load_state_dict_source,
)


@dataclass(frozen=True)
class EncoderFamily:
    """An encoder architecture and the public ImageNet file it loads (spec §6.3, A.2)."""

    name: str            # the key under ``weights.``
    file_name: str       # the public file (its name carries a SHA-256 prefix)
    build: Callable[[], nn.Module]  # the module the file loads into, strictly
    ignored_prefixes: tuple[str, ...] = ()  # file entries the encoder drops (classifier heads)


FAMILIES: dict[str, EncoderFamily] = {
    family.name: family
    for family in (
        EncoderFamily("resnet18", "resnet18-f37072fd.pth", lambda: ResNetEncoder(18).encoder),
        EncoderFamily("efficientnet_b5_ap", "tf_efficientnet_b5_ap-9e82fae8.pth",
                      EfficientNet, ignored_prefixes=("classifier.",)),
    )
}


def check_family_file(family: str, source: str, key: str) -> None:
    """Check that a local file loads safely and fits ``family``'s encoder (meta device, no copy).

    Raises:
        FileNotFoundError | WeightsError: naming ``key``, the file and what was expected.
    """
    spec = FAMILIES[family]
    try:
        state = load_state_dict_source(source, mmap=True)  # names and shapes only
    except FileNotFoundError as error:
        raise FileNotFoundError(f"{key}={source}: no such weight file") from error
    except WeightsError as error:
        raise WeightsError(f"{key}={source}: {error}") from error
    state = {k: v for k, v in state.items() if not k.startswith(spec.ignored_prefixes)}
    with torch.device("meta"):
        module = spec.build()
    try:
        check_fit(module, state, what=f"{key}={source}")
    except WeightsMismatchError as error:
        raise WeightsMismatchError(
            f"{error} (expected the {family} ImageNet file {spec.file_name})") from error


def fetch_for_run(source: str, key: str) -> Path:
    """Download ``source`` into torch's hub cache before any work (a no-op once it is there).

    Raises:
        WeightsError: one message naming the file, its URL, where to put it and the keys to set.
    """
    try:
        return fetch_url(source)
    except WeightsError as error:
        name = cached_url_path(source).name
        raise WeightsError(
            f"{key}: {error}. Offline? Copy {name} (from {source}) to {cached_url_path(source)}, "
            f"or set {key}=/path/to/{name}; {key}=null trains from scratch"
        ) from error


def check_encoder_weights(families: Mapping[str, str | None], used: str | None) -> None:
    """The preflight of a run's encoder initialisation.

    Args:
        families: ``weights.<family>`` values (a path, an http(s) URL or None).
        used: the value the run's encoders load (``model.encoder.weights``).

    Every local family file is checked against its family; the URL the run uses is fetched.
    Unknown family keys are refused.
    """
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        raise WeightsError(f"weights.{unknown[0]}: unknown encoder family; known: "
                           f"{', '.join(FAMILIES)}")
    for family, source in families.items():
        if source and not is_url(str(source)):
            check_family_file(family, str(source), f"weights.{family}")
    if used and is_url(str(used)):
        key = next((f"weights.{f}" for f, s in families.items() if s == used),
                   "model.encoder.weights")
        fetch_for_run(str(used), key)
