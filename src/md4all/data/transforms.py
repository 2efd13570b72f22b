"""Per-sample transforms: raw reader item -> the batch contract of :mod:`md4all.data.keys`.

A reader returns numpy images at their original resolution (``IMAGE``: ``{fid: uint8 [H,W,3]}``)
and ``K`` at that resolution. :class:`SampleTransform` resizes the frames to the network size,
scales ``K`` to match, converts to tensors and builds the depth-net and pose-net inputs with one
colour jitter per sample (spec §4, §5.1, §5.2). The clean ``IMAGE`` frames are never augmented.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import kornia
import numpy as np
import torch
from torch import Tensor

from md4all.data import keys
from md4all.data.augment import HeavyNoise, RandomErasing
from md4all.data.mixing import ConditionMixer, translated_path
from md4all.geometry.camera import scale_intrinsics
from md4all.io import read_image


def resize_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Resize an ``[H,W,3]`` uint8 image; area interpolation when shrinking (anti-aliased)."""
    if image.shape[:2] == (height, width):
        return image
    shrinking = height < image.shape[0] or width < image.shape[1]
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    return cv2.resize(image, (width, height), interpolation=interpolation)


def to_tensor_image(image: np.ndarray) -> Tensor:
    """``[H,W,3]`` uint8 -> ``[3,H,W]`` float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)


def _gray(image: Tensor) -> Tensor:
    """ITU-R 601 luma of ``[...,3,H,W]`` -> ``[...,1,H,W]``."""
    r, g, b = image.unbind(-3)
    return (0.299 * r + 0.587 * g + 0.114 * b).unsqueeze(-3)


@dataclass(frozen=True)
class JitterFactors:
    """One colour-jitter draw: multiplicative brightness/contrast/saturation, hue shift in turns."""

    brightness: float = 1.0
    contrast: float = 1.0
    saturation: float = 1.0
    hue: float = 0.0


def apply_color_jitter(image: Tensor, f: JitterFactors) -> Tensor:
    """Brightness -> contrast -> saturation -> hue, torchvision's maths, on ``[...,3,H,W]`` in [0,1].

    Stack several frames into one ``[N,3,H,W]`` tensor to jitter them with one call (faster).
    """
    out = (image * f.brightness).clamp(0.0, 1.0)
    mean_gray = _gray(out).mean(dim=(-3, -2, -1), keepdim=True)
    out = (f.contrast * out + (1.0 - f.contrast) * mean_gray).clamp(0.0, 1.0)
    out = (f.saturation * out + (1.0 - f.saturation) * _gray(out)).clamp(0.0, 1.0)
    if f.hue != 0.0:
        flat = out.reshape(-1, *out.shape[-3:])
        hsv = kornia.color.rgb_to_hsv(flat)
        hue = torch.remainder(hsv[:, :1] + 2.0 * math.pi * f.hue, 2.0 * math.pi)
        out = kornia.color.hsv_to_rgb(torch.cat([hue, hsv[:, 1:]], dim=1)).clamp(0.0, 1.0)
        out = out.reshape(image.shape)
    return out


class ColorJitter:
    """Draws :class:`JitterFactors` uniformly from the configured ranges (spec §5.2).

    Args:
        probability: chance that a sample is jittered at all (the authors: 1.0).
        brightness, contrast, saturation: ``(low, high)`` multiplicative ranges.
        hue: ``(low, high)`` hue shift as a fraction of the colour circle, within [-0.5, 0.5].
    """

    def __init__(
        self,
        probability: float = 1.0,
        brightness: Sequence[float] = (0.8, 1.2),
        contrast: Sequence[float] = (0.8, 1.2),
        saturation: Sequence[float] = (0.8, 1.2),
        hue: Sequence[float] = (-0.05, 0.05),
    ) -> None:
        for name, value in (
            ("brightness", brightness),
            ("contrast", contrast),
            ("saturation", saturation),
            ("hue", hue),
        ):
            if len(value) != 2 or value[0] > value[1]:
                raise ValueError(f"color_jitter.{name} must be [low, high], got {list(value)}")
        if not -0.5 <= hue[0] <= hue[1] <= 0.5:
            raise ValueError(f"color_jitter.hue must lie in [-0.5, 0.5], got {list(hue)}")
        self.probability = probability
        self.ranges = (tuple(brightness), tuple(contrast), tuple(saturation), tuple(hue))

    def draw(self, generator: torch.Generator | None = None) -> JitterFactors:
        """One set of factors (identity with probability ``1 - probability``)."""
        u = torch.rand(5, generator=generator).tolist()
        if u[0] >= self.probability:
            return JitterFactors()
        values = [lo + (hi - lo) * r for (lo, hi), r in zip(self.ranges, u[1:], strict=True)]
        return JitterFactors(*values)


class SampleTransform:
    """Raw reader item -> batch-contract sample at ``height x width`` (see :mod:`keys`).

    Order (spec §4): resize -> condition mixing of the depth input -> erasing of translated
    inputs -> colour jitter (one draw for all frames and both nets) -> heavy noise (one pattern
    per frame, shared by the depth and pose input of that frame). ``IMAGE`` stays clean.

    Args:
        height, width: network input size.
        color_jitter: augmentation of the depth and pose inputs (``None``: none, as for eval).
        mixer: swaps the depth input for a translation (``None``: never, the baseline).
        noise: heavy noise (``None``: none).
        erasing: random erasing of translated depth inputs (``None``: none).
    """

    def __init__(
        self,
        height: int,
        width: int,
        color_jitter: ColorJitter | None = None,
        mixer: ConditionMixer | None = None,
        noise: HeavyNoise | None = None,
        erasing: RandomErasing | None = None,
    ) -> None:
        self.height = height
        self.width = width
        self.color_jitter = color_jitter
        self.mixer = mixer if mixer is not None and mixer.enabled else None
        self.noise = noise
        self.erasing = erasing

    def _translated_tensor(self, image: np.ndarray, filename: str, condition: str) -> Tensor:
        if image.shape[:2] != (self.height, self.width):
            raise ValueError(
                f"translated image for {filename} ({condition}) is {image.shape[1]}x"
                f"{image.shape[0]}, expected the network size {self.width}x{self.height} "
                "(spec §2.9: translations are stored resized)"
            )
        return to_tensor_image(image)

    def depth_input(self, item: dict, easy: Tensor) -> tuple[Tensor, str, str | None]:
        """The depth net's key-frame input before jitter, its condition label, the translation."""
        condition = item[keys.CONDITION]
        if self.mixer is None:
            return easy, condition, None
        choice = self.mixer.choose()
        if choice is None:
            return easy, condition, None
        translated = self.mixer.translated_input(item[keys.DATAROOT], item[keys.FILENAME][0],
                                                 choice, condition)
        if translated is None:
            return easy, condition, None
        image, label = translated
        return self._translated_tensor(image, item[keys.FILENAME][0], choice), label, choice

    def translated_context(self, item: dict, choice: str, key_frame: Tensor) -> dict[int, Tensor]:
        """All frames of ``item`` translated to ``choice`` (ablations A2/A6/A7), ``[3,H,W]`` each."""
        frames = {0: key_frame}
        for fid, filename in item[keys.FILENAME].items():
            if fid != 0:
                path = translated_path(item[keys.DATAROOT], choice, filename)
                frames[fid] = self._translated_tensor(read_image(path), filename, choice)
        return frames

    def __call__(self, item: dict) -> dict:
        frames = item[keys.IMAGE]
        h0, w0 = frames[0].shape[:2]
        images = {
            fid: to_tensor_image(resize_image(img, self.height, self.width))
            for fid, img in frames.items()
        }
        K = scale_intrinsics(item[keys.K], self.width / w0, self.height / h0)
        depth_input, input_condition, choice = self.depth_input(item, images[0])
        is_translated = choice is not None
        images_easy = pose_sources = images
        if is_translated and self.mixer is not None and self.mixer.translates_context:
            translated = self.translated_context(item, choice, depth_input)
            pose_sources = translated if self.mixer.translate_pose else images
            images = translated if self.mixer.translate_targets else images
        if is_translated and self.erasing is not None:
            depth_input = self.erasing(depth_input)
        factors = self.color_jitter.draw() if self.color_jitter is not None else JitterFactors()
        fids = list(pose_sources)
        shared = depth_input is pose_sources[0]  # the easy key frame: jitter it once
        stacked = [pose_sources[fid] for fid in fids] + ([] if shared else [depth_input])
        jittered = apply_color_jitter(torch.stack(stacked), factors).unbind(0)
        pose_inputs = dict(zip(fids, jittered[: len(fids)], strict=True))
        depth_input = pose_inputs[0] if shared else jittered[-1]
        if self.noise is not None and torch.rand(()).item() < self.noise.probability:
            for fid in pose_inputs:
                pattern = self.noise.pattern(pose_inputs[fid].shape)
                pose_inputs[fid] = self.noise.apply(pose_inputs[fid], pattern)
                if fid == 0:
                    depth_input = self.noise.apply(depth_input, pattern)
        condition = item[keys.CONDITION]
        sample = {
            keys.IMAGE: images,
            keys.IMAGE_POSE: pose_inputs,
            keys.IMAGE_INPUT: depth_input,
            keys.CONDITION: condition,
            keys.INPUT_CONDITION: input_condition,
            keys.POSE_CONDITION: input_condition if pose_sources is not images_easy else condition,
            keys.IS_TRANSLATED: torch.tensor(is_translated),
            keys.K: torch.from_numpy(K).float(),
            keys.INV_K: torch.from_numpy(np.linalg.inv(K)).float(),
            keys.SAMPLE_ID: item[keys.SAMPLE_ID],
        }
        for key in (keys.FILENAME, keys.DATAROOT):
            if key in item:
                sample[key] = item[key]
        if keys.POSE_GT in item:
            sample[keys.POSE_GT] = {
                fid: torch.as_tensor(np.asarray(T), dtype=torch.float32)
                for fid, T in item[keys.POSE_GT].items()
            }
        if keys.DEPTH_GT in item:
            sample[keys.DEPTH_GT] = torch.as_tensor(
                np.asarray(item[keys.DEPTH_GT]), dtype=torch.float32
            )
        return sample
