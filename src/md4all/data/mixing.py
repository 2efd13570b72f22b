"""Condition mixing: md4all's x % of translated depth-net inputs (spec §2.9, paper §3).

For each easy training item the depth-net input is swapped, with total probability ``x``, for a
translated version of the same frame; the share is split equally among the configured
conditions. Only the depth-net input changes: the pose inputs and the loss targets stay the easy
frames. Translations live in the md4all layout ``<dataroot>/translated/<condition>/<filename>``
at the network input size.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from md4all.data.conditions import DAY_CLEAR
from md4all.io import ImageReadError, read_image

log = logging.getLogger(__name__)

# Translation folder name -> the condition label the depth net is told it sees (normalisation).
TRANSLATED_LABELS: dict[str, str] = {
    "night": "night-translated",
    "rain": "day-rain-translated",
    "fog": "day-fog-translated",
    "snow": "day-snow-translated",
}


# The authors' nuScenes pipeline: RainTranslation(p 0.5) then NightTranslation(p 0.33) (spec §2.9).
AUTHORS_NIGHT_RAIN_ORDER: dict[str, float] = {"rain": 0.5, "night": 0.33}


def translated_label(condition: str) -> str:
    """``night`` -> ``night-translated``; a variant ``<known>-<suffix>`` keeps the known label's
    time of day (``rain-forkgan`` -> ``day-rain-forkgan-translated``, ``night-cyclegan`` ->
    ``night-cyclegan-translated``); any other name ``c`` -> ``c-translated``."""
    if condition in TRANSLATED_LABELS:
        return TRANSLATED_LABELS[condition]
    known, _, suffix = condition.partition("-")
    if suffix and known in TRANSLATED_LABELS:
        return TRANSLATED_LABELS[known].removesuffix("-translated") + f"-{suffix}-translated"
    return f"{condition}-translated"


def translated_path(dataroot: str | Path, condition: str, filename: str) -> Path:
    """``<dataroot>/translated/<condition>/<filename>``: the md4all translated layout."""
    return Path(dataroot) / "translated" / condition / filename


class ConditionMixer:
    """Chooses, per easy item, which translation (if any) the depth net is fed.

    Args:
        conditions: translation names (folders under ``translated/``), e.g. ``["night", "rain"]``.
        x: total probability of a translated input; ``None`` means ``|C| / (|C| + 1)`` (each
            condition and the original equally often: 66 % for night+rain, 50 % for night).
        source_condition: the only real condition that is translated (the easy one).
        on_missing: ``error`` (a missing translation is an error naming the file) or ``skip``
            (keep the easy input, log a counted warning).
        sequential: the authors' scheme instead (spec Q8): independent draws with these
            probabilities in the given order, a later success overriding an earlier one, e.g.
            ``{"rain": 0.5, "night": 0.33}`` -> night 33 %, rain 33.5 %, easy 33.5 %.
        official_order: reproduce the authors' nuScenes mixing (spec Q8) when the conditions are
            night and rain: rain drawn with p = 0.5, then night with p = 0.33 overriding it (for
            any other conditions the equal split is what their code does too).
        translate_pose: also feed the pose net the translated frames (ablation A6; md4all: no).
        translate_targets: compute the losses on the translated frames (ablations A2, A6, A7;
            md4all: no, always the easy ones). Both need translations of the context frames.
    """

    def __init__(
        self,
        conditions: Sequence[str] = (),
        x: float | None = None,
        source_condition: str = DAY_CLEAR,
        on_missing: str = "error",
        sequential: Mapping[str, float] | None = None,
        official_order: bool = False,
        translate_pose: bool = False,
        translate_targets: bool = False,
    ) -> None:
        if official_order and not sequential and sorted(conditions) == ["night", "rain"]:
            sequential = AUTHORS_NIGHT_RAIN_ORDER
        if on_missing not in ("error", "skip"):
            raise ValueError(f"mixing.on_missing must be 'error' or 'skip', got {on_missing!r}")
        self.conditions = list(sequential) if sequential else list(conditions)
        if x is None:
            x = len(self.conditions) / (len(self.conditions) + 1)
        if not 0.0 <= x <= 1.0:
            raise ValueError(f"mixing.x must lie in [0, 1], got {x}")
        if x > 0 and not self.conditions and not sequential:
            raise ValueError("mixing.x > 0 needs at least one entry in mixing.conditions")
        self.x = x
        self.sequential = dict(sequential) if sequential else None
        self.source_condition = source_condition
        self.on_missing = on_missing
        self.translate_pose = translate_pose
        self.translate_targets = translate_targets
        self.missing = 0

    @property
    def translates_context(self) -> bool:
        """Whether the context frames are translated too (pose inputs or loss targets)."""
        return self.translate_pose or self.translate_targets

    @property
    def enabled(self) -> bool:
        return bool(self.conditions) and (self.x > 0 or bool(self.sequential))

    def choose(self, generator: torch.Generator | None = None) -> str | None:
        """One draw: a translation name, or ``None`` for the easy input."""
        if self.sequential:
            chosen = None
            for condition, p in self.sequential.items():
                if torch.rand((), generator=generator).item() < p:
                    chosen = condition
            return chosen
        u = torch.rand((), generator=generator).item()
        if u >= self.x:
            return None
        return self.conditions[min(int(u / self.x * len(self.conditions)), len(self.conditions) - 1)]

    def translated_input(self, dataroot: str | Path, filename: str, condition: str,
                         item_condition: str) -> tuple[np.ndarray, str] | None:
        """The translated key frame ``[H,W,3]`` uint8 and its label, or ``None`` to keep the easy one.

        Args:
            dataroot: the dataset root holding ``translated/``.
            filename: the key frame's path relative to ``dataroot``.
            condition: the chosen translation.
            item_condition: the real condition of the item; only ``source_condition`` is swapped.
        """
        if item_condition != self.source_condition:
            return None
        path = translated_path(dataroot, condition, filename)
        try:
            return read_image(path), translated_label(condition)
        except ImageReadError:
            if self.on_missing == "error" or path.exists():
                raise
            self.missing += 1
            log.warning("missing translated image %s (%d so far; mixing.on_missing=skip keeps "
                        "the easy input)", path, self.missing)
            return None
