"""Reading state dicts from files or URLs and loading them with readable key errors."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping
from pathlib import Path
from urllib.parse import unquote, urlparse

import torch
from torch import Tensor, nn

_SHOWN = 5  # how many offending keys an error message lists per kind


class WeightsError(ValueError):
    """A weight file or URL that cannot be had or does not hold what was expected."""


class WeightsMismatchError(WeightsError, RuntimeError):
    """A state dict whose keys or shapes do not fit the module (a RuntimeError, as torch's)."""


#: ``<name>-<hex>.<ext>``: torchvision's and timm's convention, the hex a SHA-256 prefix.
_HASHED_NAME = re.compile(r"-([0-9a-f]{8,64})\.[A-Za-z0-9]+$")


def hash_prefix(name: str) -> str | None:
    """The SHA-256 prefix a file name carries (``resnet18-f37072fd.pth`` -> ``f37072fd``)."""
    match = _HASHED_NAME.search(name)
    return match.group(1) if match else None


def verify_hash(path: Path) -> None:
    """Check a file whose name carries a SHA-256 prefix against its bytes (others pass).

    Raises:
        WeightsError: naming the file, the expected prefix and the actual digest.
    """
    expected = hash_prefix(path.name)
    if expected is None:
        return
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    actual = digest.hexdigest()
    if not actual.startswith(expected):
        raise WeightsError(f"{path}: SHA-256 {actual[:len(expected)]}... does not match the "
                           f"{expected} its name promises (corrupt or incomplete download?)")


def is_url(source: str | Path) -> bool:
    """Whether ``source`` is an http(s) URL (else a local path or ``file://`` URL)."""
    return urlparse(str(source)).scheme in ("http", "https")


def cached_url_path(url: str) -> Path:
    """Where torch's hub cache keeps the file of ``url`` (``<hub dir>/checkpoints/<name>``)."""
    return Path(torch.hub.get_dir()) / "checkpoints" / Path(unquote(urlparse(url).path)).name


def fetch_url(url: str) -> Path:
    """The local copy of ``url`` in torch's hub cache, downloaded once and hash-checked.

    Raises:
        WeightsError: the download failed (offline?) or the file's hash does not match its name.
    """
    path = cached_url_path(url)
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            torch.hub.download_url_to_file(url, str(path), hash_prefix=hash_prefix(path.name),
                                           progress=True)
        except (OSError, RuntimeError) as error:  # URLError is an OSError; a bad hash a RuntimeError
            raise WeightsError(f"cannot download {url}: {error}") from error
    verify_hash(path)
    return path


def load_state_dict_source(
    source: str | Path, map_location: str | torch.device = "cpu", mmap: bool = False
) -> dict[str, Tensor]:
    """Read a state dict from a local file, a ``file://`` URL or an ``http(s)://`` URL.

    URLs are fetched once into torch's hub cache (:func:`fetch_url`); a file whose name carries a
    SHA-256 prefix (``resnet18-f37072fd.pth``) is checked against it. Files are read with
    ``torch.load(weights_only=True)`` (``mmap``: memory-mapped, tensors not read until used:
    enough to check names and shapes). A dict holding a ``"state_dict"`` entry (e.g. a
    Lightning checkpoint without pickled objects) is unwrapped.

    Raises:
        FileNotFoundError: the local file does not exist.
        WeightsError: the download failed, the hash does not match, or the file cannot be read
            by ``torch.load`` or is not a ``str -> Tensor`` dict.
    """
    text = str(source)
    if is_url(text):
        path = fetch_url(text)
    else:
        path = Path(unquote(urlparse(text).path)) if text.startswith("file:") else Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"state dict file not found: {path}")
        verify_hash(path)
    try:
        try:
            obj = torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)
        except RuntimeError as error:
            if not (mmap and "mmap" in str(error)):  # a legacy (non-zip) file cannot be mapped
                raise
            obj = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:
        raise WeightsError(f"cannot read {path} as a torch state dict: {err}") from err
    return _as_state_dict(obj, text)


def _as_state_dict(obj: object, source: str) -> dict[str, Tensor]:
    """Unwrap ``{"state_dict": ...}`` and check that every entry is a named tensor."""
    if isinstance(obj, Mapping) and isinstance(obj.get("state_dict"), Mapping):
        obj = obj["state_dict"]
    if not isinstance(obj, Mapping):
        raise WeightsError(f"{source} holds a {type(obj).__name__}, expected a state dict")
    bad = [str(k) for k, v in obj.items() if not (isinstance(k, str) and isinstance(v, Tensor))]
    if bad:
        raise WeightsError(
            f"{source} is not a state dict: {len(bad)} entries are not tensors, e.g. {bad[:_SHOWN]}"
        )
    return dict(obj)


def load_matching(
    module: nn.Module,
    state_dict: Mapping[str, Tensor],
    *,
    strict: bool = True,
    what: str = "state dict",
) -> tuple[list[str], list[str]]:
    """Load ``state_dict`` into ``module`` after checking keys and shapes.

    Shape mismatches always raise. With ``strict`` missing or unexpected keys raise too; BatchNorm
    ``num_batches_tracked`` counters are never required (torchvision's files lack them; the module
    keeps its own). Nothing is loaded when an error is raised.

    Args:
        module: the target module.
        state_dict: parameter and buffer tensors by name, relative to ``module``.
        strict: require exactly the module's keys.
        what: names the source in error messages (e.g. a file path).

    Returns:
        ``(missing_keys, unexpected_keys)`` as ``nn.Module.load_state_dict`` reports them.
    """
    check_fit(module, state_dict, strict=strict, what=what)
    result = module.load_state_dict(state_dict, strict=False)
    return list(result.missing_keys), list(result.unexpected_keys)


def check_fit(
    module: nn.Module,
    state_dict: Mapping[str, Tensor],
    *,
    strict: bool = True,
    what: str = "state dict",
) -> None:
    """Raise the :class:`WeightsMismatchError` of :func:`load_matching`, loading nothing.

    Works on a module built on the ``meta`` device (only names and shapes are compared).
    """
    own = module.state_dict()
    missing = [k for k in own if k not in state_dict and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in state_dict if k not in own]
    mismatched = [
        f"{k}: source {list(v.shape)} vs model {list(own[k].shape)}"
        for k, v in state_dict.items()
        if k in own and v.shape != own[k].shape
    ]
    problems = [f"{len(mismatched)} with wrong shape {mismatched[:_SHOWN]}"] if mismatched else []
    if strict and missing:
        problems.append(f"{len(missing)} missing {missing[:_SHOWN]}")
    if strict and unexpected:
        problems.append(f"{len(unexpected)} unexpected {unexpected[:_SHOWN]}")
    if problems:
        raise WeightsMismatchError(
            f"{what} does not fit {type(module).__name__}: keys " + "; ".join(problems)
        )
