"""Translation quality against paired ground truth on the synthetic world::

    python -m md4all.translation.quality --world data/synthetic/default-seed0 --out quality.md
    python -m md4all.translation.quality --world data/synthetic/default-seed0 \\
        --translation night --translation night-forkgan=night-clear --limit 64 --out q.md

The world re-renders the *true* target-condition image of every translated day-clear training
key frame (:mod:`md4all.data.synthetic.paired`: same scene, same pose, the real night / rain /
fog / snow model), so a translation can be scored against what that frame really looks like.
Per target condition the table has the truth's own colour statistics, the day-clear source
frame against the truth (the reference: what doing nothing scores) and each translation
(``translated/<name>/`` under the dataroot: the renderer's own or any ``md4all.translate``
output) against the truth.

Metrics of an ``[H,W,3]`` uint8 RGB image against the truth, in float64, averaged over frames:

- PSNR in dB over all pixels and channels, peak 255 (identical images: ``inf``);
- SSIM on BT.601 luma (0-255), the standard Gaussian window (11x11, sigma 1.5, constants
  ``(0.01*255)^2`` and ``(0.03*255)^2``) over the valid region, as Wang et al. 2004 define it.
  md4all's own SSIM (:mod:`md4all.losses.photometric`) is the training loss's 3x3 box window
  with reflection padding, which no image-quality figure uses, so it is not reused here;
- the brightness-histogram distance: the 1-D earth mover's (Wasserstein-1) distance between the
  256-bin histograms of rounded luma, in grey levels (a uniform shift by k levels gives k);
- per-channel mean and standard deviation (0-255) of each image.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from md4all.cli import entry_point
from md4all.data.conditions import DENSE_CONDITIONS, FRAME_CONDITIONS
from md4all.data.mixing import translated_path
from md4all.data.synthetic.paired import (
    TARGET_CONDITIONS,
    Frame,
    PairedRenderer,
    translated_key_frames,
    world_config,
)
from md4all.data.synthetic.world import WorldConfig
from md4all.data.synthetic.writer import DATAROOT
from md4all.io import read_image, write_bytes_atomic
from md4all.viz.figures import save_depth_grid

log = logging.getLogger(__name__)

PEAK = 255.0
LUMA = np.array([0.299, 0.587, 0.114])  # ITU-R BT.601
SSIM_WINDOW, SSIM_SIGMA = 11, 1.5
SSIM_C1, SSIM_C2 = (0.01 * PEAK) ** 2, (0.03 * PEAK) ** 2
CONDITIONS = tuple(dict.fromkeys((*FRAME_CONDITIONS, *DENSE_CONDITIONS)))
SOURCE_ROW = "day-clear source"
METRICS = ("psnr", "ssim", "hist_emd", "mean", "std")


def _as_float(image: np.ndarray, name: str) -> np.ndarray:
    """``[H,W,3]`` uint8 -> float64, or a ValueError naming ``name``."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{name}: expected an [H,W,3] uint8 RGB image, got {image.dtype} "
                         f"{list(image.shape)}")
    return image.astype(np.float64)


def _pair(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = _as_float(a, "image"), _as_float(b, "reference")
    if x.shape != y.shape:
        raise ValueError(f"the image is {list(x.shape)} but its reference is {list(y.shape)}")
    return x, y


def luma(image: np.ndarray) -> np.ndarray:
    """BT.601 luma ``[H,W]`` float64 (0-255) of an ``[H,W,3]`` uint8 RGB image."""
    return _as_float(image, "image") @ LUMA


def psnr(image: np.ndarray, reference: np.ndarray) -> float:
    """PSNR in dB of two ``[H,W,3]`` uint8 images (peak 255); ``inf`` when they are identical."""
    x, y = _pair(image, reference)
    mse = float(np.mean((x - y) ** 2))
    return math.inf if mse == 0.0 else 10.0 * math.log10(PEAK**2 / mse)


def _gaussian_window() -> torch.Tensor:
    t = torch.arange(SSIM_WINDOW, dtype=torch.float64) - (SSIM_WINDOW - 1) / 2
    g = torch.exp(-(t**2) / (2 * SSIM_SIGMA**2))
    g = g / g.sum()
    return (g[:, None] * g[None, :])[None, None]  # [1,1,11,11]


def ssim(image: np.ndarray, reference: np.ndarray) -> float:
    """Mean SSIM of the luma of two ``[H,W,3]`` uint8 images (H, W >= 11; see the module doc)."""
    x, y = _pair(image, reference)
    if min(x.shape[:2]) < SSIM_WINDOW:
        raise ValueError(f"SSIM needs images of at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels, got "
                         f"{x.shape[1]}x{x.shape[0]}")
    lx, ly = torch.from_numpy(x @ LUMA), torch.from_numpy(y @ LUMA)
    stack = torch.stack([lx, ly, lx * lx, ly * ly, lx * ly])[:, None]  # [5,1,H,W]
    mu_x, mu_y, m_xx, m_yy, m_xy = F.conv2d(stack, _gaussian_window())[:, 0]
    var_x, var_y, cov = m_xx - mu_x**2, m_yy - mu_y**2, m_xy - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * cov + SSIM_C2)
    den = (mu_x**2 + mu_y**2 + SSIM_C1) * (var_x + var_y + SSIM_C2)
    return float((num / den).mean())


def channel_stats(image: np.ndarray) -> tuple[list[float], list[float]]:
    """Per-channel (R, G, B) mean and standard deviation (0-255) of an ``[H,W,3]`` uint8 image."""
    x = _as_float(image, "image").reshape(-1, 3)
    return x.mean(0).tolist(), x.std(0).tolist()


def luma_histogram(image: np.ndarray) -> np.ndarray:
    """The normalised 256-bin histogram ``[256]`` of an image's rounded luma."""
    levels = np.clip(np.rint(luma(image)), 0, 255).astype(np.int64)
    return np.bincount(levels.ravel(), minlength=256) / levels.size


def histogram_distance(image: np.ndarray, reference: np.ndarray) -> float:
    """Earth mover's distance in grey levels between the luma histograms of two images."""
    _pair(image, reference)
    cdf = np.cumsum(luma_histogram(image) - luma_histogram(reference))
    return float(np.abs(cdf).sum())


def compare(image: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """Every metric of ``image`` against ``truth`` (both ``[H,W,3]`` uint8), one frame."""
    mean, std = channel_stats(image)
    return {"psnr": psnr(image, truth), "ssim": ssim(image, truth),
            "hist_emd": histogram_distance(image, truth), "mean": mean, "std": std}


def average(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The mean over frames of :func:`compare` results (PSNR: of the per-frame dB values)."""
    out: dict[str, Any] = {}
    for key in METRICS:
        values = [r[key] for r in rows if key in r]
        if values:
            mean = np.mean(np.asarray(values, dtype=np.float64), axis=0)
            out[key] = mean.tolist() if np.ndim(mean) else float(mean)
    return out


# ----------------------------------------------------------------------- paired evaluation
def default_condition(name: str) -> str:
    """The target condition of a translation folder named ``night``, ``rain-forkgan``, ...

    Raises:
        ValueError: the name starts with none of the renderer's targets.
    """
    target = name.split("-", 1)[0]
    if target not in TARGET_CONDITIONS:
        raise ValueError(f"--translation {name}: cannot tell its target condition from the name; "
                         f"write {name}=<condition> with one of {list(CONDITIONS)}")
    return TARGET_CONDITIONS[target]


def spread(n: int, limit: int | None) -> list[int]:
    """``limit`` indices of ``range(n)`` evenly spread (all of them for ``None`` or ``>= n``)."""
    if limit is None or limit >= n:
        return list(range(n))
    if limit < 1:
        raise ValueError(f"--limit must be >= 1, got {limit}")
    return sorted({round(v) for v in np.linspace(0, n - 1, limit)})


def _plan(world: Path, translations: Sequence[tuple[str, str]] | None
          ) -> tuple[WorldConfig, Path, dict[str, list[str]], list[Frame]]:
    """The world's config, dataroot, condition -> translation names, and the translated key
    frames every named translation has."""
    world = Path(world)
    config = world_config(world)
    dataroot = world / DATAROOT
    if translations is None:
        translations = [(t, TARGET_CONDITIONS[t]) for t in config.condition_set.translations]
    by_condition: dict[str, list[str]] = {}
    for name, condition in translations:
        if condition not in CONDITIONS:
            raise ValueError(f"--translation {name}={condition}: unknown condition; expected one "
                             f"of {list(CONDITIONS)}")
        folder = dataroot / "translated" / name
        if not folder.is_dir():
            found = sorted(p.name for p in (dataroot / "translated").glob("*") if p.is_dir())
            raise FileNotFoundError(f"{folder}: no such translation folder (found: {found})")
        by_condition.setdefault(condition, []).append(name)
    names = [name for names in by_condition.values() for name in names]
    keys = [frame for frame in translated_key_frames(world, config)
            if all(translated_path(dataroot, name, frame.filename).is_file() for name in names)]
    if not keys:
        raise ValueError(f"{world}: no day-clear training key frame has a translation in every "
                         f"one of {names}")
    return config, dataroot, by_condition, keys


def evaluate_pairs(world: Path, translations: Sequence[tuple[str, str]] | None = None,
                   limit: int | None = 64, progress: bool = True) -> dict[str, Any]:
    """Score translations of a synthetic world against the re-rendered truth.

    Args:
        world: the world root (holding ``world.json``).
        translations: ``(folder name under translated/, target condition)`` pairs; ``None``:
            the world's own translations (``night``, ``rain`` or ``fog``, ``snow``).
        limit: at most this many translated key frames, evenly spread among those every
            translation has (md4all.translate skips static frames) (``None``: all).
        progress: show a progress bar.

    Returns:
        ``{"world", "frames", "conditions": {condition: {"truth": {mean, std},
        "rows": {"day-clear source" | name: averaged metrics}}}}``.
    """
    config, dataroot, by_condition, keys = _plan(world, translations)
    frames = [keys[i] for i in spread(len(keys), limit)]
    renderer = PairedRenderer(config)
    truths: dict[str, list[dict[str, Any]]] = {c: [] for c in by_condition}
    scores: dict[str, dict[str, list[dict[str, Any]]]] = {c: {} for c in by_condition}
    for frame in tqdm(frames, desc="paired truth", unit="frame", disable=not progress):
        source = read_image(dataroot / frame.filename)
        for condition, names in by_condition.items():
            truth = renderer.render(frame, condition)
            rows = scores[condition]
            mean, std = channel_stats(truth)
            truths[condition].append({"mean": mean, "std": std})
            rows.setdefault(SOURCE_ROW, []).append(compare(source, truth))
            for name in names:
                image = _translation(dataroot, name, frame, truth.shape)
                rows.setdefault(name, []).append(compare(image, truth))
    return {"world": str(world), "frames": len(frames),
            "conditions": {c: {"truth": average(truths[c]),
                               "rows": {k: average(v) for k, v in rows.items()}}
                           for c, rows in scores.items()}}


def comparison_rows(world: Path, translations: Sequence[tuple[str, str]] | None = None,
                    frames: int = 4) -> tuple[list[list[np.ndarray]], list[str], list[str]]:
    """Picture rows of ``frames`` evenly spread key frames: the day-clear source, then per
    condition its truth and each translation (``[H,W,3]`` uint8 panels), with the row labels
    (frame file stems) and column labels, for :func:`md4all.viz.figures.save_depth_grid`."""
    config, dataroot, by_condition, keys = _plan(world, translations)
    renderer = PairedRenderer(config)
    columns = ["day-clear source"]
    for condition, names in by_condition.items():
        columns += [f"{condition} truth", *names]
    rows, labels = [], []
    for frame in (keys[i] for i in spread(len(keys), frames)):
        row = [read_image(dataroot / frame.filename)]
        for condition, names in by_condition.items():
            truth = renderer.render(frame, condition)
            row += [truth, *(_translation(dataroot, n, frame, truth.shape) for n in names)]
        rows.append(row)
        labels.append(f"{frame.scene.name} #{frame.index}")
    return rows, labels, columns


def _translation(dataroot: Path, name: str, frame: Frame, shape: tuple[int, ...]) -> np.ndarray:
    path = translated_path(dataroot, name, frame.filename)
    image = read_image(path)
    if image.shape != shape:
        raise ValueError(f"{path}: the translation is {image.shape[1]}x{image.shape[0]}, the "
                         f"world's frames are {shape[1]}x{shape[0]} (translate at the world size)")
    return image


def _number(value: float, digits: int) -> str:
    return "inf" if math.isinf(value) else f"{value:.{digits}f}"


def _triple(values: Sequence[float]) -> str:
    return ", ".join(f"{v:.1f}" for v in values)


def markdown(result: dict[str, Any]) -> str:
    """The result of :func:`evaluate_pairs` as one Markdown table."""
    lines = [f"Paired translation quality, {result['frames']} translated key frames of "
             f"{result['world']} (truth: the frame re-rendered in the condition).", "",
             "| condition | image vs truth | PSNR dB | SSIM | luma hist. EMD | mean R, G, B | "
             "std R, G, B |", "|---|---|---:|---:|---:|---|---|"]
    for condition, entry in result["conditions"].items():
        truth = entry["truth"]
        lines.append(f"| {condition} | truth | | | | {_triple(truth['mean'])} | "
                     f"{_triple(truth['std'])} |")
        for name, m in entry["rows"].items():
            lines.append(f"| {condition} | {name} | {_number(m['psnr'], 2)} | "
                         f"{_number(m['ssim'], 3)} | {_number(m['hist_emd'], 1)} | "
                         f"{_triple(m['mean'])} | {_triple(m['std'])} |")
    return "\n".join(lines) + "\n"


def _json_ready(obj: Any) -> Any:
    """``inf`` as the string ``"inf"`` (JSON has no infinity)."""
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, float) and math.isinf(obj):
        return "inf" if obj > 0 else "-inf"
    return obj


def outputs(out: Path) -> tuple[Path, Path]:
    """The Markdown file ``out`` (``.md``) and its JSON twin; refuses existing files.

    Raises:
        ValueError: ``out`` does not end in ``.md``.
        FileExistsError: either file exists.
    """
    out = Path(out)
    if out.suffix != ".md":
        raise ValueError(f"--out {out}: expected a Markdown file name ending in .md (the JSON "
                         "goes beside it)")
    for path in (out, out.with_suffix(".json")):
        if path.exists():
            raise FileExistsError(f"--out: {path} exists; refusing to overwrite it (choose "
                                  "another --out or remove it yourself)")
    return out, out.with_suffix(".json")


def _parse_translation(text: str) -> tuple[str, str]:
    name, _, condition = text.partition("=")
    return name, condition or default_condition(name)


@entry_point("md4all.translation.quality")
def main(argv: Sequence[str] | None = None) -> int:
    """Command line: the paired translation-quality table of a synthetic world."""
    parser = argparse.ArgumentParser(prog="python -m md4all.translation.quality",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world", type=Path, required=True,
                        help="the synthetic world's root (holding world.json)")
    parser.add_argument("--translation", action="append", default=None, metavar="NAME[=COND]",
                        help="a folder under translated/ and its target condition (default: "
                        "from the name's first word); repeatable; default: the world's own")
    parser.add_argument("--limit", type=int, default=64,
                        help="translated key frames, evenly spread (0: all; default 64)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the table here (.md) and the numbers beside it (.json)")
    parser.add_argument("--grid", type=Path, default=None,
                        help="also write a picture (.png) of 4 frames: source, truth, translations")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    targets = outputs(args.out) if args.out is not None else None
    if args.grid is not None and (args.grid.suffix.lower() != ".png" or args.grid.exists()):
        raise (FileExistsError if args.grid.exists() else ValueError)(
            f"--grid {args.grid}: expected a new .png file (refusing to overwrite)")
    translations = (None if args.translation is None
                    else [_parse_translation(t) for t in args.translation])
    result = evaluate_pairs(args.world, translations, args.limit or None,
                            progress=not args.no_progress)
    table = markdown(result)
    print(table, end="")
    if targets is not None:
        write_bytes_atomic(targets[0], table.encode(), overwrite=False)
        text = json.dumps(_json_ready(result), indent=1, allow_nan=False) + "\n"
        write_bytes_atomic(targets[1], text.encode(), overwrite=False)
        log.info("wrote %s and %s", *targets)
    if args.grid is not None:
        save_depth_grid(args.grid, *comparison_rows(args.world, translations))
        log.info("wrote %s", args.grid)
    return 0


if __name__ == "__main__":
    sys.exit(main())
