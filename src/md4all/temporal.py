"""Depth that holds still on video: pose-guided temporal fusion at prediction time.

The depth net predicts every frame on its own. :class:`TemporalDepth` carries the previous
frame's (fused) depth into the current frame with the relative camera pose and averages the two
per pixel (in log depth), weighted by

- ``prior_weight`` (how much of the past is kept where everything agrees),
- their agreement, ``exp(-(|d_prev - d| / d / depth_tolerance)^2)``, and
- the photometric error of the warp, ``exp(-(|I_prev(warped) - I|_1 / photo_tolerance)^2)``:

occlusions, moving objects and a wrong pose disagree in depth or in colour and fall back to
the current prediction. It is a recursive filter with constant memory (one image and one depth
map); a gap in time (a dropped frame, a new clip) restarts it.

    >>> import torch
    >>> K = torch.tensor([[20.0, 0, 11.5, 0], [0, 20.0, 7.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    >>> stream = TemporalDepth(lambda image: torch.full((1, 1, 16, 24), 5.0),
    ...                        lambda key, ref: torch.eye(4)[None], K)
    >>> float(stream.step(torch.rand(3, 16, 24)).mean())
    5.0
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from md4all.geometry.pose import invert_pose
from md4all.geometry.warping import resample_depth, warp_image

#: ``depth_fn(images [1,3,H,W] in [0,1]) -> depth [1,1,H,W]`` in metres.
DepthFn = Callable[[Tensor], Tensor]
#: ``pose_fn(earlier [1,3,H,W], later [1,3,H,W]) -> [1,4,4]``, earlier camera -> later camera:
#: a :class:`md4all.models.pose.PoseNet` fed in time order, which both of md4all's training
#: orders teach (the authors' ``[key, next]``; Monodepth2's ``[prev, key]``, inverted). A net
#: trained in Monodepth2's order (the synthetic preset) never sees the reverse and answers
#: ``[key, prev]`` with forward motion too.
PoseFn = Callable[[Tensor, Tensor], Tensor]


@dataclass(frozen=True)
class FusionOptions:
    """The weights of :func:`fuse_depth`.

    Attributes:
        prior_weight: the previous depth's weight where depth and colour agree (0: no fusion).
        depth_tolerance: relative depth disagreement at which the weight falls to ``1/e``.
        photo_tolerance: mean absolute RGB error (images in [0, 1]) at which it falls to ``1/e``.
        pose_downscale: the pose net sees both frames shrunk by this factor (area): 2 makes it
            ~4x cheaper (measured 5.8 -> 2.2 ms at 128x64, channels_last, AMD EPYC) at the same
            fused TCE and flicker on the synthetic world's test split.
    """

    prior_weight: float = 0.6
    depth_tolerance: float = 0.15
    photo_tolerance: float = 0.1
    pose_downscale: int = 2

    def __post_init__(self) -> None:
        if not 0.0 <= self.prior_weight < 1.0:
            raise ValueError(f"prior_weight must be in [0, 1), got {self.prior_weight}")
        for name in ("depth_tolerance", "photo_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if isinstance(self.pose_downscale, bool) or int(self.pose_downscale) != self.pose_downscale \
                or self.pose_downscale < 1:
            raise ValueError(f"pose_downscale must be a positive integer, got {self.pose_downscale}")


#: The fusion of ``md4all.evaluate eval.temporal=true`` (conf/evaluate.yaml ``eval.fusion``).
DEFAULT_FUSION = FusionOptions()


def fuse_depth(depth: Tensor, image: Tensor, prev_depth: Tensor, prev_image: Tensor, T: Tensor,
               K: Tensor, inv_K: Tensor, options: FusionOptions = DEFAULT_FUSION
               ) -> tuple[Tensor, Tensor]:
    """The current depth fused with the previous frame's, carried over by the pose ``T``.

    Args:
        depth, prev_depth: ``[B,1,H,W]`` depth of the current and the previous frame, metres.
        image, prev_image: ``[B,3,H,W]`` the two frames in [0, 1].
        T: ``[B,4,4]`` pose current camera -> previous camera.
        K, inv_K: ``[B,4,4]`` intrinsics at this size and inverse.
        options: the weights.

    Returns:
        ``(fused [B,1,H,W], weight [B,1,H,W])``: ``exp(w log d_prev' + (1 - w) log d)``, with
        ``d_prev'`` the previous depth seen from the current camera and ``w`` its weight (0
        where the previous frame does not see the pixel).
    """
    carried, valid = resample_depth(prev_depth, depth, T, K, inv_K)
    warped_image = warp_image(prev_image, depth, T, K, inv_K, padding_mode="border")
    photo = (warped_image - image).abs().mean(dim=1, keepdim=True)
    disagreement = (carried - depth).abs() / depth
    weight = (options.prior_weight * valid.to(depth.dtype)
              * torch.exp(-(disagreement / options.depth_tolerance) ** 2)
              * torch.exp(-(photo / options.photo_tolerance) ** 2))
    log_carried = torch.log(torch.where(valid, carried, depth))
    fused = torch.exp(weight * log_carried + (1.0 - weight) * torch.log(depth))
    return fused, weight


class TemporalDepth:
    """Streaming fused depth for a camera: ``step(frame) -> depth``, constant memory.

    Args:
        depth_fn: the per-frame predictor, ``[1,3,H,W] -> [1,1,H,W]`` metres.
        pose_fn: relative pose in time order, ``(earlier, later) -> [1,4,4]`` earlier camera
            -> later camera (:data:`PoseFn`).
        K: ``[4,4]`` (or ``[3,3]``) intrinsics at the network size ``H x W``.
        options: the fusion weights.
        max_gap: the longest time between two frames that are fused (the units of the
            ``timestamp`` passed to :meth:`step`); ``None``: every step continues the stream.

    After :meth:`step`, :attr:`per_frame` holds the unfused prediction and :attr:`weight` the
    previous depth's weight per pixel (``None`` on a first frame).
    """

    def __init__(self, depth_fn: DepthFn, pose_fn: PoseFn, K: Tensor,
                 options: FusionOptions = DEFAULT_FUSION, max_gap: float | None = None) -> None:
        K = torch.as_tensor(K, dtype=torch.float32)
        if K.shape == (3, 3):
            K = torch.block_diag(K, torch.ones(1))
        if K.shape != (4, 4):
            raise ValueError(f"K must be [4,4] or [3,3] intrinsics, got {list(K.shape)}")
        if max_gap is not None and not max_gap > 0:
            raise ValueError(f"max_gap must be > 0 (or None), got {max_gap}")
        self.depth_fn, self.pose_fn, self.options, self.max_gap = depth_fn, pose_fn, options, max_gap
        self.K = K[None]
        self.inv_K = torch.linalg.inv(self.K)
        self.per_frame: Tensor | None = None
        self.weight: Tensor | None = None
        self.reset()

    def _pose_inputs(self, earlier: Tensor, later: Tensor) -> tuple[Tensor, Tensor]:
        """The pose net's inputs: both frames shrunk by ``options.pose_downscale``."""
        factor = int(self.options.pose_downscale)
        if factor == 1:
            return earlier, later
        return (F.interpolate(earlier, scale_factor=1.0 / factor, mode="area"),
                F.interpolate(later, scale_factor=1.0 / factor, mode="area"))

    def reset(self) -> None:
        """Forget the past: the next frame is predicted on its own."""
        self._image: Tensor | None = None
        self._depth: Tensor | None = None
        self._time: float | None = None

    def step(self, frame: Tensor, timestamp: float | None = None) -> Tensor:
        """The fused depth ``[1,1,H,W]`` of the next frame ``[3,H,W]`` or ``[1,3,H,W]`` in [0, 1].

        A frame more than ``max_gap`` after the previous one (both with a ``timestamp``), or
        one of another size, starts the stream again.
        """
        image = frame[None] if frame.dim() == 3 else frame
        if image.dim() != 4 or image.shape[:2] != (1, 3):
            raise ValueError(f"frame must be [3,H,W] or [1,3,H,W], got {list(frame.shape)}")
        gap = (self.max_gap is not None and timestamp is not None and self._time is not None
               and timestamp - self._time > self.max_gap)
        if gap or (self._image is not None and self._image.shape != image.shape):
            self.reset()
        with torch.inference_mode():
            depth = self.depth_fn(image)
            self.per_frame, self.weight = depth, None
            if self._image is not None:
                K = self.K.to(device=depth.device, dtype=depth.dtype)
                inv_K = self.inv_K.to(device=depth.device, dtype=depth.dtype)
                T = invert_pose(self.pose_fn(*self._pose_inputs(self._image, image)))
                depth, self.weight = fuse_depth(depth, image, self._depth, self._image, T, K,
                                                inv_K, self.options)
        self._image, self._depth, self._time = image, depth, timestamp
        return depth
