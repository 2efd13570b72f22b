"""Reading state dicts from files or URLs and loading them with readable key errors."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from urllib.parse import unquote, urlparse

import torch
from torch import Tensor, nn

_SHOWN = 5  # how many offending keys an error message lists per kind


def load_state_dict_source(
    source: str | Path, map_location: str | torch.device = "cpu"
) -> dict[str, Tensor]:
    """Read a state dict from a local file, a ``file://`` URL or an ``http(s)://`` URL.

    URLs are fetched through torch's hub cache (``torch.hub.load_state_dict_from_url``). Files are
    read with ``torch.load(weights_only=True)``. A dict holding a ``"state_dict"`` entry (e.g. a
    Lightning checkpoint without pickled objects) is unwrapped.

    Raises:
        FileNotFoundError: the local file does not exist.
        ValueError: the file cannot be read by ``torch.load`` or is not a ``str -> Tensor`` dict.
    """
    text = str(source)
    scheme = urlparse(text).scheme
    if scheme in ("http", "https"):
        obj = torch.hub.load_state_dict_from_url(
            text, map_location=map_location, progress=False, weights_only=True
        )
    else:
        path = Path(unquote(urlparse(text).path)) if scheme == "file" else Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"state dict file not found: {path}")
        try:
            obj = torch.load(path, map_location=map_location, weights_only=True)
        except Exception as err:
            raise ValueError(f"cannot read {path} as a torch state dict: {err}") from err
    return _as_state_dict(obj, text)


def _as_state_dict(obj: object, source: str) -> dict[str, Tensor]:
    """Unwrap ``{"state_dict": ...}`` and check that every entry is a named tensor."""
    if isinstance(obj, Mapping) and isinstance(obj.get("state_dict"), Mapping):
        obj = obj["state_dict"]
    if not isinstance(obj, Mapping):
        raise ValueError(f"{source} holds a {type(obj).__name__}, expected a state dict")
    bad = [str(k) for k, v in obj.items() if not (isinstance(k, str) and isinstance(v, Tensor))]
    if bad:
        raise ValueError(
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
        raise RuntimeError(
            f"{what} does not fit {type(module).__name__}: keys " + "; ".join(problems)
        )
    result = module.load_state_dict(state_dict, strict=False)
    return list(result.missing_keys), list(result.unexpected_keys)
