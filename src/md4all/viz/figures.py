"""Qualitative figures: grids of RGB panels (input, prediction, GT, ...) written as PNG."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from md4all.io import write_bytes_atomic

FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.6
FONT_THICKNESS = 1
LABEL_PAD = 8
TEXT_COLOUR = (255, 255, 255)


def _check_panel(panel: np.ndarray, row: int, col: int) -> np.ndarray:
    panel = np.asarray(panel)
    if panel.dtype != np.uint8 or panel.ndim != 3 or panel.shape[2] != 3:
        raise ValueError(
            f"panel [{row}][{col}] must be RGB uint8 [H,W,3], got {panel.dtype} {panel.shape}"
        )
    return panel


def _resize_to_height(panel: np.ndarray, height: int) -> np.ndarray:
    if panel.shape[0] == height:
        return panel
    width = max(1, round(panel.shape[1] * height / panel.shape[0]))
    interpolation = cv2.INTER_AREA if height < panel.shape[0] else cv2.INTER_LINEAR
    return cv2.resize(panel, (width, height), interpolation=interpolation)


def _row_panels(panels: Sequence[np.ndarray], row: int) -> list[np.ndarray]:
    """A row's panels, checked and resized to the height of its first panel."""
    if len(panels) == 0:
        raise ValueError(f"row {row} has no panel")
    checked = [_check_panel(p, row, c) for c, p in enumerate(panels)]
    height = checked[0].shape[0]
    return [_resize_to_height(p, height) for p in checked]


def _text_size(text: str) -> tuple[int, int]:
    (width, height), baseline = cv2.getTextSize(text, FONT, FONT_SCALE, FONT_THICKNESS)
    return width, height + baseline


def _put_text(image: np.ndarray, text: str, x: int, y_top: int) -> None:
    _, text_height = _text_size(text)
    origin = (x, y_top + text_height - 2)
    cv2.putText(image, text, origin, FONT, FONT_SCALE, TEXT_COLOUR, FONT_THICKNESS, cv2.LINE_AA)


def _check_labels(labels: Sequence[str] | None, expected: int, what: str) -> None:
    if labels is not None and len(labels) != expected:
        raise ValueError(f"got {len(labels)} {what} labels for {expected} {what}s")


def depth_grid(
    rows: Sequence[Sequence[np.ndarray]],
    row_labels: Sequence[str] | None = None,
    col_labels: Sequence[str] | None = None,
) -> np.ndarray:
    """Tile RGB ``uint8 [H,W,3]`` panels into one RGB image.

    Each row is resized to the height of its first panel (aspect kept); rows are stacked and
    padded on the right with black to the widest row. Row labels go in a left margin, column
    labels in a top band (placed over the columns of the first row).
    """
    if len(rows) == 0:
        raise ValueError("rows must contain at least one row of panels")
    _check_labels(row_labels, len(rows), "row")
    _check_labels(col_labels, len(rows[0]), "column")
    resized = [_row_panels(panels, r) for r, panels in enumerate(rows)]
    strips = [np.concatenate(panels, axis=1) for panels in resized]
    grid_width = max(s.shape[1] for s in strips)
    body = np.concatenate(
        [np.pad(s, ((0, 0), (0, grid_width - s.shape[1]), (0, 0))) for s in strips], axis=0
    )
    margin = 0
    if row_labels is not None:
        margin = max(_text_size(t)[0] for t in row_labels) + 2 * LABEL_PAD
    band = 0
    if col_labels is not None:
        band = max(_text_size(t)[1] for t in col_labels) + 2 * LABEL_PAD
    canvas = np.zeros((band + body.shape[0], margin + grid_width, 3), dtype=np.uint8)
    canvas[band:, margin:] = body
    if row_labels is not None:
        top = band
        for label, strip in zip(row_labels, strips, strict=True):
            _put_text(canvas, label, LABEL_PAD, top + LABEL_PAD)
            top += strip.shape[0]
    if col_labels is not None:
        left = margin
        for label, panel in zip(col_labels, resized[0], strict=True):
            _put_text(canvas, label, left + LABEL_PAD, LABEL_PAD)
            left += panel.shape[1]
    return canvas


def save_depth_grid(
    path: Path,
    rows: Sequence[Sequence[np.ndarray]],
    row_labels: Sequence[str] | None = None,
    col_labels: Sequence[str] | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Write :func:`depth_grid` of ``rows`` as a PNG at ``path`` (atomically).

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
        ValueError: ``path`` is not a ``.png`` or a panel is not RGB uint8.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: expected a .png path")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite (pass overwrite=True)")
    grid = depth_grid(rows, row_labels, col_labels)
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(grid[..., ::-1]))
    if not ok:
        raise RuntimeError(f"{path}: PNG encoding failed for a grid of shape {grid.shape}")
    return write_bytes_atomic(path, encoded.tobytes(), overwrite=overwrite)
