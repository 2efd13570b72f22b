"""Tests for md4all.eval.metrics: known values, masking, median scaling, flip fusion, DepthMetrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from md4all.data.conditions import EVAL_GROUPS, groups_of
from md4all.eval.metrics import (
    METRIC_LABELS,
    METRIC_NAMES,
    DepthMetrics,
    ProtocolMetrics,
    cap_name,
    compute_depth_metrics,
    flip_post_process,
    median_scale,
    protocol_key,
    table_units,
)


def reference_metrics(pred: list[float], gt: list[float], lo: float, hi: float) -> dict:
    """Per-pixel Python loops in float64: an independent re-statement of spec §10."""
    pairs = [(g, min(max(p, lo), hi)) for p, g in zip(pred, gt, strict=True) if lo < g < hi]
    n = len(pairs)
    out = {
        "abs_rel": sum(abs(g - p) / g for g, p in pairs) / n,
        "sq_rel": sum((g - p) ** 2 / g for g, p in pairs) / n,
        "rmse": math.sqrt(sum((g - p) ** 2 for g, p in pairs) / n),
        "rmse_log": math.sqrt(sum((math.log(g) - math.log(p)) ** 2 for g, p in pairs) / n),
    }
    for k in (1, 2, 3):
        out[f"a{k}"] = sum(max(g / p, p / g) < 1.25**k for g, p in pairs) / n
    return out


class TestComputeDepthMetrics:
    def test_double_prediction(self):
        gt = torch.tensor([[2.0, 4.0], [8.0, 16.0]])
        m = compute_depth_metrics(2 * gt, gt)
        assert m["abs_rel"] == pytest.approx(1.0)
        assert m["sq_rel"] == pytest.approx((2 + 4 + 8 + 16) / 4)
        assert m["rmse"] == pytest.approx(math.sqrt((4 + 16 + 64 + 256) / 4))
        assert m["rmse_log"] == pytest.approx(math.log(2))
        assert (m["a1"], m["a2"], m["a3"]) == (0.0, 0.0, 0.0)

    def test_perfect_prediction(self):
        gt = torch.tensor([[1.0, 5.0, 30.0]])
        m = compute_depth_metrics(gt.clone(), gt)
        assert m["abs_rel"] == m["sq_rel"] == m["rmse"] == m["rmse_log"] == 0.0
        assert m["a1"] == m["a2"] == m["a3"] == 1.0

    def test_hand_computed_with_threshold_boundary(self):
        # ratios 2 and 1.25: 1.25 is not < 1.25 (a1 = 0), but < 1.25**2 (a2 = a3 = 0.5).
        m = compute_depth_metrics(torch.tensor([[1.0, 5.0]]), torch.tensor([[2.0, 4.0]]))
        assert m["abs_rel"] == pytest.approx((0.5 + 0.25) / 2)
        assert m["sq_rel"] == pytest.approx((1 / 2 + 1 / 4) / 2)
        assert m["rmse"] == pytest.approx(1.0)
        assert m["rmse_log"] == pytest.approx(
            math.sqrt((math.log(2) ** 2 + math.log(0.8) ** 2) / 2)
        )
        assert (m["a1"], m["a2"], m["a3"]) == (0.0, 0.5, 0.5)

    def test_mixed_case_matches_loop_reference(self):
        gt = [1.0, 2.0, 4.0, 10.0, 25.0, 0.0, 90.0, 79.9]
        pred = [1.1, 1.5, 5.0, 30.0, 20.0, 3.0, 3.0, 0.01]
        m = compute_depth_metrics(torch.tensor(pred).view(2, 4), torch.tensor(gt).view(2, 4))
        ref = reference_metrics(pred, gt, 0.1, 80.0)
        for name in METRIC_NAMES:
            assert m[name] == pytest.approx(ref[name], rel=1e-6), name

    def test_float64_internally(self):
        gen = torch.Generator().manual_seed(0)
        gt = torch.rand(16, 16, generator=gen) * 70 + 1
        pred = gt * (1 + 0.3 * torch.randn(16, 16, generator=gen)).abs()
        m = compute_depth_metrics(pred.float(), gt.float())
        ref = reference_metrics(pred.flatten().tolist(), gt.flatten().tolist(), 0.1, 80.0)
        for name in METRIC_NAMES:
            assert m[name] == pytest.approx(ref[name], rel=1e-12, abs=1e-15), name

    def test_masking_ignores_exactly_the_excluded_pixels(self):
        gt = torch.tensor([[0.0, 5.0, 80.0], [0.1, 20.0, 79.0]])
        pred = torch.tensor([[1.0, 6.0, 3.0], [9.0, 10.0, 70.0]])
        base = compute_depth_metrics(pred, gt)
        changed = pred.clone()
        changed[gt <= 0.1] = 1000.0  # gt = 0 and gt = min_depth are excluded
        changed[gt >= 80.0] = 1e-3  # gt = max_depth is excluded
        assert compute_depth_metrics(changed, gt) == base
        kept = compute_depth_metrics(
            pred[[0, 1, 1], [1, 1, 2]][None], gt[[0, 1, 1], [1, 1, 2]][None]
        )
        assert kept == base
        moved = pred.clone()
        moved[1, 2] = 60.0  # an included pixel (gt 79) does change the result
        assert compute_depth_metrics(moved, gt)["abs_rel"] != base["abs_rel"]

    def test_prediction_is_clamped(self):
        gt = torch.tensor([[10.0, 10.0]])
        m = compute_depth_metrics(torch.tensor([[200.0, 10.0]]), gt, max_depth=80.0)
        assert m["abs_rel"] == pytest.approx((70 / 10) / 2)
        low = compute_depth_metrics(torch.tensor([[-5.0]]), torch.tensor([[1.0]]))
        assert low["abs_rel"] == pytest.approx(0.9)  # pred clamped to 0.1
        assert math.isfinite(low["rmse_log"])

    def test_no_valid_pixel_raises(self):
        with pytest.raises(ValueError, match="no valid ground-truth pixel"):
            compute_depth_metrics(torch.ones(3, 3), torch.zeros(3, 3))
        with pytest.raises(ValueError, match="no valid"):
            compute_depth_metrics(torch.ones(2, 2), torch.full((2, 2), 50.0), max_depth=50.0)

    def test_shape_mismatch_raises(self):
        with pytest.raises(ValueError, match="same shape"):
            compute_depth_metrics(torch.ones(2, 3), torch.ones(3, 2))


def test_table_units_give_delta_in_percent_and_errors_as_they_are() -> None:
    assert [table_units(n, 0.25) for n in METRIC_NAMES] == [0.25] * 4 + [25.0] * 3
    assert set(METRIC_LABELS) == set(METRIC_NAMES)  # every metric has a table header


class TestMedianScale:
    def test_scaled_prediction_becomes_perfect(self):
        gt = torch.tensor([[0.0, 3.0, 7.0], [12.0, 95.0, 40.0]])
        pred = 0.37 * gt + torch.tensor([[5.0, 0.0, 0.0], [0.0, 9.0, 0.0]])  # noise on invalid
        scaled, ratio = median_scale(pred, gt, 0.1, 80.0)
        assert ratio == pytest.approx(1 / 0.37)
        m = compute_depth_metrics(scaled, gt)
        assert m["abs_rel"] < 1e-6 and m["a1"] == 1.0
        assert scaled.dtype == pred.dtype and scaled.shape == pred.shape

    def test_even_count_uses_lower_median(self):
        gt = torch.tensor([[1.0, 2.0, 3.0, 4.0, 0.0]])
        pred = torch.tensor([[1.0, 1.0, 1.0, 1.0, 50.0]])
        values = np.sort(np.array([1.0, 2.0, 3.0, 4.0]))
        _, ratio = median_scale(pred, gt, 0.1, 80.0)
        assert ratio == values[(len(values) - 1) // 2]

    def test_errors(self):
        with pytest.raises(ValueError, match="no valid"):
            median_scale(torch.ones(2, 2), torch.zeros(2, 2), 0.1, 80.0)
        with pytest.raises(ValueError, match="> 0"):
            median_scale(torch.zeros(2, 2), torch.ones(2, 2), 0.1, 80.0)


class TestFlipPostProcess:
    def test_identical_inputs_unchanged(self):
        d = torch.rand(2, 1, 3, 17, generator=torch.Generator().manual_seed(1))
        torch.testing.assert_close(flip_post_process(d, d.clone()), d)

    def test_known_columns(self):
        # W = 41: xs = k/40, m = 1 - clamp(k/2 - 1, 0, 1) = 1, 1, 1, 0.5, 0, ... for k = 0..4.
        d = torch.full((1, 1, 2, 41), 2.0)
        f = torch.full((1, 1, 2, 41), 6.0)
        out = flip_post_process(d, f)[0, 0, 0]
        assert out[:3].tolist() == [6.0, 6.0, 6.0]  # left edge takes the flipped one
        assert out[3].item() == pytest.approx(0.5 * 6 + 0.5 * 4)
        assert out[4:37].tolist() == [4.0] * 33  # centre: mean
        assert out[37].item() == pytest.approx(0.5 * 2 + 0.5 * 4)
        assert out[38:].tolist() == [2.0, 2.0, 2.0]  # right edge keeps the original

    def test_matches_column_loop(self):
        gen = torch.Generator().manual_seed(2)
        d, f = torch.rand(2, 1, 4, 23, generator=gen), torch.rand(2, 1, 4, 23, generator=gen)
        width = d.shape[-1]
        expected = torch.empty_like(d)
        for col in range(width):
            x = col / (width - 1)
            left = 1 - min(max(20 * (x - 0.05), 0.0), 1.0)
            x_mirror = (width - 1 - col) / (width - 1)
            right = 1 - min(max(20 * (x_mirror - 0.05), 0.0), 1.0)
            dc, fc = d[..., col], f[..., col]
            expected[..., col] = right * dc + left * fc + (1 - left - right) * (dc + fc) / 2
        torch.testing.assert_close(flip_post_process(d, f), expected)

    def test_shape_errors(self):
        with pytest.raises(ValueError, match="same shape"):
            flip_post_process(torch.ones(1, 1, 2, 4), torch.ones(1, 1, 2, 5))
        with pytest.raises(ValueError, match=r"\[B,1,H,W\]"):
            flip_post_process(torch.ones(2, 4), torch.ones(2, 4))


def make_batch(seed: int, n: int, size=(6, 8)):
    gen = torch.Generator().manual_seed(seed)
    gt = torch.rand(n, 1, *size, generator=gen) * 60 + 1
    gt[torch.rand(n, 1, *size, generator=gen) < 0.3] = 0.0
    pred = gt.clamp(min=1) * (0.5 + torch.rand(n, 1, *size, generator=gen))
    return pred, gt


class TestDepthMetrics:
    def test_group_routing(self):
        pred, gt = make_batch(0, 3)
        conditions = ["day-clear", "night-rain", "day-rain"]
        metric = DepthMetrics()
        metric.update(pred, gt, conditions)
        out = metric.compute()
        per_image = [compute_depth_metrics(pred[i, 0], gt[i, 0]) for i in range(3)]
        assert {k: out[k] for k in out if k.endswith("/count")} == {
            "day-clear/count": 1.0,
            "night/count": 1.0,
            "day-rain/count": 1.0,
            "night-rain/count": 1.0,
            "all/count": 3.0,
        }
        assert out["night/abs_rel"] == pytest.approx(per_image[1]["abs_rel"])
        assert out["night-rain/rmse"] == pytest.approx(per_image[1]["rmse"])
        assert out["day-rain/a1"] == pytest.approx(per_image[2]["a1"])
        for name in METRIC_NAMES:  # "all" is the per-image mean
            assert out[f"all/{name}"] == pytest.approx(np.mean([m[name] for m in per_image]))
        assert out["skipped"] == 0.0

    def test_routing_agrees_with_groups_of(self):
        metric = DepthMetrics()
        pred, gt = make_batch(3, 1)
        metric.update(pred, gt, ["night-clear"])
        counted = {k.split("/")[0] for k in metric.compute() if k.endswith("/count")}
        assert counted == set(groups_of("night-clear")) == {"night", "all"}

    def test_empty_groups_omitted_never_nan(self):
        metric = DepthMetrics()
        pred, gt = make_batch(1, 2)
        metric.update(pred, gt, ["day-clear", "day-clear"])
        out = metric.compute()
        assert not any(k.startswith(("night", "day-rain")) for k in out)
        assert all(math.isfinite(v) for v in out.values())
        assert out["day-clear/count"] == 2.0

    def test_skipped_images(self):
        pred, gt = make_batch(2, 2)
        gt[1] = 0.0
        metric = DepthMetrics()
        metric.update(pred, gt, ["night-rain", "night-rain"])
        out = metric.compute()
        assert out["skipped"] == 1.0 and out["all/count"] == 1.0
        assert out["night/abs_rel"] == pytest.approx(
            compute_depth_metrics(pred[0, 0], gt[0, 0])["abs_rel"]
        )

    def test_upsampling_constant_prediction(self):
        gt = torch.full((1, 1, 9, 16), 10.0)
        gt[..., 0, 0] = 0.0
        metric = DepthMetrics()
        metric.update(torch.full((1, 1, 3, 4), 20.0), gt, ["day-clear"])
        out = metric.compute()
        assert out["all/abs_rel"] == pytest.approx(1.0)
        assert out["all/a3"] == 0.0
        assert out["all/abs_rel_med"] == pytest.approx(0.0, abs=1e-12)

    def test_upsampling_uses_align_corners(self):
        # A linear ramp is reproduced exactly by align_corners=True (1, 1.5, ..., 3).
        pred = torch.tensor([[1.0, 3.0], [1.0, 3.0]]).view(1, 1, 2, 2)
        gt = torch.tensor([1.0, 1.5, 2.0, 2.5, 3.0]).repeat(3, 1).view(1, 1, 3, 5)
        metric = DepthMetrics(median_scaling=False)
        metric.update(pred, gt, ["day-clear"])
        out = metric.compute()
        assert out["all/abs_rel"] == pytest.approx(0.0, abs=1e-12)
        assert not any(k.endswith("_med") for k in out)

    def test_median_scaled_keys(self):
        _, gt = make_batch(4, 2)
        metric = DepthMetrics()
        metric.update(1.2 * gt, gt, ["day-clear", "day-rain"])  # gt < 61: no clamping
        out = metric.compute()
        assert out["all/abs_rel"] == pytest.approx(0.2)
        assert out["all/abs_rel_med"] == pytest.approx(0.0, abs=1e-6)
        assert out["all/a1_med"] == 1.0

    def test_max_depth_and_custom_groups(self):
        gt = torch.tensor([10.0, 45.0, 60.0]).view(1, 1, 1, 3)
        pred = torch.tensor([10.0, 45.0, 1.0]).view(1, 1, 1, 3)
        metric = DepthMetrics(max_depth=50.0, groups={"day": "day", "everything": ""})
        metric.update(pred, gt, ["night-clear"])
        out = metric.compute()
        assert "day/count" not in out
        assert out["everything/abs_rel"] == 0.0  # the 60 m pixel is outside the cap

    @pytest.mark.parametrize("use_merge_state", [True, False])
    def test_merged_states_equal_single_pass(self, use_merge_state):
        pred_a, gt_a = make_batch(10, 3)
        pred_b, gt_b = make_batch(11, 2)
        gt_b[0] = 0.0
        cond_a = ["day-clear", "night-rain", "night-clear"]
        cond_b = ["day-rain", "night-rain"]
        single = DepthMetrics()
        single.update(torch.cat([pred_a, pred_b]), torch.cat([gt_a, gt_b]), cond_a + cond_b)
        first, second = DepthMetrics(), DepthMetrics()
        first.update(pred_a, gt_a, cond_a)
        second.update(pred_b, gt_b, cond_b)
        if use_merge_state:
            first.merge_state(second)
        else:  # what a "sum" all-reduce across two processes does
            for name in ("sums", "sums_med", "counts", "skipped"):
                setattr(first, name, getattr(first, name) + getattr(second, name))
        merged, expected = first.compute(), single.compute()
        assert merged.keys() == expected.keys()
        for key, value in expected.items():
            assert merged[key] == pytest.approx(value, rel=1e-12), key

    def test_state_reduction_is_sum(self):
        metric = DepthMetrics()
        assert {k: f.__name__ for k, f in metric._reductions.items()} == dict.fromkeys(
            ("sums", "sums_med", "counts", "skipped"), "dim_zero_sum"
        )
        assert metric.sums.shape == (len(EVAL_GROUPS), len(METRIC_NAMES))
        assert metric.sums.dtype == torch.float64

    def test_input_validation(self):
        metric = DepthMetrics()
        with pytest.raises(ValueError, match="conditions"):
            metric.update(torch.ones(2, 1, 2, 2), torch.ones(2, 1, 2, 2), ["day-clear"])
        with pytest.raises(ValueError, match=r"pred_depth must be \[B,1,h,w\]"):
            metric.update(torch.ones(2, 2, 2), torch.ones(2, 1, 2, 2), ["a", "b"])
        with pytest.raises(ValueError, match="min_depth"):
            DepthMetrics(min_depth=10.0, max_depth=5.0)


class TestProtocolMetrics:
    """The full protocol: caps, modes, per-image means, skipped images."""

    @staticmethod
    def _one(pred, gt, caps=(40.0, 80.0), flip=False, pp=None, condition="day-clear"):
        metric = ProtocolMetrics(caps=caps, flip=flip)
        view = lambda t: torch.as_tensor(t, dtype=torch.float64).view(1, 1, 1, -1)  # noqa: E731
        metric.update(view(pred), view(gt), [condition],
                      depth_pp=None if pp is None else view(pp))
        return metric.compute()

    def test_cap_changes_exactly_the_pixels_it_should(self):
        gt = [10.0, 39.9, 40.0, 60.0, 79.9, 80.0, 0.0]
        pred = [12.0, 30.0, 5.0, 50.0, 70.0, 3.0, 9.0]
        out = self._one(pred, gt)
        assert out["raw/40m/all/abs_rel"] == pytest.approx(
            compute_depth_metrics(torch.tensor([pred[:2]]), torch.tensor([gt[:2]]), 0.1, 40.0)[
                "abs_rel"])
        changed = list(pred)
        changed[2] = changed[3] = changed[4] = 1000.0  # 40 <= gt < 80: only the 80 m cap sees them
        changed[5] = changed[6] = 1e-3                 # gt = 80 and gt = 0: no cap sees them
        again = self._one(changed, gt)
        for name in METRIC_NAMES:
            assert again[f"raw/40m/all/{name}"] == out[f"raw/40m/all/{name}"], name
            assert again[f"med/40m/all/{name}"] == out[f"med/40m/all/{name}"], name
        assert again["raw/80m/all/abs_rel"] != out["raw/80m/all/abs_rel"]
        reference = reference_metrics(changed, gt, 0.1, 80.0)
        for name in METRIC_NAMES:
            assert again[f"raw/80m/all/{name}"] == pytest.approx(reference[name], rel=1e-12)

    def test_prediction_clamped_to_each_cap(self):
        # gt 30 with pred 70: clamped to 40 under the 40 m cap (abs_rel 1/3), to 70 under 80 m.
        out = self._one([70.0], [30.0])
        assert out["raw/40m/all/abs_rel"] == pytest.approx(10 / 30)
        assert out["raw/80m/all/abs_rel"] == pytest.approx(40 / 30)

    def test_per_image_mean_not_pixel_pooling(self):
        # Image A: 1 valid pixel, abs_rel 1.0; image B: 3 valid pixels, abs_rel 0.
        gt = torch.tensor([[10.0, 0.0, 0.0, 0.0], [10.0, 20.0, 30.0, 0.0]]).view(2, 1, 1, 4)
        pred = torch.tensor([[20.0, 5.0, 5.0, 5.0], [10.0, 20.0, 30.0, 5.0]]).view(2, 1, 1, 4)
        metric = ProtocolMetrics(caps=(80.0,), flip=False)
        metric.update(pred, gt, ["day-clear", "day-clear"])
        out = metric.compute()
        pooled = float(((pred - gt).abs() / gt)[gt > 0].mean())
        assert pooled == pytest.approx(0.25)
        assert out["raw/80m/all/abs_rel"] == pytest.approx(0.5)  # (1.0 + 0.0) / 2
        assert out["raw/80m/all/count"] == 2.0

    def test_median_scaling_known_values(self):
        # pred = gt / 4 except one outlier: the median ratio is exactly 4.
        gt = [2.0, 4.0, 8.0, 16.0, 32.0]
        pred = [0.5, 1.0, 2.0, 4.0, 1.0]
        out = self._one(pred, gt, caps=(80.0,))
        # median(gt) = 8, median(pred) = 1 (sorted 0.5, 1, 1, 2, 4): every pred is scaled by 8
        scaled = [8.0 * p for p in pred]
        expected = reference_metrics(scaled, gt, 0.1, 80.0)
        for name in METRIC_NAMES:
            assert out[f"med/80m/all/{name}"] == pytest.approx(expected[name], rel=1e-12), name
        # the same image under the 10 m cap: gt {2, 4, 8}, pred {0.5, 1, 2} -> ratio 4, perfect
        capped = self._one(pred, gt, caps=(10.0,))
        assert capped["med/10m/all/abs_rel"] == pytest.approx(0.0, abs=1e-15)
        assert capped["med/10m/all/a1"] == 1.0

    def test_pp_modes_use_the_post_processed_depth(self):
        gt = [5.0, 10.0, 20.0]
        out = self._one([10.0, 20.0, 40.0], gt, caps=(80.0,), flip=True, pp=[5.0, 10.0, 20.0])
        assert out["raw/80m/all/abs_rel"] == pytest.approx(1.0)
        assert out["pp/80m/all/abs_rel"] == 0.0
        assert out["med/80m/all/abs_rel"] == pytest.approx(0.0, abs=1e-15)
        assert out["pp_med/80m/all/abs_rel"] == pytest.approx(0.0, abs=1e-15)
        with pytest.raises(ValueError, match="depth_pp"):
            ProtocolMetrics(caps=(80.0,)).update(torch.ones(1, 1, 1, 2), torch.ones(1, 1, 1, 2),
                                                 ["day-clear"])

    def test_skipped_per_cap_and_keys(self):
        # image 1 has GT only beyond 40 m: skipped at 40 m, counted at 80 m.
        gt = torch.tensor([[10.0, 20.0], [50.0, 60.0]]).view(2, 1, 1, 2)
        metric = ProtocolMetrics(caps=(80, 40), flip=False)
        metric.update(gt.clone(), gt, ["night-rain", "day-rain"])
        out = metric.compute()
        assert out["raw/40m/skipped"] == 1.0 and out["raw/80m/skipped"] == 0.0
        assert out["raw/40m/all/count"] == 1.0 and out["raw/80m/all/count"] == 2.0
        assert "raw/40m/day-rain/count" not in out and out["raw/80m/day-rain/count"] == 1.0
        assert out["med/40m/night/count"] == out["raw/40m/night/count"] == 1.0
        assert set(k.split("/")[0] for k in out) == {"raw", "med"}

    def test_agrees_with_depth_metrics(self):
        pred, gt = make_batch(5, 7, size=(6, 8))
        pred = torch.nn.functional.avg_pool2d(pred, 2)  # exercise the upsampling
        # one frame per condition, so that every evaluation group (DENSE's too) has images
        conditions = ["day-clear", "night-rain", "day-rain", "night-clear", "day-light-fog",
                      "day-dense-fog", "day-snow"]
        legacy = DepthMetrics(max_depth=50.0)
        legacy.update(pred, gt, conditions)
        protocol = ProtocolMetrics(caps=(50.0,), flip=False)
        protocol.update(pred, gt, conditions)
        old, new = legacy.compute(), protocol.compute()
        for group in EVAL_GROUPS:
            for name in METRIC_NAMES:
                assert new[f"raw/50m/{group}/{name}"] == pytest.approx(old[f"{group}/{name}"],
                                                                       rel=1e-9)
                assert new[f"med/50m/{group}/{name}"] == pytest.approx(
                    old[f"{group}/{name}_med"], rel=1e-9)

    def test_merge_state_and_validation(self):
        pred_a, gt_a = make_batch(20, 2)
        pred_b, gt_b = make_batch(21, 3)
        cond_a, cond_b = ["day-clear", "night-rain"], ["day-rain", "night-clear", "day-clear"]
        single = ProtocolMetrics(caps=(40, 80), flip=True)
        single.update(torch.cat([pred_a, pred_b]), torch.cat([gt_a, gt_b]), cond_a + cond_b,
                      depth_pp=torch.cat([pred_a, pred_b]) * 1.1)
        first, second = ProtocolMetrics(caps=(40, 80)), ProtocolMetrics(caps=(40, 80))
        first.update(pred_a, gt_a, cond_a, depth_pp=pred_a * 1.1)
        second.update(pred_b, gt_b, cond_b, depth_pp=pred_b * 1.1)
        first.merge_state(second)
        merged, expected = first.compute(), single.compute()
        assert merged.keys() == expected.keys()
        for key, value in expected.items():
            assert merged[key] == pytest.approx(value, rel=1e-12), key
        with pytest.raises(ValueError, match="min_depth"):
            ProtocolMetrics(caps=(0.05,))
        with pytest.raises(ValueError, match="caps"):
            ProtocolMetrics(caps=())

    def test_key_names(self):
        assert protocol_key("pp_med", 40.0, "night-rain", "a1") == "pp_med/40m/night-rain/a1"
        assert protocol_key("raw", 52.5, "", "skipped") == "raw/52.5m/skipped"
        assert cap_name(80) == "80m"
        with pytest.raises(ValueError, match="mode"):
            protocol_key("gt", 80, "all", "a1")
