"""One interface for every day -> adverse translator, and loading trained generators.

A :class:`Translator` maps easy images ``[B,3,H,W]`` in [0, 1] to their ``target`` condition
(``night``, ``rain``). :class:`GeneratorTranslator` wraps a ForkGAN / CycleGAN generator loaded
by :func:`load_generator` from any of:

- an ``md4all.translation.train`` run folder or ``.ckpt`` (``checkpoints/last.ckpt``);
- a generator file written by :func:`export_generator` (``.pt``, one direction, ~66 MB);
- the authors' released ForkGAN weights (spec B.7, §11.3): a folder such as
  ``checkpoints/forkgan_nuscenes_day_night/`` holding ``<name>_net_G_A.pth`` (A -> B, day ->
  adverse, used by their ``translate_simple.py``) and ``<name>_net_G_B.pth``, or one of those
  files. Their keys (``model_enc.*``, ``model_dec.*``, ``model_rec.*``, optionally prefixed
  ``module.``) load strictly into :class:`~md4all.translation.networks.ForkGenerator` with
  ngf 64, 9 blocks, norm ``none``; ``export_generator`` converts them to the md4all format.

Image-space translators (no network) live in :mod:`md4all.translation.image`.

Translation noise (spec Q17) is off unless ``noise=True``; per-image seeds make noisy outputs
reproducible whatever the batch size, order or device.
"""

from __future__ import annotations

import hashlib
import io
import logging
import re
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from md4all.io import write_bytes_atomic
from md4all.translation.networks import ARCHITECTURES, ForkGenerator, Generator, build_generator

log = logging.getLogger(__name__)

DIRECTIONS = ("a2b", "b2a")
AUTHORS_FILES = {"a2b": "_net_G_A.pth", "b2a": "_net_G_B.pth"}
AUTHORS_ARCHITECTURE = {"architecture": "forkgan", "ngf": 64, "n_blocks": 9, "norm": "none"}
EXPORT_FORMAT = "md4all-translation-generator/1"
GENERATOR_KEYS = ("architecture", "ngf", "n_blocks", "norm", "noise_std")


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def frame_seed(seed: int, name: str) -> int:
    """A 63-bit seed for one image, from the run seed and the image's relative path."""
    return int.from_bytes(hashlib.sha256(f"{seed}/{name}".encode()).digest()[:8], "little") >> 1


class Translator(ABC):
    """Translates easy images to ``target``: ``[B,3,H,W]`` in [0,1] -> ``[B,3,H,W]`` in [0,1].

    Attributes:
        target: the produced condition (the default folder under ``translated/``), or ``None``.
        multiple: image height and width must be multiples of this.
    """

    target: str | None = None
    multiple: int = 1

    @abstractmethod
    def translate(self, images: Tensor, seeds: Sequence[int] | None = None) -> Tensor:
        """Translate a batch; ``seeds`` (one per image) fix any randomness per image."""

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """A JSON-able record of what this translator is (written to the manifest)."""

    def identity(self) -> dict[str, Any]:
        """:meth:`describe` without where the weights were read from (a moved file is the same
        translator; its SHA-256 is not)."""
        record = dict(self.describe())
        if isinstance(record.get("checkpoint"), Mapping):
            record["checkpoint"] = {k: v for k, v in record["checkpoint"].items() if k != "path"}
        return record

    def to(self, device: torch.device | str) -> Translator:
        """Move the translator's weights (if any) to ``device``."""
        return self


class GeneratorTranslator(Translator):
    """A GAN generator as a translator (its translation branch only).

    Args:
        generator: a :class:`ForkGenerator` or :class:`CycleGenerator`, translating A -> B for
            ``direction`` ``a2b``.
        source: where it came from (``format``, ``path``, ``sha256``, ``direction``, ...).
        target: the condition it produces (``None``: unknown, the caller must name the folder).
        noise: ForkGAN's translation noise at inference (the authors' behaviour, spec Q17).
        amp: run under CUDA autocast (float16), as ``translate_simple.py`` does.
    """

    multiple = 4

    def __init__(self, generator: Generator, source: Mapping[str, Any], target: str | None = None,
                 noise: bool = False, amp: bool = False) -> None:
        self.generator = generator.eval()
        self.source = dict(source)
        self.target = target
        self.noise = noise and isinstance(generator, ForkGenerator)
        if isinstance(generator, ForkGenerator):
            generator.set_inference_noise(self.noise)
        self.amp = amp
        for p in self.generator.parameters():
            p.requires_grad_(False)

    @property
    def device(self) -> torch.device:
        return next(self.generator.parameters()).device

    def to(self, device: torch.device | str) -> GeneratorTranslator:
        self.generator.to(device)
        return self

    @torch.no_grad()
    def translate(self, images: Tensor, seeds: Sequence[int] | None = None) -> Tensor:
        x = images.to(self.device, torch.float32) * 2.0 - 1.0
        generators = None
        if self.noise and seeds is not None:
            generators = [torch.Generator().manual_seed(int(s)) for s in seeds]
        seeded = (self.generator.seeded_noise(generators)
                  if isinstance(self.generator, ForkGenerator) else nullcontext())
        autocast = (torch.autocast("cuda", dtype=torch.float16)
                    if self.amp and self.device.type == "cuda" else nullcontext())
        with seeded, autocast:
            y = self.generator.translate(x)
        return ((y.float() + 1.0) / 2.0).clamp(0.0, 1.0)

    def describe(self) -> dict[str, Any]:
        return {"kind": "gan", "checkpoint": dict(self.source), "target": self.target,
                "noise": self.noise, "amp": self.amp}


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------


def _torch_load(path: Path) -> Any:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - re-raised with the file named
        raise ValueError(f"{path}: not a loadable PyTorch file: {error}") from error


def _strip_prefix(state: Mapping[str, Tensor], prefix: str = "module.") -> dict[str, Tensor]:
    return {(k[len(prefix):] if k.startswith(prefix) else k): v for k, v in state.items()}


def is_authors_state_dict(state: Any) -> bool:
    """Whether ``state`` is a generator state dict in the port's key layout."""
    return (isinstance(state, Mapping) and bool(state)
            and all(isinstance(k, str) and re.match(r"^(module\.)?model_(enc|dec|rec)\.", k)
                    for k in state))


def authors_target(name: str) -> str | None:
    """``forkgan_nuscenes_day_night`` -> ``night``; ``..._day_rain`` -> ``rain``; else None."""
    for target in ("night", "rain", "snow", "fog"):
        if re.search(rf"(^|_){target}($|_)", name):
            return target
    return None


def authors_generator_file(path: str | Path, direction: str = "a2b") -> Path | None:
    """The authors' ``<name>_net_G_A.pth`` (``a2b``) / ``_net_G_B.pth`` (``b2a``) for a folder or
    either file of the pair; ``None`` if ``path`` is not in their layout."""
    path = Path(path)
    suffix = AUTHORS_FILES[direction]
    if path.is_dir():
        found = sorted(path.glob(f"*{suffix}"))
        if len(found) > 1:
            raise ValueError(f"{path} holds several authors' generators {[p.name for p in found]}; "
                             "pass the file itself")
        return found[0] if found else None
    for other in AUTHORS_FILES.values():
        if path.name.endswith(other):
            wanted = path.with_name(path.name[: -len(other)] + suffix)
            if not wanted.is_file():
                raise FileNotFoundError(f"{wanted}: the authors' generator for direction "
                                        f"{direction} is missing next to {path.name}")
            return wanted
    return None


def _our_checkpoint_file(path: Path) -> Path:
    if path.is_file():
        return path
    for candidate in (path / "checkpoints" / "last.ckpt", path / "last.ckpt"):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"no translation checkpoint at {path}: expected an md4all.translation.train run folder "
        "(checkpoints/last.ckpt), a .ckpt / exported .pt file, or the authors' ForkGAN folder "
        "with <name>_net_G_A.pth")


def _load_strict(generator: Generator, state: Mapping[str, Tensor], path: Path,
                 what: str) -> Generator:
    try:
        generator.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise ValueError(f"{path}: the {what} weights do not fit the generator: {error}") from error
    return generator


def load_generator(path: str | Path, direction: str = "a2b",
                   architecture: Mapping[str, Any] | None = None
                   ) -> tuple[Generator, dict[str, Any], str | None]:
    """Load one generator for ``direction`` (``a2b``: domain A -> B, day -> adverse).

    Args:
        path: a run folder, ``.ckpt``, exported ``.pt``, or the authors' folder / ``.pth``.
        direction: ``a2b`` or ``b2a``.
        architecture: generator options for files that do not record them (the authors'
            weights; default ForkGAN ngf 64, 9 blocks, norm none).

    Returns:
        ``(generator, source, target)``: the network in eval mode, a record of the file
        (``format``, ``path``, ``sha256``, ``direction``, ``architecture``) and the condition it
        produces if known.
    """
    if direction not in DIRECTIONS:
        raise ValueError(f"translate.direction must be one of {DIRECTIONS}, got {direction!r}")
    path = Path(path).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"translate.checkpoint={path}: no such file or folder")
    authors = authors_generator_file(path, direction)
    if authors is not None:
        target = authors_target(authors.name[: -len(AUTHORS_FILES[direction])])
        return _load_authors(authors, direction, architecture,
                             target if direction == "a2b" else None)
    file = _our_checkpoint_file(path)
    content = _torch_load(file)
    if is_authors_state_dict(content):
        return _load_authors(file, direction, architecture, None)
    if isinstance(content, Mapping) and content.get("format") == EXPORT_FORMAT:
        if content["direction"] != direction:
            raise ValueError(f"{file} holds the {content['direction']} generator, not {direction}")
        options = dict(content["architecture"])
        generator = _load_strict(build_generator(**options), content["state_dict"], file, "exported")
        return generator.eval(), _source("md4all-export", file, direction, options), content.get(
            "target") if direction == "a2b" else None
    if not (isinstance(content, Mapping) and "state_dict" in content
            and content.get("hyper_parameters", {}).get("architecture") in ARCHITECTURES):
        raise ValueError(f"{file} is neither an md4all translation checkpoint (hyper_parameters."
                         "architecture) nor a generator state dict in the authors' layout")
    hparams = content["hyper_parameters"]
    options = {k: hparams[k] for k in GENERATOR_KEYS if k in hparams}
    prefix = "generator_a." if direction == "a2b" else "generator_b."
    state = {k[len(prefix):]: v for k, v in content["state_dict"].items() if k.startswith(prefix)}
    generator = _load_strict(build_generator(**options), state, file, "checkpoint")
    target = hparams.get("target") if direction == "a2b" else None
    return generator.eval(), _source("md4all", file, direction, options), target


def _source(fmt: str, file: Path, direction: str, options: Mapping[str, Any]) -> dict[str, Any]:
    return {"format": fmt, "path": str(file.resolve()), "sha256": file_sha256(file),
            "direction": direction, "architecture": dict(options)}


def _load_authors(file: Path, direction: str, architecture: Mapping[str, Any] | None,
                  target: str | None) -> tuple[Generator, dict[str, Any], str | None]:
    state = _torch_load(file)
    if not is_authors_state_dict(state):
        raise ValueError(f"{file}: expected a ForkGAN generator state dict (keys model_enc.*, "
                         "model_dec.*, model_rec.*)")
    options = {**AUTHORS_ARCHITECTURE, **{k: v for k, v in (architecture or {}).items()
                                          if k in GENERATOR_KEYS}}
    if options["architecture"] != "forkgan":
        log.warning("the authors' weights are ForkGAN generators; ignoring architecture=%s",
                    options["architecture"])
        options["architecture"] = "forkgan"
    generator = _load_strict(build_generator(**options), _strip_prefix(state), file,
                             "authors' ForkGAN")
    return generator.eval(), _source("authors", file, direction, options), target


def export_generator(path: str | Path, out: str | Path, direction: str = "a2b",
                     architecture: Mapping[str, Any] | None = None,
                     target: str | None = None) -> Path:
    """Write one generator (from any :func:`load_generator` source) as a small md4all ``.pt``.

    This is also the converter of the authors' ``<name>_net_G_A.pth`` into md4all's format.
    Refuses to overwrite ``out``.
    """
    generator, source, known = load_generator(path, direction, architecture)
    buffer = io.BytesIO()
    torch.save({"format": EXPORT_FORMAT, "architecture": source["architecture"],
                "direction": direction, "target": target or known,
                "converted_from": {k: source[k] for k in ("format", "path", "sha256")},
                "state_dict": generator.state_dict()}, buffer)
    return write_bytes_atomic(out, buffer.getvalue(), overwrite=False)
