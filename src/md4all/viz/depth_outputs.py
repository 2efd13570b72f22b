"""The files ``md4all.predict`` writes per frame: depth in metres (``.npy``), in millimetres
(16-bit ``.png``) and colourised (the input beside it with ``--side-by-side``; input | per-frame |
fused with ``--temporal``), and where they go."""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from md4all.io import write_bytes_atomic
from md4all.viz.colormap import colorize_depth, colorize_disparity

MM_MAX = 65535  # uint16 PNG range in millimetres


def depth_to_millimetres(depth: np.ndarray) -> np.ndarray:
    """Depth (m) -> uint16 millimetres, rounded and clipped to [0, 65535]."""
    return np.clip(np.rint(depth.astype(np.float64) * 1000.0), 0, MM_MAX).astype(np.uint16)


def _encode(suffix: str, image: np.ndarray, params: Sequence[int] = ()) -> bytes:
    ok, buffer = cv2.imencode(suffix, image, list(params))
    if not ok:
        raise ValueError(f"OpenCV cannot encode a {suffix} image")
    return buffer.tobytes()


@dataclass(frozen=True)
class OutputOptions:
    """How outputs look: colour ``scale`` "frame" (95th percentile of each frame's inverse
    depth, the authors' style) or "fixed" (inverse depth over ``[1 m, max_depth]``, stable in
    videos)."""

    side_by_side: bool = False
    color_format: str = "png"
    cmap: str = "magma"
    color_scale: str = "frame"
    full_resolution: bool = False
    overwrite: bool = False
    video_out: bool = False


def output_paths(out_dir: Path, stem: Path, color_format: str) -> dict[str, Path]:
    """``{"npy", "png", "color"}`` output files of a frame."""
    base = out_dir / stem
    return {"npy": base.parent / f"{base.name}_depth.npy",
            "png": base.parent / f"{base.name}_depth_mm.png",
            "color": base.parent / f"{base.name}_depth_color.{color_format}"}


def color_image(depth: np.ndarray, rgb: np.ndarray, options: OutputOptions,
                max_depth: float, per_frame: np.ndarray | None = None) -> np.ndarray:
    """The ``_depth_color`` picture, RGB uint8 ``[H,W,3]`` (``[H,2W,3]`` side by side), of
    ``depth [H,W]`` metres next to ``rgb [H,W,3]``, the shown input; with ``per_frame`` (the
    unfused depth of ``--temporal``) input | per-frame | fused, ``[H,3W,3]``."""

    def colorize(values: np.ndarray) -> np.ndarray:
        if options.color_scale == "fixed":
            return colorize_depth(values, max_depth=max_depth, cmap=options.cmap)
        return colorize_disparity(1.0 / np.maximum(values, 1e-6), cmap=options.cmap)

    if per_frame is not None:
        return np.concatenate([rgb, colorize(per_frame), colorize(depth)], axis=1)
    color = colorize(depth)
    return np.concatenate([rgb, color], axis=1) if options.side_by_side else color


def frame_outputs(depth: np.ndarray, rgb: np.ndarray, options: OutputOptions,
                  max_depth: float, per_frame: np.ndarray | None = None
                  ) -> tuple[dict[str, bytes], np.ndarray]:
    """Encoded outputs of one frame (``depth [H,W]`` metres, ``rgb [H,W,3]`` the shown input,
    ``per_frame`` the unfused depth of ``--temporal``) and its :func:`color_image`."""
    buffer = io.BytesIO()
    np.save(buffer, depth.astype(np.float32), allow_pickle=False)
    color = color_image(depth, rgb, options, max_depth, per_frame)
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if options.color_format == "jpg" else []
    return {"npy": buffer.getvalue(),
            "png": _encode(".png", depth_to_millimetres(depth)),
            "color": _encode(f".{options.color_format}", cv2.cvtColor(color, cv2.COLOR_RGB2BGR),
                             params)}, color


def save_frame(depth: np.ndarray, rgb: np.ndarray, paths: dict[str, Path],
               options: OutputOptions, max_depth: float,
               per_frame: np.ndarray | None = None) -> np.ndarray:
    """Encode and write the outputs of one frame; existing files are kept unless
    ``options.overwrite``. Returns its :func:`color_image` (for the depth video)."""
    encoded, color = frame_outputs(depth, rgb, options, max_depth, per_frame)
    for key, path in paths.items():
        if options.overwrite or not path.exists():
            write_bytes_atomic(path, encoded[key], overwrite=options.overwrite)
    return color


def video_output_path(out_dir: Path, stem: Path) -> Path:
    """``<out>/<stem>_depth.mp4``: the depth video of the video source with output ``stem``."""
    base = out_dir / stem
    return base.parent / f"{base.name}_depth.mp4"


