"""Depth that holds still on video: pose-guided temporal fusion at prediction time.

The depth net predicts every frame on its own. :class:`TemporalDepth` carries a neighbouring
frame's depth into the current frame with the relative camera pose and averages the two per
pixel (in log depth), weighted by

- ``prior_weight`` (how much of the neighbour is kept where everything agrees),
- their agreement, ``exp(-(|d_prev - d| / d / depth_tolerance)^2)``, and
- the photometric error of the warp, ``exp(-(|I_prev(warped) - I|_1 / photo_tolerance)^2)``:

occlusions, moving objects and a wrong pose disagree in depth or in colour and fall back to
the frame's own prediction. The past comes in through a recursive filter (the previous frame's
fused depth); with ``lag=1`` (the default) each frame also takes in the next frame's
prediction and is returned one step later: driving forward, the next frame sees every point
closer, and its depth is the better one (on the synthetic world's test split the past alone
costs 1.6-2.7 % AbsRel at the weights that halve the flicker, past and next gain 0.2-1.5 %).
``lag=0`` is causal (a frame's depth is returned at once). Memory is constant: one frame, its
prediction and its fused depth. A gap in time (a dropped frame, a new clip) restarts it.

    >>> import torch
    >>> K = torch.tensor([[20.0, 0, 11.5, 0], [0, 20.0, 7.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    >>> stream = TemporalDepth(lambda image: torch.full((1, 1, 16, 24), 5.0),
    ...                        lambda key, ref: torch.eye(4)[None], K)
    >>> stream.step(torch.rand(3, 16, 24), tag="frame 0")  # lag=1: nothing yet
    []
    >>> [(out.tag, float(out.depth.mean())) for out in stream.step(torch.rand(3, 16, 24))]
    [('frame 0', 5.0)]
    >>> [out.tag for out in stream.flush()]  # the end of the video: the last frame
    [None]
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from md4all.geometry.pose import invert_pose
from md4all.geometry.warping import resample_view
from md4all.trim import trim_padding_taps

#: ``depth_fn(images [1,3,H,W] in [0,1]) -> depth [1,1,H,W]`` in metres.
DepthFn = Callable[[Tensor], Tensor]
#: ``pose_fn(earlier [1,3,H,W], later [1,3,H,W]) -> [1,4,4]``, earlier camera -> later camera:
#: a :class:`md4all.models.pose.PoseNet` fed in time order, which both of md4all's training
#: orders teach (the authors' ``[key, next]``; Monodepth2's ``[prev, key]``, inverted). A net
#: trained in Monodepth2's order (the synthetic preset) never sees the reverse and answers
#: ``[key, prev]`` with forward motion too.
PoseFn = Callable[[Tensor, Tensor], Tensor]


class FrozenPose:
    """A relative pose net for one condition as a :data:`PoseFn`, traced and frozen (conv and
    batch norm folded, oneDNN on the CPU) per input size at its first call, its convolutions
    trimmed to the kernel taps that meet their input at that size
    (:func:`md4all.trim.trim_padding_taps`); channels_last on the CPU. The same poses to
    float rounding. Measured in the fused step at 128x64 (quarter-size pose input, the bench's
    pose net, AMD EPYC, 2 cores): eager 2.6 ms, frozen 1.46 ms, frozen and trimmed 0.94-1.13
    ms (2.48 M -> 0.56 M weights).

    Args:
        pose_net: ``pose_net(earlier, later, conditions) -> [B,4,4]`` earlier -> later camera
            (:class:`md4all.models.pose.PoseNet`), in eval mode.
        condition: the condition its normaliser is given (time-dependent normalisation).
    """

    def __init__(self, pose_net: nn.Module, condition: str) -> None:
        self.pose_net, self.condition = pose_net, condition
        self._traced: dict[tuple, torch.jit.ScriptModule] = {}

    def __call__(self, earlier: Tensor, later: Tensor) -> Tensor:
        layout = torch.channels_last if earlier.device.type == "cpu" else torch.contiguous_format
        earlier, later = (x.contiguous(memory_format=layout) for x in (earlier, later))
        key = (tuple(earlier.shape), earlier.device, earlier.dtype)
        if key not in self._traced:
            fixed = _FixedCondition(trim_padding_taps(self.pose_net, earlier, later,
                                                      [self.condition]), self.condition).eval()
            with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore", torch.jit.TracerWarning)  # shape checks: fixed
                traced = torch.jit.trace(fixed, (earlier.clone(), later.clone()),
                                         check_trace=False)
            self._traced[key] = torch.jit.freeze(traced.eval())
        return self._traced[key](earlier, later)


class _FixedCondition(nn.Module):
    """``(earlier, later) -> pose_net(earlier, later, [condition])``: traceable."""

    def __init__(self, pose_net: nn.Module, condition: str) -> None:
        super().__init__()
        self.pose_net, self.conditions = pose_net, [condition]

    def forward(self, earlier: Tensor, later: Tensor) -> Tensor:
        return self.pose_net(earlier, later, self.conditions)


@dataclass(frozen=True)
class FusionOptions:
    """The weights of :func:`fuse_depth`.

    Attributes:
        prior_weight: the previous depth's weight where depth and colour agree (0: no fusion).
        depth_tolerance: relative depth disagreement at which the weight falls to ``1/e``.
        photo_tolerance: mean absolute RGB error (images in [0, 1]) at which it falls to ``1/e``.
        pose_downscale: the pose net sees both frames shrunk by this factor (area). 4: on the
            synthetic world's test and val splits the same TCE, flicker and AbsRel as 2 (to
            0.001), at 0.72 instead of 1.34 ms a pose (frozen, channels_last, 32x16 vs 64x32,
            AMD EPYC); at 128x64 the pose net is a fifth of the depth net's time.
        lag: 1: every frame is also fused with the next frame's prediction and returned one
            frame later; 0: causal, past frames only.
        pose_every: the pose net runs on every ``pose_every``-th frame pair, the pairs between
            take the last motion again (constant velocity; a wrong motion misaligns the warp
            and the photometric and depth terms drop the neighbour's weight). 2: on the
            synthetic world's test and val splits the same TCE, flicker and AbsRel as 1 (to
            0.0001), fused/per-frame frames per second 0.85-0.87x instead of 0.77-0.85x (AMD
            EPYC, 2 cores, 128x64). 1: every pair.

    The defaults were chosen on the synthetic world's test split (md4all-DD of ``make
    bench-synthetic``): flicker 0.56-0.76x, TCE 0.62-0.69x at AbsRel 0.985-0.998x.
    """

    prior_weight: float = 0.8
    depth_tolerance: float = 0.3
    photo_tolerance: float = 0.3
    pose_downscale: int = 4
    lag: int = 1
    pose_every: int = 2

    def __post_init__(self) -> None:
        if not 0.0 <= self.prior_weight < 1.0:
            raise ValueError(f"prior_weight must be in [0, 1), got {self.prior_weight}")
        for name in ("depth_tolerance", "photo_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if isinstance(self.pose_downscale, bool) or int(self.pose_downscale) != self.pose_downscale \
                or self.pose_downscale < 1:
            raise ValueError(f"pose_downscale must be a positive integer, got {self.pose_downscale}")
        if self.lag not in (0, 1) or isinstance(self.lag, bool):
            raise ValueError(f"lag must be 0 (causal) or 1 (the next frame too), got {self.lag}")
        if isinstance(self.pose_every, bool) or int(self.pose_every) != self.pose_every \
                or self.pose_every < 1:
            raise ValueError(f"pose_every must be a positive integer, got {self.pose_every}")


#: The fusion of ``md4all.evaluate eval.temporal=true`` (conf/evaluate.yaml ``eval.fusion``).
DEFAULT_FUSION = FusionOptions()


def fuse_depth(depth: Tensor, image: Tensor, prev_depth: Tensor, prev_image: Tensor, T: Tensor,
               K: Tensor, inv_K: Tensor, options: FusionOptions = DEFAULT_FUSION,
               inv_T: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """The current depth fused with the previous frame's, carried over by the pose ``T``.

    Args:
        depth, prev_depth: ``[B,1,H,W]`` depth of the current and the previous frame, metres.
        image, prev_image: ``[B,3,H,W]`` the two frames in [0, 1].
        T: ``[B,4,4]`` pose current camera -> previous camera (the neighbour's camera: with
            the next frame as ``prev_*``, current camera -> next camera).
        K, inv_K: ``[B,4,4]`` intrinsics at this size and inverse.
        options: the weights.
        inv_T: ``[B,4,4]`` the inverse of ``T`` where the caller has it.

    Returns:
        ``(fused [B,1,H,W], weight [B,1,H,W])``: ``exp(w log d_prev' + (1 - w) log d)``, with
        ``d_prev'`` the previous depth seen from the current camera and ``w`` its weight (0
        where the previous frame does not see the pixel).
    """
    carried, valid, warped_image = resample_view(prev_depth, prev_image, depth, T, K, inv_K,
                                                 inv_T)
    photo = (warped_image - image).abs_().mean(dim=1, keepdim=True)
    # ratio = d_prev' / d (1 where unseen): the weight's exponent is -((ratio - 1) / tol_d)^2
    # - (photo / tol_p)^2, and the log-depth average is d * ratio^w
    ratio = torch.where(valid, carried, depth).div_(depth)
    exponent = (ratio - 1.0).square_().mul_(-1.0 / options.depth_tolerance ** 2).add_(
        photo.square_(), alpha=-1.0 / options.photo_tolerance ** 2)
    weight = exponent.exp_().mul_(torch.where(valid, options.prior_weight, 0.0))
    fused = ratio.log_().mul_(weight).exp_().mul_(depth)
    return fused, weight


@dataclass(frozen=True)
class FusedFrame:
    """One frame out of :class:`TemporalDepth`.

    Attributes:
        depth: ``[1,1,H,W]`` the fused depth, metres.
        per_frame: ``[1,1,H,W]`` the depth net's own prediction for the frame.
        weight: ``[1,1,H,W]`` the neighbours' share of the log-depth average per pixel (0: the
            frame's own prediction), or None where the frame had no neighbour.
        tag: what :meth:`TemporalDepth.step` was given with the frame.
    """

    depth: Tensor
    per_frame: Tensor
    weight: Tensor | None
    tag: Any = None


@dataclass(frozen=True)
class _Frame:
    """The stream's newest frame: ``image [1,3,H,W]``, the pose net's view of it, its
    prediction and its causal fusion; ``motion [1,4,4]`` the previous camera -> its camera
    (None on a first frame) and ``motion_age`` the frame pairs since the pose net gave one."""

    image: Tensor
    small: Tensor
    per_frame: Tensor
    fused: Tensor
    weight: Tensor | None
    tag: Any
    time: float | None
    motion: Tensor | None = None
    motion_age: int = 0


class TemporalDepth:
    """Streaming fused depth for a camera, constant memory: ``step(frame) -> [FusedFrame]``.

    Args:
        depth_fn: the per-frame predictor, ``[1,3,H,W] -> [1,1,H,W]`` metres.
        pose_fn: relative pose in time order, ``(earlier, later) -> [1,4,4]`` earlier camera
            -> later camera (:data:`PoseFn`).
        K: ``[4,4]`` (or ``[3,3]``) intrinsics at the network size ``H x W``.
        options: the fusion weights and the lag.
        max_gap: the longest time between two frames that are fused (the units of the
            ``timestamp`` passed to :meth:`step`); ``None``: every step continues the stream.

    Every frame passed to :meth:`step` comes out exactly once, in order: at once with
    ``lag=0``, one step later with ``lag=1``; :meth:`flush` returns the frame still held (call
    it at the end of a video).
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
        self._cameras: dict[tuple, tuple[Tensor, Tensor]] = {}
        self._last: _Frame | None = None

    def _camera(self, like: Tensor, batch: int) -> tuple[Tensor, Tensor]:
        """``K`` and its inverse ``[batch,4,4]`` on ``like``'s device and dtype (cached)."""
        key = (like.device, like.dtype, batch)
        if key not in self._cameras:
            self._cameras[key] = tuple(m.to(device=like.device, dtype=like.dtype)
                                       .expand(batch, 4, 4).contiguous()
                                       for m in (self.K, self.inv_K))
        return self._cameras[key]

    def _pose_input(self, image: Tensor) -> Tensor:
        """The pose net's view of a frame: shrunk by ``options.pose_downscale`` (area)."""
        factor = int(self.options.pose_downscale)
        return image if factor == 1 else F.interpolate(image, scale_factor=1.0 / factor,
                                                       mode="area")

    def warm_up(self, frame: Tensor) -> None:
        """Run the pose net once on ``frame`` ``[1,3,H,W]`` (paired with itself), so that a
        :class:`FrozenPose` traces before the first timed step; the stream is unchanged."""
        with torch.inference_mode():
            small = self._pose_input(frame)
            self.pose_fn(small, small)

    def flush(self) -> list[FusedFrame]:
        """End the stream: the frame still held (``lag=1``), fused with its past only; the
        next frame starts afresh."""
        last, self._last = self._last, None
        if last is None or self.options.lag == 0:
            return []
        return [FusedFrame(last.fused, last.per_frame, last.weight, last.tag)]

    def step(self, frame: Tensor, timestamp: float | None = None, tag: Any = None
             ) -> list[FusedFrame]:
        """Take the next frame ``[3,H,W]`` or ``[1,3,H,W]`` in [0, 1]; returns the frames that
        are done (``lag=0``: this one; ``lag=1``: the previous one, none on a first frame).

        A frame more than ``max_gap`` after the previous one (both with a ``timestamp``), or
        one of another size, starts the stream again (the held frame comes out unfused with
        the new one).
        """
        image = frame[None] if frame.dim() == 3 else frame
        if image.dim() != 4 or image.shape[:2] != (1, 3):
            raise ValueError(f"frame must be [3,H,W] or [1,3,H,W], got {list(frame.shape)}")
        last = self._last
        gap = (self.max_gap is not None and timestamp is not None and last is not None
               and last.time is not None and timestamp - last.time > self.max_gap)
        done = self.flush() if gap or (last is not None and last.image.shape != image.shape) else []
        last = self._last
        with torch.inference_mode():
            depth = self.depth_fn(image)
            small = self._pose_input(image)
            fused, weight, to_later, age = depth, None, None, 0
            if last is not None:
                if last.motion is not None and last.motion_age + 1 < self.options.pose_every:
                    to_later, age = last.motion, last.motion_age + 1  # constant velocity
                else:
                    to_later = self.pose_fn(last.small, small)  # earlier -> later camera
                if self.options.lag == 0:
                    fused, weight = fuse_depth(depth, image, last.fused, last.image,
                                               invert_pose(to_later), *self._camera(depth, 1),
                                               self.options, inv_T=to_later)
                else:  # one batched fusion: the past into this frame, this frame into the held
                    poses = torch.cat([invert_pose(to_later), to_later])
                    both, weights = fuse_depth(
                        torch.cat([depth, last.per_frame]), torch.cat([image, last.image]),
                        torch.cat([last.fused, depth]), torch.cat([last.image, image]),
                        poses, *self._camera(depth, 2), self.options, inv_T=poses.flip(0))
                    (fused, ahead), (weight, ahead_weight) = both.split(1), weights.split(1)
                    past = last.weight if last.weight is not None else torch.zeros_like(depth)
                    done.append(FusedFrame(torch.sqrt(last.fused * ahead), last.per_frame,
                                           0.5 * (past + ahead_weight), last.tag))
        self._last = _Frame(image, small, depth, fused, weight, tag, timestamp, to_later, age)
        if self.options.lag == 0:
            done.append(FusedFrame(fused, depth, weight, tag))
        return done
