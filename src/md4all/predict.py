"""Depth for your own images and videos: ``python -m md4all.predict MODEL INPUT... --out DIR``.

``MODEL`` is a training checkpoint (``.ckpt`` or run folder, also converted authors'
checkpoints) or an exported model (``.onnx``, TorchScript ``.pt``, AOTInductor ``.pt2``; see
``md4all.deploy.export``).
``INPUT`` is any mix of image files, folders (searched recursively for images and videos), glob
patterns (``'frames/*.jpg'``, ``'**'`` recursive) and video files (read with OpenCV).

Per frame, next to each other under ``--out``:

- ``<name>_depth.npy``: depth in metres, float32 ``[H,W]``;
- ``<name>_depth_mm.png``: 16-bit PNG, depth in millimetres (rounded; clipped to 65535, i.e.
  depths beyond 65.535 m read 65535);
- ``<name>_depth_color.png`` (or ``.jpg``): the colourised depth, with ``--side-by-side`` to the
  right of the input.

An image ``a/b.jpg`` found in the folder ``a`` is written as ``<out>/b_*``, sub-folders keep
their relative path; a video ``clip.mp4`` gives ``<out>/clip/<frame index:06d>_*``. Images are
resized to the network input (``--height/--width``; default: the model's training size, else
320x576), optionally after ``--crop``; outputs have the network size unless
``--full-resolution``. A time-dependent ("daytime") model needs ``--condition day|night``.
Existing outputs are never replaced without ``--overwrite`` (frames whose outputs all exist are
skipped, so an interrupted run resumes).

With ``--video-out`` every video ``clip.mp4`` also gives ``<out>/clip_depth.mp4`` (MPEG-4,
``mp4v``, at the input's frame rate / ``--every``): the ``_depth_color`` frames, in order, exactly
the frames predicted (``--every``, ``--max-frames``), streamed into a hidden temporary file next to
it that is renamed when the clip is done, so a killed run leaves no partial video under that name.
An existing video is kept (with a warning) unless ``--overwrite``; a clip whose video is still to
be written is predicted in full even where its per-frame files exist (those are kept). MPEG-4
needs even sizes: an odd last row or column is cut off. Images get no video (a warning).

With ``--temporal --intrinsics FX FY CX CY`` (pixels of the frame after ``--crop``) each frame's
depth is fused with the previous frame's (fused) depth and, with ``--lag 1`` (the default), the
next frame's prediction of the same video or image folder, carried over by the pose net of the
checkpoint (a DD student: its teacher's; or ``--pose-checkpoint``), as the streaming
:class:`md4all.temporal.TemporalDepth` does; a gap in the frame numbers (a video's
index, the last number of an image's name) of more than ``--max-gap`` (default 1.5 x
``--every``) restarts the fusion. The depth files hold the fused depth; the colour image shows
input | per-frame | fused. Frames are predicted one at a time, in order.
"""

from __future__ import annotations

import argparse
import glob
import logging
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from tqdm import tqdm

from md4all import runs
from md4all.cli import entry_point
from md4all.data.transforms import resize_image
from md4all.deploy.model import (
    CONDITIONS,
    DEFAULT_SIZE,
    DeployedDepthNet,
    check_input_size,
    checkpoint_input_size,
    load_depth_net,
)
from md4all.deploy.runtime import EXPORTED_SUFFIXES, load_exported
from md4all.deploy.temporal import SequenceFusion, TemporalOptions, load_pose_fn
from md4all.io import VideoReadError, read_image, video_header
from md4all.speed import inference_layout
from md4all.temporal import DEFAULT_FUSION, FusedFrame, FusionOptions
from md4all.viz.colormap import COLORMAPS
from md4all.viz.depth_outputs import (  # noqa: F401 - depth_to_millimetres: part of the API
    OutputOptions,
    depth_to_millimetres,
    output_paths,
    save_frame,
    video_output_path,
)
from md4all.viz.video import DepthVideo

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
OUTPUT_SUFFIXES = ("_depth.npy", "_depth_mm.png", "_depth_color")


class PredictError(ValueError):
    """Bad inputs or options (the message names the file or option)."""


# --------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class Source:
    """One input: an image file or a video; ``stem`` is its output name under ``--out``."""

    path: Path
    stem: Path
    is_video: bool


def _kind(path: Path) -> str | None:
    suffix = path.suffix.lower()
    return "image" if suffix in IMAGE_SUFFIXES else "video" if suffix in VIDEO_SUFFIXES else None


def _inside(path: Path, folder: Path | None) -> bool:
    if folder is None:
        return False
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def find_sources(inputs: Sequence[str | Path], out_dir: Path | None = None) -> list[Source]:
    """Expand files, folders and glob patterns into image and video sources.

    Folders are searched recursively (files under ``out_dir`` are left out, so outputs never
    become inputs). Every source gets a distinct output stem.

    Raises:
        PredictError: an input that matches nothing, an unsupported file type, or two inputs
            that would write the same outputs.
    """
    sources: list[Source] = []
    for raw in inputs:
        text = str(raw)
        path = Path(text).expanduser()
        if path.is_dir():
            found = sorted(p for p in path.rglob("*") if p.is_file() and _kind(p)
                           and not _inside(p, out_dir) and not p.name.startswith("."))
            if not found:
                raise PredictError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)}) or videos "
                                   f"({', '.join(VIDEO_SUFFIXES)}) in this folder")
            sources += [Source(p, p.relative_to(path).with_suffix(""), _kind(p) == "video")
                        for p in found]
        elif path.is_file():
            if _kind(path) is None:
                raise PredictError(f"{path}: not an image ({', '.join(IMAGE_SUFFIXES)}) or "
                                   f"video ({', '.join(VIDEO_SUFFIXES)})")
            sources.append(Source(path, Path(path.stem), _kind(path) == "video"))
        elif glob.has_magic(text):
            found = sorted(Path(p) for p in glob.glob(str(path), recursive=True))
            found = [p for p in found if p.is_file() and _kind(p) and not _inside(p, out_dir)]
            if not found:
                raise PredictError(f"{text}: the pattern matches no image or video file")
            sources += [Source(p, Path(p.stem), _kind(p) == "video") for p in found]
        else:
            raise PredictError(f"{text}: no such file or folder")
    seen: dict[tuple[Path, bool], Path] = {}  # a video writes <stem>/..., an image <stem>_*
    for source in sources:
        key = (source.stem, source.is_video)
        if key in seen and seen[key] != source.path:
            raise PredictError(f"{seen[key]} and {source.path} would write the same outputs "
                               f"({source.stem}): predict them into separate --out folders or "
                               "pass their parent folder")
        seen[key] = source.path
    return list({s.path: s for s in sources}.values())  # the same file given twice: once


@dataclass
class Frame:
    """One frame of ``source``: its output stem (relative to ``--out``) and RGB ``[H,W,3]``
    uint8, or None when it is not wanted (its outputs exist; it is then not decoded)."""

    stem: Path
    rgb: np.ndarray | None
    source: Source


def iter_frames(sources: Sequence[Source], every: int = 1, max_frames: int | None = None,
                wanted: Callable[[Source, Path], bool] | None = None) -> Iterator[Frame]:
    """The frames of every source in order: one per image, ``index % every == 0`` of videos
    (at most ``max_frames`` per video). Frames that ``wanted(source, stem)`` rejects come
    without pixels."""
    for source in sources:
        if not source.is_video:
            keep = wanted is None or wanted(source, source.stem)
            yield Frame(source.stem, read_image(source.path) if keep else None, source)
            continue
        capture = cv2.VideoCapture(str(source.path))
        if not capture.isOpened():
            raise PredictError(f"{source.path}: OpenCV cannot open this video")
        try:
            index = taken = 0
            while max_frames is None or taken < max_frames:
                if not capture.grab():
                    break
                if index % every == 0:
                    stem = source.stem / f"{index:06d}"
                    rgb = None
                    if wanted is None or wanted(source, stem):
                        ok, bgr = capture.retrieve()
                        if not ok:
                            raise PredictError(f"{source.path}: frame {index} cannot be decoded")
                        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                    yield Frame(stem, rgb, source)
                    taken += 1
                index += 1
        finally:
            capture.release()
        if index == 0:
            raise PredictError(f"{source.path}: no frame could be decoded")


def count_frames(sources: Sequence[Source], every: int, max_frames: int | None) -> int | None:
    """Total frames :func:`iter_frames` yields, or None if a video's length is unknown."""
    total = 0
    for source in sources:
        if not source.is_video:
            total += 1
            continue
        try:
            count = video_header(source.path)[0]
        except VideoReadError:  # iter_frames reports it
            return None
        if count is None:
            return None
        taken = (count + every - 1) // every
        total += taken if max_frames is None else min(taken, max_frames)
    return total


# --------------------------------------------------------------------------- model
@dataclass
class Predictor:
    """A depth model: ``run(images [B,3,H,W] float32 in [0,1]) -> depth (m) [B,1,H,W]``."""

    run: Callable[[Tensor], Tensor]
    input_size: tuple[int, int]
    min_depth: float
    max_depth: float
    device: torch.device
    description: str


def resolve_device(device: str) -> torch.device:
    """``--device``: ``auto`` picks CUDA when available (:func:`md4all.runs.resolve_device`)."""
    try:
        return runs.resolve_device(device, "--device")
    except ValueError as error:
        raise PredictError(str(error)) from error


def load_predictor(model: str | Path, device: str = "auto", condition: str | None = None,
                   input_size: Sequence[int] | None = None,
                   threads: int | None = None) -> Predictor:
    """A :class:`Predictor` from a checkpoint or run folder, or an exported ``.onnx``, ``.pt`` or
    ``.pt2`` file.

    Args:
        condition: ``day``/``night`` for a daytime-normalised model (checkpoints choose the
            statistics with it; an exported model must have been exported for it).
        input_size: ``(H, W)``; default the model's (exported: fixed; checkpoint: its training
            size, else 320x576).
    """
    path = Path(model)
    torch_device = resolve_device(device)
    suffix = path.suffix.lower()
    if path.is_file() and suffix in EXPORTED_SUFFIXES:
        runner = load_exported(path, str(torch_device), threads)
        info = runner.info
        if condition is not None and info.condition is None:
            log.warning("--condition %s ignored: %s normalises with mode %r", condition, path,
                        info.normalization)
        elif condition is not None and condition != info.condition:
            raise PredictError(f"{path} was exported for {info.condition}: export it again "
                               f"with --condition {condition}")
        size = tuple(info.input_size)
        if input_size is not None and tuple(check_input_size(input_size)) != size:
            if info.format in ("onnx", "aoti"):
                raise PredictError(f"{path} takes {size[0]}x{size[1]} (HxW) inputs: export it "
                                   "again with --height/--width")
            size = check_input_size(input_size)
        what = f"{path.name} ({info.format}, {info.normalization}"
        what += f" for {info.condition})" if info.condition else ")"
        return Predictor(runner, size, info.min_depth, info.max_depth, torch_device, what)
    if suffix in EXPORTED_SUFFIXES and not path.exists():
        raise FileNotFoundError(f"exported model not found: {path}")
    depth_net = load_depth_net(path)
    deployed = DeployedDepthNet(depth_net, condition).to(torch_device)
    if condition is not None and deployed.condition is None:
        log.warning("--condition %s ignored: the depth net normalises with mode %r", condition,
                    deployed.normalization)
    if input_size is not None:
        size = check_input_size(input_size)
    else:
        size = checkpoint_input_size(path) or DEFAULT_SIZE
    what = f"{path} ({deployed.normalization}"
    what += f" for {deployed.condition})" if deployed.condition else ")"

    # on the CPU the faster of NCHW and channels_last here (timed once, cached; same values)
    layout = inference_layout(deployed, size, torch_device)
    deployed = deployed.to(memory_format=layout)

    @torch.inference_mode()
    def run(images: Tensor) -> Tensor:
        return deployed(images.to(torch_device).contiguous(memory_format=layout)).contiguous()

    return Predictor(run, size, deployed.min_depth, deployed.max_depth, torch_device, what)


# --------------------------------------------------------------------------- outputs
def crop_image(rgb: np.ndarray, crop: Sequence[int] | None) -> np.ndarray:
    """``rgb[top:top+height, left:left+width]``; a box beyond the image is an error."""
    if crop is None:
        return rgb
    top, left, height, width = (int(v) for v in crop)
    if top < 0 or left < 0 or height < 1 or width < 1 or top + height > rgb.shape[0] or \
            left + width > rgb.shape[1]:
        raise PredictError(f"--crop {top} {left} {height} {width} does not fit a "
                           f"{rgb.shape[0]}x{rgb.shape[1]} (HxW) frame")
    return rgb[top:top + height, left:left + width]


def _clip_fps(clip: Path) -> float:
    """The frame rate OpenCV reports for ``clip``; 30 (with a warning) when it reports none."""
    fps = video_header(clip)[1]
    if fps is None:
        log.warning("%s: OpenCV reports no frame rate; its depth video is written at "
                    "30 / --every fps", clip)
        return 30.0
    return fps


# --------------------------------------------------------------------------- driver
@dataclass
class PredictSummary:
    frames: int = 0
    written: int = 0
    skipped: int = 0
    videos: int = 0


def predict(model: str | Path, inputs: Sequence[str | Path], out_dir: str | Path, *,
            batch_size: int = 8, device: str = "auto", condition: str | None = None,
            input_size: Sequence[int] | None = None, crop: Sequence[int] | None = None,
            every: int = 1, max_frames: int | None = None, threads: int | None = None,
            options: OutputOptions | None = None, progress: bool = True,
            temporal: TemporalOptions | None = None) -> PredictSummary:
    """Predict depth for every frame of ``inputs`` into ``out_dir`` (see the module docstring).

    With ``temporal`` each frame is fused with the previous one of its video or image folder
    (:class:`md4all.temporal.TemporalDepth`, one stream at a time, frames in order).

    Returns:
        Counts of frames seen, frames written, frames skipped (outputs existed) and depth videos
        written (``options.video_out``).
    """
    options = options or OutputOptions()
    if batch_size < 1 or every < 1 or (max_frames is not None and max_frames < 1):
        raise PredictError("--batch-size, --every and --max-frames must be >= 1")
    if options.color_format not in ("png", "jpg"):
        raise PredictError(f"color format must be png or jpg, got {options.color_format!r}")
    if options.cmap not in COLORMAPS:
        raise PredictError(f"--cmap must be one of {sorted(COLORMAPS)}, got {options.cmap!r}")
    if options.color_scale not in ("frame", "fixed"):
        raise PredictError(f"--color-scale must be frame or fixed, got {options.color_scale!r}")
    if threads is not None:
        torch.set_num_threads(threads)
    out_dir = Path(out_dir)
    sources = find_sources(inputs, out_dir)
    videos: dict[Path, DepthVideo] = {}  # source path -> its depth video still to be written
    if options.video_out:
        images = sum(not s.is_video for s in sources)
        if images:
            log.warning("--video-out: only videos give a depth video; the %d image inputs get "
                        "per-frame outputs only", images)
        for source in (s for s in sources if s.is_video):
            path = video_output_path(out_dir, source.stem)
            if path.exists() and not options.overwrite:
                log.warning("%s exists: kept (pass --overwrite to replace it)", path)
            else:
                videos[source.path] = DepthVideo(path, _clip_fps(source.path) / every,
                                                 options.overwrite)
    predictor = load_predictor(model, device, condition, input_size, threads)
    height, width = predictor.input_size
    fusion = None
    if temporal is not None:
        try:
            pose_fn = load_pose_fn(model, temporal.pose_checkpoint, condition, predictor.device)
        except ValueError as error:
            raise PredictError(str(error)) from error
        fusion = SequenceFusion(predictor.run, pose_fn, temporal, (height, width), every)

    log.info("model: %s; input %dx%d (HxW); %d sources -> %s", predictor.description, height,
             width, len(sources), out_dir)
    summary = PredictSummary()
    pending: list[tuple[Future, Path]] = []  # (saving a frame, its source), in frame order
    writing: DepthVideo | None = None  # the depth video being written (one at a time)

    def finish_video() -> None:
        nonlocal writing
        if writing is not None:
            writing.close()
            summary.videos += 1
            writing = None

    def drain(keep: int) -> None:
        """Wait for the oldest saves until ``keep`` remain; their colour images go, in frame
        order, into their clip's depth video (finished when another source's frames come)."""
        nonlocal writing
        while len(pending) > keep:
            future, source = pending.pop(0)
            color = future.result()
            if writing is not None and videos.get(source) is not writing:
                finish_video()
            if source in videos:
                writing = videos[source]
                writing.write(color)

    bar = tqdm(total=count_frames(sources, every, max_frames), unit="frame",
               disable=not progress, desc="md4all.predict")

    def save(depth: Tensor, per_frame: Tensor | None, network_rgb: np.ndarray,
             shown_rgb: np.ndarray, paths: dict[str, Path], source: Path,
             pool: ThreadPoolExecutor) -> None:
        """Queue the outputs of one frame: ``depth [1,1,h,w]`` (and the unfused ``per_frame``
        of --temporal) at the network size, ``network_rgb`` / ``shown_rgb`` its input."""
        rgb = network_rgb
        if options.full_resolution:
            size = shown_rgb.shape[:2]
            depth = F.interpolate(depth, size=size, mode="bilinear", align_corners=True)
            if per_frame is not None:
                per_frame = F.interpolate(per_frame, size=size, mode="bilinear",
                                          align_corners=True)
            rgb = shown_rgb
        pending.append((pool.submit(save_frame, depth[0, 0].cpu().numpy(), rgb, paths, options,
                                    predictor.max_depth,
                                    None if per_frame is None else per_frame[0, 0].cpu().numpy()),
                        source))

    def save_fused(frames: list[FusedFrame], pool: ThreadPoolExecutor) -> None:
        """Queue the frames --temporal has finished (each tagged with its inputs)."""
        for frame in frames:
            save(frame.depth.float(), frame.per_frame.float(), *frame.tag, pool)

    def flush(batch: list[tuple[np.ndarray, dict[str, Path], Path, Path]],
              pool: ThreadPoolExecutor) -> None:
        if not batch:
            return
        shown = [crop_image(rgb, crop) for rgb, _, _, _ in batch]
        network = np.stack([resize_image(rgb, height, width) for rgb in shown])
        images = torch.from_numpy(network).permute(0, 3, 1, 2).float().div_(255.0)
        if fusion is None:
            depth = predictor.run(images).float()
            for index, (_, paths, source, _) in enumerate(batch):
                save(depth[index:index + 1], None, network[index], shown[index], paths, source,
                     pool)
        else:  # one frame at a time, in order; a video or an image folder is one sequence
            for index, (_, paths, source, stem) in enumerate(batch):
                sequence = source if source.suffix.lower() in VIDEO_SUFFIXES else source.parent
                save_fused(fusion.step(images[index:index + 1], sequence, stem,
                                       shown[index].shape[:2],
                                       tag=(network[index], shown[index], paths, source)), pool)
        summary.written += len(batch)
        bar.update(len(batch))
        batch.clear()
        drain(4 * batch_size)  # bound the encoded outputs held in memory

    def wanted(source: Source, stem: Path) -> bool:
        paths = output_paths(out_dir, stem, options.color_format).values()
        return options.overwrite or source.path in videos or not all(p.exists() for p in paths)

    # (rgb, outputs, source, stem); --temporal predicts one frame at a time, in order
    batch: list[tuple[np.ndarray, dict[str, Path], Path, Path]] = []
    if temporal is not None:
        batch_size = 1
    try:
        with ThreadPoolExecutor(max_workers=2) as pool:
            for frame in iter_frames(sources, every, max_frames, wanted):
                summary.frames += 1
                if frame.rgb is None:
                    summary.skipped += 1
                    bar.update(1)
                    continue
                batch.append((frame.rgb, output_paths(out_dir, frame.stem, options.color_format),
                              frame.source.path, frame.stem))
                if len(batch) == batch_size:
                    flush(batch, pool)
            flush(batch, pool)
            if fusion is not None:
                save_fused(fusion.finish(), pool)
            drain(0)
            finish_video()
    except BaseException:
        if writing is not None:  # no partial video is left behind
            writing.discard()
        raise
    finally:
        bar.close()
    if fusion is not None:
        log.info("--temporal: %s", fusion.speed())
    if summary.skipped:
        log.warning("%d of %d frames skipped: their outputs exist in %s (pass --overwrite to "
                    "replace them)", summary.skipped, summary.frames, out_dir)
    return summary


@entry_point("md4all.predict")
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m md4all.predict",
        description="Predict metric depth for images, folders, glob patterns and videos.")
    parser.add_argument("model", help="checkpoint (.ckpt), run folder, or exported .onnx / .pt / .pt2")
    parser.add_argument("inputs", nargs="+", help="image files, folders, glob patterns, videos")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--device", default="auto", help="auto (CUDA if available), cpu, cuda:N")
    parser.add_argument("--condition", choices=CONDITIONS, default=None,
                        help="day/night statistics of a time-dependent (daytime) normalisation")
    parser.add_argument("--height", type=int, default=None, help="network input height")
    parser.add_argument("--width", type=int, default=None, help="network input width")
    parser.add_argument("--crop", type=int, nargs=4, metavar=("TOP", "LEFT", "HEIGHT", "WIDTH"),
                        default=None, help="crop each frame before resizing (RobotCar: 0 0 768 "
                                           "1280)")
    parser.add_argument("--full-resolution", action="store_true",
                        help="upsample outputs to the (cropped) frame size")
    parser.add_argument("--side-by-side", action="store_true",
                        help="colour image = input | colourised depth")
    parser.add_argument("--color-format", choices=("png", "jpg"), default="png")
    parser.add_argument("--cmap", choices=sorted(COLORMAPS), default="magma")
    parser.add_argument("--color-scale", choices=("frame", "fixed"), default="frame",
                        help="frame: per-frame 95th percentile; fixed: 1 m .. max depth")
    parser.add_argument("--every", type=int, default=1, help="video: every N-th frame")
    parser.add_argument("--max-frames", type=int, default=None, help="video: at most N frames")
    parser.add_argument("--threads", type=int, default=None,
                        help="CPU threads (PyTorch and onnxruntime; default: all cores)")
    parser.add_argument("--video-out", action="store_true",
                        help="videos: also write <out>/<clip>_depth.mp4 of the colour frames "
                             "(mp4v, input fps / --every)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--temporal", action="store_true",
                        help="fuse each frame with the previous one by the pose net (video depth "
                             "that holds still; needs --intrinsics)")
    parser.add_argument("--intrinsics", type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"),
                        default=None, help="--temporal: the camera, in pixels of the (cropped) "
                                           "frame")
    parser.add_argument("--pose-checkpoint", default=None,
                        help="--temporal: the pose net's checkpoint (default: the model's own, "
                             "or its DD teacher's)")
    parser.add_argument("--max-gap", type=float, default=None,
                        help="--temporal: the largest frame-number step fused (default 1.5 x "
                             "--every)")
    defaults = DEFAULT_FUSION
    parser.add_argument("--prior-weight", type=float, default=defaults.prior_weight,
                        help="--temporal: the previous depth's weight where depth and colour "
                             "agree")
    parser.add_argument("--depth-tolerance", type=float, default=defaults.depth_tolerance,
                        help="--temporal: relative disagreement at which that weight is 1/e")
    parser.add_argument("--photo-tolerance", type=float, default=defaults.photo_tolerance,
                        help="--temporal: mean RGB error (0..1) at which that weight is 1/e")
    parser.add_argument("--pose-downscale", type=int, default=defaults.pose_downscale,
                        help="--temporal: the pose net sees the frames shrunk by this factor")
    parser.add_argument("--lag", type=int, default=defaults.lag, choices=(0, 1),
                        help="--temporal: 1 also fuses the next frame's depth; 0: causal")
    parser.add_argument("--pose-every", type=int, default=defaults.pose_every,
                        help="--temporal: the pose net on every n-th frame pair (1: all)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if (args.height is None) != (args.width is None):
        parser.error("give both --height and --width, or neither")
    options = OutputOptions(args.side_by_side, args.color_format, args.cmap, args.color_scale,
                            args.full_resolution, args.overwrite, args.video_out)
    temporal = None
    if args.temporal:
        if args.intrinsics is None:
            parser.error("--temporal needs --intrinsics FX FY CX CY (pixels of the frame after "
                         "--crop)")
        try:
            fusion = FusionOptions(args.prior_weight, args.depth_tolerance, args.photo_tolerance,
                                   args.pose_downscale, args.lag, args.pose_every)
        except ValueError as error:
            parser.error(str(error))
        temporal = TemporalOptions(tuple(args.intrinsics), fusion, args.max_gap,
                                   args.pose_checkpoint)
    summary = predict(
        args.model, args.inputs, args.out, batch_size=args.batch_size, device=args.device,
        condition=args.condition,
        input_size=None if args.height is None else (args.height, args.width),
        crop=args.crop, every=args.every, max_frames=args.max_frames, threads=args.threads,
        options=options, progress=not args.no_progress, temporal=temporal)
    print(f"{summary.written} frames written to {args.out}"
          + (f", {summary.skipped} skipped (outputs exist)" if summary.skipped else "")
          + (f", {summary.videos} depth videos" if options.video_out else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
