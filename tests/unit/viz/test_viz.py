"""Tests for md4all.viz: colour maps and depth grids."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from md4all.viz.colormap import (
    colorize,
    colorize_depth,
    colorize_disparity,
    colorize_sparse_depth,
)
from md4all.viz.figures import save_depth_grid

# Published end colours of matplotlib's maps (RGB), which OpenCV's maps reproduce.
PLASMA_LOW, PLASMA_HIGH = (13, 8, 135), (240, 249, 33)
MAGMA_HIGH = (252, 253, 191)


def luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(np.float64) @ np.array([0.299, 0.587, 0.114])


class TestColorize:
    @pytest.mark.parametrize("cmap", ["magma", "plasma", "turbo", "viridis"])
    def test_shape_and_dtype(self, cmap):
        out = colorize(np.random.default_rng(0).random((5, 7)), cmap=cmap)
        assert out.shape == (5, 7, 3) and out.dtype == np.uint8

    def test_rgb_order(self):
        out = colorize(np.array([[0.0, 1.0]]), cmap="plasma")
        assert tuple(out[0, 0]) == PLASMA_LOW and tuple(out[0, 1]) == PLASMA_HIGH

    def test_magma_brightness_is_monotonic(self):
        out = colorize(np.linspace(0.0, 1.0, 256)[None], cmap="magma")
        brightness = out[0].astype(np.int64).sum(axis=1)
        assert np.all(np.diff(brightness) >= 0) and brightness[-1] - brightness[0] > 600
        assert np.all(np.diff(luminance(out[0])) > -0.5)  # luma up to 8-bit LUT rounding
        assert tuple(out[0, -1]) == MAGMA_HIGH

    def test_range_clipping_and_defaults(self):
        values = np.array([[-5.0, 0.0, 0.5, 1.0, 7.0]])
        clipped = colorize(values, vmin=0.0, vmax=1.0, cmap="plasma")
        assert tuple(clipped[0, 0]) == tuple(clipped[0, 1]) == PLASMA_LOW
        assert tuple(clipped[0, 4]) == tuple(clipped[0, 3]) == PLASMA_HIGH
        auto = colorize(values, cmap="plasma")  # min/max of the data
        assert tuple(auto[0, 0]) == PLASMA_LOW and tuple(auto[0, 4]) == PLASMA_HIGH
        assert tuple(auto[0, 3]) != PLASMA_HIGH

    def test_invalid_and_non_finite_are_black(self):
        values = torch.tensor([[1.0, float("nan"), 3.0], [4.0, 5.0, float("inf")]])
        mask = np.array([[True, False, False], [False, False, False]])
        out = colorize(values, invalid=mask)
        assert np.all(out[0, 0] == 0) and np.all(out[0, 1] == 0) and np.all(out[1, 2] == 0)
        assert luminance(out[1, 1]) > luminance(out[0, 2]) > 0

    def test_constant_input_and_errors(self):
        assert np.all(colorize(np.full((2, 2), 3.0), cmap="plasma") == PLASMA_LOW)
        with pytest.raises(ValueError, match="unknown colour map"):
            colorize(np.zeros((2, 2)), cmap="rainbow")
        with pytest.raises(ValueError, match=r"\[H,W\]"):
            colorize(np.zeros((2, 2, 2)))
        with pytest.raises(ValueError, match="mask shape"):
            colorize(np.zeros((2, 2)), invalid=np.zeros((3, 3), dtype=bool))


class TestColorizeDisparity:
    def test_95th_percentile_saturates(self):
        disp = np.arange(100, dtype=np.float64).reshape(10, 10)  # p95 = 94.05
        out = colorize_disparity(torch.from_numpy(disp)[None])
        assert out.shape == (10, 10, 3)
        flat = out.reshape(-1, 3)
        assert all(tuple(c) == PLASMA_HIGH for c in flat[95:])
        assert tuple(flat[90]) != PLASMA_HIGH
        assert tuple(flat[0]) == PLASMA_LOW  # normalised from 0


class TestColorizeDepth:
    def test_near_is_bright_and_scale_is_fixed(self):
        depth = np.array([[1.0, 5.0, 20.0, 80.0, 0.0]])
        out = colorize_depth(depth, max_depth=80.0)
        lum = luminance(out[0])
        assert lum[0] > lum[1] > lum[2] > lum[3]
        assert np.all(out[0, 4] == 0)  # no depth -> black
        other = colorize_depth(np.array([[5.0, 60.0]]), max_depth=80.0)
        assert np.array_equal(other[0, 0], out[0, 1])  # same depth, same colour

    def test_bad_range(self):
        with pytest.raises(ValueError, match="min_depth"):
            colorize_depth(np.ones((2, 2)), max_depth=0.5)


class TestColorizeSparseDepth:
    def test_points_over_dimmed_background(self):
        background = np.full((9, 9, 3), 200, dtype=np.uint8)
        depth = np.zeros((9, 9))
        depth[4, 4] = 2.0
        depth[0, 8] = 95.0  # beyond max_depth: not drawn
        depth[8, 0] = 0.5  # below 1 m: not drawn
        out = colorize_sparse_depth(depth, 80.0, background=background, radius=1)
        expected = colorize_depth(np.array([[2.0]]), 80.0)[0, 0]
        assert np.array_equal(out[4, 4], expected)
        assert np.array_equal(out[3, 4], expected) and np.array_equal(out[4, 5], expected)
        assert np.all(out[0, 8] == 80) and np.all(out[8, 0] == 80)  # 40 % of 200
        assert np.all(out[1, 1] == 80)

    def test_near_point_drawn_on_top(self):
        depth = np.zeros((5, 6))
        depth[2, 2] = 3.0  # near
        depth[2, 3] = 50.0  # far neighbour; dots of radius 1 overlap
        out = colorize_sparse_depth(depth, 80.0, radius=1)
        near = colorize_depth(np.array([[3.0]]), 80.0)[0, 0]
        far = colorize_depth(np.array([[50.0]]), 80.0)[0, 0]
        assert np.array_equal(out[2, 3], near) and np.array_equal(out[2, 4], far)
        assert np.all(out[0, 0] == 0)  # black without a background

    def test_radius_zero_and_shape_check(self):
        depth = np.zeros((4, 4))
        depth[1, 2] = 10.0
        out = colorize_sparse_depth(depth, 80.0, radius=0)
        assert np.count_nonzero(out.any(axis=2)) == 1 and out[1, 2].any()
        with pytest.raises(ValueError, match="background"):
            colorize_sparse_depth(depth, 80.0, background=np.zeros((4, 5, 3), np.uint8))


def solid(height: int, width: int, rgb: tuple[int, int, int]) -> np.ndarray:
    return np.broadcast_to(np.array(rgb, np.uint8), (height, width, 3)).copy()


class TestSaveDepthGrid:
    def test_png_size_and_content(self, tmp_path):
        rows = [
            [solid(20, 30, (255, 0, 0)), solid(10, 15, (0, 255, 0))],  # 2nd resized to 20x30
            [solid(40, 20, (0, 0, 255))],
        ]
        path = save_depth_grid(tmp_path / "grid.png", rows)
        assert path == tmp_path / "grid.png"
        bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert bgr.shape == (60, 60, 3)
        rgb = bgr[..., ::-1]
        assert tuple(rgb[5, 5]) == (255, 0, 0)
        assert tuple(rgb[15, 45]) == (0, 255, 0)
        assert tuple(rgb[50, 10]) == (0, 0, 255)
        assert tuple(rgb[50, 40]) == (0, 0, 0)  # padding right of the narrow row

    def test_labels_add_margins(self, tmp_path):
        rows = [[solid(20, 30, (90, 90, 90))] * 2, [solid(20, 30, (90, 90, 90))] * 2]
        plain = cv2.imread(str(save_depth_grid(tmp_path / "a.png", rows)))
        labelled = cv2.imread(
            str(
                save_depth_grid(
                    tmp_path / "b.png", rows, row_labels=["day", "night"], col_labels=["RGB", "d"]
                )
            )
        )
        assert plain.shape == (40, 60, 3)
        assert labelled.shape[0] > 40 and labelled.shape[1] > 60
        margin_h, margin_w = labelled.shape[0] - 40, labelled.shape[1] - 60
        assert labelled[:margin_h].max() > 200  # white text in the column band
        assert labelled[margin_h:, :margin_w].max() > 200  # and in the row margin
        assert np.all(labelled[margin_h:, margin_w:] == plain)

    def test_refuses_to_overwrite(self, tmp_path):
        path = tmp_path / "grid.png"
        save_depth_grid(path, [[solid(4, 4, (1, 2, 3))]])
        before = path.read_bytes()
        with pytest.raises(FileExistsError, match="grid.png"):
            save_depth_grid(path, [[solid(8, 8, (9, 9, 9))]])
        assert path.read_bytes() == before
        save_depth_grid(path, [[solid(8, 8, (9, 9, 9))]], overwrite=True)
        assert cv2.imread(str(path)).shape == (8, 8, 3)

    def test_input_errors(self, tmp_path):
        with pytest.raises(ValueError, match=r"panel \[0\]\[1\]"):
            save_depth_grid(tmp_path / "x.png", [[solid(4, 4, (0, 0, 0)), np.zeros((4, 4))]])
        with pytest.raises(ValueError, match="row labels"):
            save_depth_grid(tmp_path / "x.png", [[solid(4, 4, (0, 0, 0))]], row_labels=["a", "b"])
        with pytest.raises(ValueError, match=".png"):
            save_depth_grid(tmp_path / "x.jpg", [[solid(4, 4, (0, 0, 0))]])
        assert not any(tmp_path.iterdir())
