"""Tests for md4all.eval.temporal: TCE, its floor and flicker on constructed camera motions."""

from __future__ import annotations

import math

import pytest
import torch

from md4all.data.conditions import EVAL_GROUPS
from md4all.eval.temporal import TemporalMetrics, pair_errors
from md4all.geometry.warping import splat_depth

H, W = 16, 24
F64 = torch.float64


def intrinsics(batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    K = torch.tensor(
        [[20.0, 0, (W - 1) / 2, 0], [0, 20.0, (H - 1) / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        dtype=F64,
    )
    K = K[None].repeat(batch, 1, 1)
    return K, torch.linalg.inv(K)


def identity(batch: int = 1) -> torch.Tensor:
    return torch.eye(4, dtype=F64)[None].repeat(batch, 1, 1)


def forward(metres: float) -> torch.Tensor:
    """Pose camera(t-1) -> camera(t) of a camera moving ``metres`` along its optical axis."""
    T = identity()
    T[0, 2, 3] = -metres
    return T


def yaw(degrees: float) -> torch.Tensor:
    """A rotation about the camera's y axis (no translation)."""
    a = math.radians(degrees)
    T = identity()
    c, s = math.cos(a), math.sin(a)
    T[0, 0, 0], T[0, 0, 2], T[0, 2, 0], T[0, 2, 2] = c, s, -s, c
    return T


def wall(z: float, batch: int = 1) -> torch.Tensor:
    return torch.full((batch, 1, H, W), z, dtype=F64)


def scene() -> torch.Tensor:
    """A non-trivial depth map: a ramp from 5 m to 20 m along the columns."""
    ramp = torch.linspace(5.0, 20.0, W, dtype=F64)
    return ramp.expand(H, W).reshape(1, 1, H, W).clone()


def checkerboard(amplitude: float) -> torch.Tensor:
    rows, cols = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    sign = 1.0 - 2.0 * ((rows + cols) % 2).to(F64)
    return (amplitude * sign).reshape(1, 1, H, W)


def run(depth_prev, depth, T, gt_prev=None, gt=None, condition="day-clear", **kwargs) -> dict:
    K, inv_K = intrinsics(depth.shape[0])
    metric = TemporalMetrics(**kwargs)
    metric.update(depth_prev, depth, T, K, inv_K, [condition] * depth.shape[0], gt_prev, gt)
    return metric.compute()


# 1. Static camera ---------------------------------------------------------------------------


def test_static_camera_same_prediction_has_zero_tce():
    d = scene()
    out = run(d, d, identity())
    assert out["all/tce"] == pytest.approx(0.0, abs=1e-12)
    assert out["all/pairs"] == 1.0 and out["all/gt_pairs"] == 0.0
    assert "all/tce_floor" not in out and "all/flicker" not in out
    assert out["skipped"] == 0.0


def test_static_camera_scaled_previous_prediction_has_tce_point_one():
    d = scene()
    out = run(1.1 * d, d, identity())
    assert abs(out["all/tce"] - 0.1) < 1e-9


def test_static_camera_exact_prediction_with_gt():
    gt = scene()
    out = run(gt, gt, identity(), gt, gt)
    assert out["all/tce"] == pytest.approx(0.0, abs=1e-12)
    assert out["all/tce_floor"] == pytest.approx(0.0, abs=1e-12)
    assert out["all/gt_pairs"] == 1.0
    assert math.isnan(out["all/flicker"])  # the GT did not change: no reference for flicker
    K, inv_K = intrinsics()
    assert int(pair_errors(gt, gt, identity(), K, inv_K, gt, gt).pixels) == H * W


# 2. Pure forward motion ---------------------------------------------------------------------


def test_forward_motion_exact_prediction():
    gt_prev, gt = wall(10.0), wall(9.0)
    out = run(gt_prev, gt, forward(1.0), gt_prev, gt)
    assert out["all/tce"] < 1e-6
    assert out["all/tce_floor"] < 1e-6
    assert out["all/flicker"] == pytest.approx(1.0, abs=1e-12)


def test_forward_motion_noisy_current_prediction_flickers():
    gt_prev, gt = wall(10.0), wall(9.0)
    noise = checkerboard(0.05)
    depth = gt * (1.0 + noise)
    out = run(gt_prev, depth, forward(1.0), gt_prev, gt)
    # M: where the splatted wall landed (holes come from the magnification); all GT is valid.
    K, inv_K = intrinsics()
    landed = splat_depth(gt_prev, forward(1.0), K, inv_K) > 0
    assert 0 < int(landed.sum()) < H * W
    d = depth[landed]
    numerator = ((d - 10.0).abs() / d).sum()
    denominator = int(landed.sum()) * (1.0 / 9.0)
    expected = float(numerator / denominator)
    assert out["all/flicker"] > 1.0
    assert out["all/flicker"] == pytest.approx(expected, rel=1e-9)
    # TCE: w = 9 everywhere on M, so each pixel contributes 0.05 / (1 + n).
    expected_tce = float((0.05 / (1.0 + noise[landed])).mean())
    assert out["all/tce"] == pytest.approx(expected_tce, rel=1e-9)
    # The floor does not depend on the predictions.
    assert out["all/tce_floor"] < 1e-6


# 3. Rotating camera ---------------------------------------------------------------------------


def rotated_wall(degrees: float, z: float = 10.0) -> torch.Tensor:
    """GT of frame t: the wall ``z`` metres in front of camera(t-1), seen after a yaw.

    The wall is ``n . P = z`` with ``n = e_z`` in camera(t-1); in camera(t) its normal is
    ``R e_z = (sin a, 0, cos a)``, so along the ray ``(x, y, 1)`` the depth is
    ``z / (x sin a + cos a)``.
    """
    a = math.radians(degrees)
    x = (torch.arange(W, dtype=F64) - (W - 1) / 2) / 20.0  # the ray's x at z = 1
    return (z / (x * math.sin(a) + math.cos(a))).expand(H, W).reshape(1, 1, H, W).clone()


def test_rotation_exact_prediction_costs_only_the_floor():
    T = yaw(8.0)
    gt_prev, gt = wall(10.0), rotated_wall(8.0)
    K, inv_K = intrinsics()
    errors = pair_errors(gt_prev, gt, T, K, inv_K, gt_prev, gt)
    pixels = int(errors.pixels)
    assert 0 < pixels < H * W  # the columns that leave the image (and the holes) are masked
    out = run(gt_prev, gt, T, gt_prev, gt)
    # Predictions equal to the GT give exactly the floor: the splat's rounding on a slanted wall.
    assert out["all/tce"] == pytest.approx(out["all/tce_floor"], abs=1e-15)
    assert 0.0 < out["all/tce_floor"] < 5e-3


def test_rotation_scaled_previous_prediction():
    T = yaw(8.0)
    gt_prev, gt = wall(10.0), rotated_wall(8.0)
    K, inv_K = intrinsics()
    out = run(1.2 * gt_prev, gt, T, gt_prev, gt)
    # Under a pure rotation a pixel lands where it lands whatever its depth, and z scales
    # linearly, so w = 1.2 * warped_gt on the same pixels.
    warped_gt = splat_depth(gt_prev, T, K, inv_K)
    mask = pair_errors(gt_prev, gt, T, K, inv_K, gt_prev, gt).mask
    expected = float(((1.2 * warped_gt[mask] - gt[mask]).abs() / gt[mask]).mean())
    assert out["all/tce"] == pytest.approx(expected, rel=1e-9)
    assert out["all/tce"] == pytest.approx(0.2, abs=1e-2)


def test_rotation_scaled_previous_prediction_is_point_two_without_rounding():
    # Take the current prediction to be the splat of the exact previous one (no rounding
    # error left between them): scaling the previous prediction by 1.2 gives TCE 0.2 exactly.
    T = yaw(8.0)
    K, inv_K = intrinsics()
    prev = wall(10.0)
    current = splat_depth(prev, T, K, inv_K)
    landed = current > 0
    assert 0 < int(landed.sum()) < H * W
    current = torch.where(landed, current, torch.full_like(current, 7.0))
    assert run(prev, current, T)["all/tce"] == pytest.approx(0.0, abs=1e-12)
    assert abs(run(1.2 * prev, current, T)["all/tce"] - 0.2) < 1e-9


# 4. Moving object --------------------------------------------------------------------------


def test_moving_object_is_excluded_by_the_covisibility_test():
    gt_prev, gt = wall(10.0), wall(10.0)
    box = (slice(None), slice(None), slice(4, 10), slice(6, 14))
    gt_prev[box], gt[box] = 5.0, 6.0  # the box moves 1 m away between the frames
    depth_prev, depth = gt_prev.clone(), gt.clone()
    depth_prev[box], depth[box] = 3.0, 8.0  # wrong only on the box
    out = run(depth_prev, depth, identity(), gt_prev, gt)
    assert out["all/tce"] == pytest.approx(0.0, abs=1e-12)
    assert out["all/tce_floor"] == pytest.approx(0.0, abs=1e-12)
    K, inv_K = intrinsics()
    pixels = int(pair_errors(depth_prev, depth, identity(), K, inv_K, gt_prev, gt).pixels)
    assert pixels == H * W - 6 * 8
    # Without GT nothing tells the box apart: its wrong predictions count.
    no_gt = run(depth_prev, depth, identity())["all/tce"]
    assert no_gt == pytest.approx((6 * 8) * (5.0 / 8.0) / (H * W), rel=1e-12)


# 5. Groups ---------------------------------------------------------------------------------


def test_groups_of_a_night_rain_pair():
    d = scene()
    K, inv_K = intrinsics(2)
    metric = TemporalMetrics()
    depth_prev = torch.cat([1.1 * d, d])
    depth = torch.cat([d, d])
    metric.update(depth_prev, depth, identity(2), K, inv_K, ["night-rain", "day-clear"])
    out = metric.compute()
    for group in ("night", "night-rain"):
        assert out[f"{group}/pairs"] == 1.0
        assert out[f"{group}/tce"] == pytest.approx(0.1, abs=1e-9)
    assert out["day-clear/tce"] == pytest.approx(0.0, abs=1e-12)
    assert out["all/pairs"] == 2.0
    assert out["all/tce"] == pytest.approx(0.05, abs=1e-9)
    present = {key.split("/")[0] for key in out if "/" in key}
    assert present == {"night", "night-rain", "day-clear", "all"}
    assert set(EVAL_GROUPS) - present == {"day-rain", "fog", "dense-fog", "snow"}


def test_custom_groups_and_skipped_pairs():
    d = scene()
    K, inv_K = intrinsics(2)
    far_away = identity(2)
    far_away[1, 0, 3] = 1000.0  # everything leaves the image: an empty mask
    metric = TemporalMetrics(groups={"rain": "rain"})
    metric.update(torch.cat([1.1 * d, d]), torch.cat([d, d]), far_away, K, inv_K,
                  ["day-rain", "night-rain"])
    out = metric.compute()
    assert out == {"rain/pairs": 1.0, "rain/gt_pairs": 0.0,
                   "rain/tce": pytest.approx(0.1, abs=1e-9), "skipped": 1.0}


# 6. Reduction ------------------------------------------------------------------------------


def test_merged_halves_equal_one_instance():
    torch.manual_seed(0)
    batch = 4
    gt_prev = wall(10.0, batch) + torch.rand(batch, 1, H, W, dtype=F64)
    T = identity(batch)
    T[:, 2, 3] = torch.tensor([-0.5, -1.0, 0.0, -0.2], dtype=F64)
    K, inv_K = intrinsics(batch)
    gt = splat_depth(gt_prev, T, K, inv_K)
    depth_prev = gt_prev * (1 + 0.1 * torch.rand_like(gt_prev))
    depth = gt.clamp_min(1.0) * (1 + 0.1 * torch.rand_like(gt))
    conditions = ["night-rain", "day-clear", "night-clear", "day-rain"]
    whole = TemporalMetrics()
    whole.update(depth_prev, depth, T, K, inv_K, conditions, gt_prev, gt)
    halves = [TemporalMetrics(), TemporalMetrics()]
    for metric, part in zip(halves, (slice(0, 2), slice(2, 4)), strict=True):
        metric.update(depth_prev[part], depth[part], T[part], K[part], inv_K[part],
                      conditions[part], gt_prev[part], gt[part])
    halves[0].merge_state(halves[1])
    expected, merged = whole.compute(), halves[0].compute()
    assert merged.keys() == expected.keys()
    for key, value in expected.items():
        assert merged[key] == pytest.approx(value, rel=1e-12, nan_ok=True), key
    assert expected["all/pairs"] == 4.0 and expected["night/pairs"] == 2.0
    assert expected["all/tce"] > 0 and expected["all/flicker"] > 0


# 7. Bad inputs -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("depth_prev", torch.ones(1, H, W, dtype=F64), "depth_prev"),
        ("depth", torch.ones(1, 1, H, W + 1, dtype=F64), "depth must have the shape"),
        ("T", torch.eye(4, dtype=F64), "T must be"),
        ("K", torch.eye(3, dtype=F64)[None], "K must be"),
        ("inv_K", torch.eye(4, dtype=F64)[None].repeat(2, 1, 1), "inv_K must be"),
        ("gt", torch.ones(1, 1, H // 2, W // 2, dtype=F64), "gt must have the shape"),
        ("gt_prev", torch.ones(1, 2, H, W, dtype=F64), "gt_prev must be"),
        ("conditions", ["day-clear", "night-rain"], "conditions"),
        ("conditions", "day-clear", "conditions"),
    ],
)
def test_bad_inputs_raise(field, value, match):
    K, inv_K = intrinsics()
    args = {"depth_prev": wall(10.0), "depth": wall(10.0), "T": identity(), "K": K,
            "inv_K": inv_K, "conditions": ["day-clear"], "gt_prev": wall(10.0), "gt": wall(10.0)}
    args[field] = value
    with pytest.raises(ValueError, match=match):
        TemporalMetrics().update(**args)


def test_gt_must_come_in_pairs():
    K, inv_K = intrinsics()
    with pytest.raises(ValueError, match="gt_prev and gt"):
        TemporalMetrics().update(wall(10.0), wall(10.0), identity(), K, inv_K, ["day-clear"],
                                 gt=wall(10.0))


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="min_depth"):
        TemporalMetrics(min_depth=5.0, max_depth=1.0)
    with pytest.raises(ValueError, match="covisible_tolerance"):
        TemporalMetrics(covisible_tolerance=0.0)
    with pytest.raises(ValueError, match="groups"):
        TemporalMetrics(groups={})
