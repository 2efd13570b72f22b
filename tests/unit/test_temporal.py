"""md4all.temporal: the pose-guided fusion and the streaming API."""

from __future__ import annotations

import math

import pytest
import torch

from md4all.geometry.pose import invert_pose
from md4all.temporal import FusionOptions, TemporalDepth, fuse_depth

H, W = 16, 24
K = torch.tensor([[20.0, 0, (W - 1) / 2, 0], [0, 20.0, (H - 1) / 2, 0], [0, 0, 1, 0],
                  [0, 0, 0, 1]])
IDENTITY = lambda earlier, later: torch.eye(4)[None]  # noqa: E731  a static camera
TRUSTING = FusionOptions(prior_weight=0.5, depth_tolerance=1e6, photo_tolerance=1e6, lag=0)
TRUSTING_LAG = FusionOptions(prior_weight=0.5, depth_tolerance=1e6, photo_tolerance=1e6, lag=1)


def texture(seed: int = 0) -> torch.Tensor:
    return torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(seed))


def replay(depths: list[torch.Tensor]):
    """A depth_fn that returns the given depth maps in turn."""
    frames = iter(depths)
    return lambda image: next(frames)


class TestFuseDepth:
    def test_agreeing_static_frames_average_in_log_depth(self) -> None:
        image = texture()
        depth, prev = torch.full((1, 1, H, W), 4.0), torch.full((1, 1, H, W), 9.0)
        fused, weight = fuse_depth(depth, image, prev, image, torch.eye(4)[None], K[None],
                                   torch.linalg.inv(K)[None], TRUSTING)
        assert torch.allclose(weight, torch.full_like(weight, 0.5))
        assert torch.allclose(fused, torch.full_like(fused, 6.0))  # sqrt(4 * 9)

    def test_disagreement_and_photometric_error_lower_the_weight(self) -> None:
        image = texture()
        depth = torch.full((1, 1, H, W), 10.0)
        options = FusionOptions(prior_weight=0.8, depth_tolerance=0.1, photo_tolerance=0.1)
        inv_K = torch.linalg.inv(K)[None]
        _, same = fuse_depth(depth, image, depth, image, torch.eye(4)[None], K[None], inv_K,
                             options)
        _, far = fuse_depth(depth, image, depth * 1.1, image, torch.eye(4)[None], K[None], inv_K,
                            options)
        _, dark = fuse_depth(depth, image, depth, image * 0.5, torch.eye(4)[None], K[None],
                             inv_K, options)
        assert torch.allclose(same, torch.full_like(same, 0.8))
        assert torch.allclose(far, torch.full_like(far, 0.8 * math.exp(-1.0)), atol=1e-5)
        photo = (image * 0.5 - image).abs().mean(dim=1, keepdim=True)
        assert torch.allclose(dark, 0.8 * torch.exp(-(photo / 0.1) ** 2), atol=1e-6)

    def test_options_are_checked(self) -> None:
        with pytest.raises(ValueError, match="prior_weight"):
            FusionOptions(prior_weight=1.0)
        with pytest.raises(ValueError, match="depth_tolerance"):
            FusionOptions(depth_tolerance=0.0)
        with pytest.raises(ValueError, match="pose_downscale"):
            FusionOptions(pose_downscale=0)
        with pytest.raises(ValueError, match="lag"):
            FusionOptions(lag=2)
        with pytest.raises(ValueError, match="pose_every"):
            FusionOptions(pose_every=0)


def only(frames: list) -> torch.Tensor:
    """The depth of the one frame a step returned."""
    assert len(frames) == 1
    return frames[0].depth


class TestTemporalDepth:
    def test_a_static_camera_is_a_recursive_filter(self) -> None:
        depths = [torch.full((1, 1, H, W), v) for v in (8.0, 2.0, 4.0)]
        stream = TemporalDepth(replay(depths), IDENTITY, K, TRUSTING)
        image = texture()
        steps = [stream.step(image[0], tag=i) for i in range(3)]
        assert [[out.tag for out in step] for step in steps] == [[0], [1], [2]]  # lag 0: at once
        outs = [only(step) for step in steps]
        assert torch.equal(outs[0], depths[0]) and steps[2][0].per_frame is depths[2]
        assert torch.allclose(outs[1], torch.full_like(outs[1], 4.0))  # sqrt(8 * 2)
        assert torch.allclose(outs[2], torch.full_like(outs[2], 4.0))  # sqrt(4 * 4)
        assert stream.flush() == []

    def test_lag_one_also_takes_in_the_next_frame(self) -> None:
        depths = [torch.full((1, 1, H, W), v) for v in (8.0, 2.0, 4.0)]
        stream = TemporalDepth(replay(depths), IDENTITY, K, TRUSTING_LAG)
        image = texture()[0]
        assert stream.step(image, tag="a") == []
        first, = stream.step(image, tag="b")
        second, = stream.step(image, tag="c")
        last, = stream.flush()
        assert (first.tag, second.tag, last.tag) == ("a", "b", "c")
        assert stream.flush() == []
        # past: 8, sqrt(8*2)=4, sqrt(4*4)=4; next: sqrt(8*2), sqrt(2*4); their geometric mean
        expected = [math.sqrt(8 * math.sqrt(8 * 2)), math.sqrt(4 * math.sqrt(2 * 4)), 4.0]
        for out, value, per_frame in zip((first, second, last), expected, depths, strict=True):
            assert torch.allclose(out.depth, torch.full_like(out.depth, value))
            assert out.per_frame is per_frame
        assert torch.allclose(first.weight, torch.full_like(first.weight, 0.25))  # next only
        assert torch.allclose(second.weight, torch.full_like(second.weight, 0.5))

    def test_forward_motion_carries_the_depth_by_the_pose(self) -> None:
        # a wall at 10 m then 9 m: the camera moved 1 m forward; a pose net that knows it
        forward = torch.eye(4)[None].clone()
        forward[0, 2, 3] = -1.0  # earlier camera -> later camera
        for options in (TRUSTING, TRUSTING_LAG):
            depths = [torch.full((1, 1, H, W), 10.0), torch.full((1, 1, H, W), 9.0)]
            stream = TemporalDepth(replay(depths), lambda earlier, later: forward, K, options)
            outs = stream.step(texture()[0]) + stream.step(texture()[0]) + stream.flush()
            for out, wall in zip(outs, (10.0, 9.0), strict=True):
                if out.weight is None:  # lag 0: the first frame has no neighbour
                    assert torch.equal(out.depth, depths[0])
                    continue
                inside = out.weight > 0
                assert inside[0, 0, H // 2, W // 2]
                assert torch.allclose(out.depth[inside], torch.full_like(out.depth[inside], wall))

    def test_a_moving_object_falls_back_to_the_current_frame(self) -> None:
        background = texture(1)
        depth0, depth1 = torch.full((1, 1, H, W), 20.0), torch.full((1, 1, H, W), 20.0)
        image0, image1 = background.clone(), background.clone()
        depth0[..., 4:10, 2:8], image0[..., 4:10, 2:8] = 5.0, 1.0  # a white box at 5 m ...
        depth1[..., 4:10, 12:18], image1[..., 4:10, 12:18] = 5.0, 1.0  # ... that moved right
        noisy1 = depth1 * (1 + 0.05 * torch.randn(1, 1, H, W, generator=torch.Generator()
                                                  .manual_seed(3)))
        moved = torch.zeros(1, 1, H, W, dtype=torch.bool)
        moved[..., 4:10, 2:8] = moved[..., 4:10, 12:18] = True
        static = ~moved
        for lag in (0, 1):  # with lag 1 the first frame also falls back where the box went
            options = FusionOptions(prior_weight=0.6, depth_tolerance=0.15, photo_tolerance=0.1,
                                    lag=lag)
            stream = TemporalDepth(replay([depth0, noisy1]), IDENTITY, K, options)
            first, second = stream.step(image0[0]) + stream.step(image1[0]) + stream.flush()
            assert (first.weight is None) == (lag == 0)
            for out, own in ((first, depth0), (second, noisy1)):
                if out.weight is not None:
                    assert out.weight[moved].max() < 1e-3
                    assert torch.allclose(out.depth[moved], own[moved], rtol=1e-3)
            # the static background is fused: closer to the truth than the noisy frame
            assert ((second.depth[static] - 20).abs().mean()
                    < 0.8 * (noisy1[static] - 20).abs().mean())

    def test_a_gap_in_time_restarts_the_stream(self) -> None:
        depths = [torch.full((1, 1, H, W), v) for v in (8.0, 2.0, 3.0)]
        stream = TemporalDepth(replay(depths), IDENTITY, K, TRUSTING, max_gap=0.15)
        image = texture()[0]
        stream.step(image, timestamp=0.0)
        assert not torch.equal(only(stream.step(image, timestamp=0.1)), depths[1])
        after_gap, = stream.step(image, timestamp=0.5)  # a dropped frame
        assert torch.equal(after_gap.depth, depths[2]) and after_gap.weight is None

    def test_with_lag_one_a_gap_lets_the_held_frame_out_unfused_with_the_next(self) -> None:
        depths = [torch.full((1, 1, H, W), v) for v in (8.0, 2.0, 3.0, 12.0)]
        stream = TemporalDepth(replay(depths), IDENTITY, K, TRUSTING_LAG, max_gap=0.15)
        image = texture()[0]
        outs = [stream.step(image, t, tag=t) for t in (0.0, 0.1, 0.5, 0.6)] + [stream.flush()]
        assert [[out.tag for out in step] for step in outs] == [[], [0.0], [0.1], [0.5], [0.6]]
        before_gap, after_gap = outs[2][0], outs[3][0]
        assert torch.allclose(before_gap.depth, torch.full_like(before_gap.depth, 4.0))  # 8, 2
        # 3 with the next (12) only: sqrt(3 * sqrt(3 * 12))
        assert torch.allclose(after_gap.depth, torch.full_like(after_gap.depth, 3 * 2 ** 0.5))

    def test_the_pose_is_asked_in_time_order_and_inverted(self, monkeypatch) -> None:
        calls = []

        def pose_fn(earlier: torch.Tensor, later: torch.Tensor) -> torch.Tensor:
            calls.append((earlier, later))
            T = torch.eye(4)[None].clone()
            T[0, 0, 3] = 0.5
            return T

        first, second = texture(1), texture(2)
        seen = []

        def spy_fuse(*args, **kwargs):
            seen.append(args[4])
            return args[0], torch.zeros_like(args[0])

        stream = TemporalDepth(lambda image: torch.full((1, 1, H, W), 5.0), pose_fn, K,
                               FusionOptions(pose_downscale=1, lag=1))
        stream.step(first[0])
        monkeypatch.setattr("md4all.temporal.fuse_depth", spy_fuse)
        stream.step(second[0])
        assert len(calls) == 1  # one pose per pair of frames
        assert torch.equal(calls[0][0], first) and torch.equal(calls[0][1], second)
        # one batched fusion: the past into the later frame (later -> earlier), the later
        # frame into the earlier one (the pose as asked)
        assert len(seen) == 1 and seen[0].shape == (2, 4, 4)
        assert torch.allclose(seen[0][:1], invert_pose(pose_fn(first, second)))
        assert torch.allclose(seen[0][1:], pose_fn(first, second))
        # the default: the pose net sees both frames at a quarter size, area-averaged
        shrunk = TemporalDepth(lambda image: torch.full((1, 1, H, W), 5.0), pose_fn, K)
        shrunk.step(first[0])
        shrunk.step(second[0])
        earlier, later = calls[-1]
        assert earlier.shape == (1, 3, H // 4, W // 4)
        torch.testing.assert_close(later[0, :, 0, 0], second[0, :, :4, :4].mean(dim=(1, 2)))

    @pytest.mark.parametrize("lag", [0, 1])
    def test_pose_every_n_pairs_and_constant_velocity_between(self, lag: int, monkeypatch) -> None:
        motions = []

        def pose_fn(earlier: torch.Tensor, later: torch.Tensor) -> torch.Tensor:
            T = torch.eye(4)[None].clone()
            T[0, 0, 3] = 0.1 * (len(motions) + 1)  # another motion at every call
            motions.append(T)
            return T

        used = []

        def spy_fuse(*args, **kwargs):
            used.append(args[4][-1:] if lag else invert_pose(args[4]))  # earlier -> later
            return args[0], torch.zeros_like(args[0])

        monkeypatch.setattr("md4all.temporal.fuse_depth", spy_fuse)
        for every, asked in ((1, [0, 1, 2, 3, 4, 5]), (2, [0, 0, 1, 1, 2, 2]),
                             (3, [0, 0, 0, 1, 1, 1])):
            motions.clear(), used.clear()
            stream = TemporalDepth(lambda image: torch.full((1, 1, H, W), 5.0), pose_fn, K,
                                   FusionOptions(lag=lag, pose_every=every), max_gap=1.5)
            for t in range(7):
                stream.step(texture(t)[0], timestamp=float(t))
            assert len(motions) == max(asked) + 1
            for T, index in zip(used, asked, strict=True):
                torch.testing.assert_close(T, motions[index])
        # a gap restarts the count: the first pair after it asks the pose net
        motions.clear()
        stream = TemporalDepth(lambda image: torch.full((1, 1, H, W), 5.0), pose_fn, K,
                               FusionOptions(lag=lag, pose_every=2), max_gap=1.5)
        for t in (0.0, 1.0, 5.0, 6.0):
            stream.step(texture()[0], timestamp=t)
        assert len(motions) == 2

    def test_a_wrong_constant_velocity_lowers_the_neighbours_weight(self) -> None:
        # a static camera and scene; the pose net's first answer is a 0.5 m sideways motion
        # (wrong), its later ones the truth: the reused wrong motion misaligns the texture
        sideways = torch.eye(4)[None].clone()
        sideways[0, 0, 3] = 0.5
        weights = {}
        for every in (1, 2):
            answers = iter([sideways] + [torch.eye(4)[None]] * 3)
            options = FusionOptions(lag=0, pose_every=every)
            stream = TemporalDepth(lambda image: torch.full((1, 1, H, W), 5.0),
                                   lambda earlier, later, answers=answers: next(answers), K,
                                   options)
            outs = [only(stream.step(texture(7)[0])) for _ in range(2)]
            weights[every] = stream.step(texture(7)[0])[0].weight
        assert torch.allclose(weights[1], torch.full_like(weights[1], 0.8))  # the truth: trusted
        assert weights[2].mean() < 0.5 * weights[1].mean()  # the wrong motion: mostly dropped
        assert torch.allclose(outs[1], torch.full_like(outs[1], 5.0))

    def test_bad_inputs(self) -> None:
        with pytest.raises(ValueError, match="K must be"):
            TemporalDepth(lambda x: x, IDENTITY, torch.eye(2))
        stream = TemporalDepth(lambda x: x, IDENTITY, K)
        with pytest.raises(ValueError, match="frame must be"):
            stream.step(torch.rand(2, 3, H, W))
