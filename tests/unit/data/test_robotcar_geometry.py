"""RobotCar maths against independent references: demosaic, LUT, VO interpolation, laser."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial.transform import Rotation

from fixtures.robotcar import LMS_FRONT, bayer_gbrg, write_camera_model
from md4all.data.robotcar import camera, formats, laser
from md4all.data.robotcar.poses import PoseTrack, build_se3

SIZE = (120, 160)
INTRINSICS = (100.0, 90.0, 80.0, 60.0)


def _model(tmp_path: Path, shift: tuple[float, float] = (0.0, 0.0)) -> formats.CameraModel:
    write_camera_model(tmp_path / "models", SIZE, INTRINSICS, shift)
    return formats.read_camera_model(tmp_path / "models")


def test_demosaic_reconstructs_a_flat_scene_inside_and_reflects_at_borders() -> None:
    rgb = np.broadcast_to(np.array([200, 100, 50], dtype=np.uint8), (8, 10, 3))
    out = camera.demosaic(bayer_gbrg(np.ascontiguousarray(rgb)))
    inner = out[1:-1, 1:-1]
    np.testing.assert_allclose(inner, np.broadcast_to([200.0, 100.0, 50.0], inner.shape))
    # Corner (0,0) is a G site; with 'reflect' borders (d c b a | a b c d) its R neighbours are
    # (1,0) (weight 2/4) and the mirrored (1,-1) (weight 1/4): R = 0.75 * 200.
    assert out[0, 0, 0] == pytest.approx(150.0)


def test_demosaic_matches_scipy_reflect_convolution() -> None:
    mosaic = np.random.default_rng(3).integers(0, 256, size=(6, 8)).astype(np.float64)
    rows, cols = np.mgrid[0:6, 0:8] % 2
    masks = {"r": (rows == 1) & (cols == 0), "g": rows == cols, "b": (rows == 0) & (cols == 1)}
    k_g = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]]) / 4
    k_rb = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]]) / 4
    expected = np.stack([ndimage.convolve(mosaic * masks[c], k_g if c == "g" else k_rb,
                                          mode="reflect") for c in "rgb"], axis=-1)
    np.testing.assert_allclose(camera.demosaic(mosaic.astype(np.uint8)), expected, atol=1e-9)


def test_demosaic_interpolates_gbrg_neighbours() -> None:
    mosaic = np.random.default_rng(1).integers(0, 256, size=(8, 8)).astype(np.uint8)
    m = mosaic.astype(np.float64)
    out = camera.demosaic(mosaic, "gbrg")
    # gbrg: G at (even, even) and (odd, odd), B at (even, odd), R at (odd, even).
    r, c = 3, 4  # an R site
    assert out[r, c, 0] == m[r, c]
    assert out[r, c, 1] == pytest.approx((m[r - 1, c] + m[r + 1, c] + m[r, c - 1] + m[r, c + 1]) / 4)
    assert out[r, c, 2] == pytest.approx(
        (m[r - 1, c - 1] + m[r - 1, c + 1] + m[r + 1, c - 1] + m[r + 1, c + 1]) / 4)
    r, c = 3, 5  # a G site on an R row: R left/right, B above/below
    assert out[r, c, 0] == pytest.approx((m[r, c - 1] + m[r, c + 1]) / 2)
    assert out[r, c, 2] == pytest.approx((m[r - 1, c] + m[r + 1, c]) / 2)


def test_lut_undistortion_of_a_known_mapping(tmp_path: Path) -> None:
    image = np.random.default_rng(2).uniform(0, 255, size=(*SIZE, 3))
    model = _model(tmp_path, shift=(1.0, 0.0))  # u = col + 1, v = row
    assert model.lut.shape == (SIZE[0] * SIZE[1], 2)
    out = camera.undistort(image, model.lut)
    np.testing.assert_allclose(out[:, :-1], image[:, 1:])
    assert np.all(out[:, -1] == 0)  # samples outside the source are 0
    half = camera.undistort(image, _model(tmp_path, shift=(0.0, 0.5)).lut)
    np.testing.assert_allclose(half[:-1], (image[:-1] + image[1:]) / 2)
    with pytest.raises(ValueError, match="LUT has"):
        camera.undistort(image[:10], model.lut)


def _vo(tmp_path: Path, rows: list[tuple[int, list[float]]]) -> formats.VisualOdometry:
    lines = [formats.VO_HEADER]
    previous = rows[0][0] - 1000
    for t, comp in rows:
        lines.append(",".join([str(t), str(previous), *(str(v) for v in comp)]))
        previous = t
    path = tmp_path / "vo.csv"
    path.write_text("\n".join(lines) + "\n")
    return formats.read_vo(path)


def test_euler_convention_matches_scipy() -> None:
    rpy = [0.1, -0.3, 0.7]
    expected = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()
    np.testing.assert_allclose(build_se3([1, 2, 3, *rpy])[:3, :3], expected, atol=1e-12)


def test_vo_identity_translation_and_yaw(tmp_path: Path) -> None:
    zero = _vo(tmp_path, [(1000, [0] * 6), (2000, [0] * 6)])
    np.testing.assert_allclose(PoseTrack(zero).relative(1500, 1000), np.eye(4), atol=1e-12)
    moving = _vo(tmp_path, [(t, [1, 0, 0, 0, 0, 0]) for t in (1000, 2000, 3000)])
    correct, sdk = PoseTrack(moving), PoseTrack(moving, sdk=True)
    assert correct.relative(2500, 1000)[0, 3] == pytest.approx(1.5)
    assert sdk.relative(2500, 1000)[0, 3] == pytest.approx(1.0)  # zero-order hold (A.9)
    assert correct.relative(1000, 2500)[0, 3] == pytest.approx(-1.5)
    yaw = _vo(tmp_path, [(t, [0, 0, 0, 0, 0, 0.2]) for t in (1000, 2000)])
    c, s = math.cos(0.1), math.sin(0.1)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(PoseTrack(yaw).relative(1500, 1000)[:3, :3], rz, atol=1e-12)
    np.testing.assert_allclose(PoseTrack(yaw, sdk=True).relative(1500, 1000), np.eye(4),
                               atol=1e-12)
    with pytest.raises(ValueError, match="outside the VO range"):
        correct.at(9000)


def _write_scans(folder: Path, scans: dict[int, np.ndarray]) -> np.ndarray:
    folder.mkdir(parents=True, exist_ok=True)
    for t, pts in scans.items():
        (folder / f"{t}.bin").write_bytes(np.asarray(pts, dtype="<f8").tobytes())
    return np.array(sorted(scans), dtype=np.int64)


def test_laser_point_lands_on_the_expected_pixel(tmp_path: Path) -> None:
    model = _model(tmp_path)
    track = PoseTrack(_vo(tmp_path, [(t, [2, 0, 0, 0, 0, 0]) for t in (1000, 2000, 3000, 4000)]))
    G_laser = build_se3(LMS_FRONT)
    # One point in the scan plane, scanned at t=3000 when the car was 4 m ahead of t=1000.
    stamps = _write_scans(tmp_path / "lms_front", {3000: [[0.4, -0.5, 7.0]]})
    cloud = laser.accumulate(tmp_path / "lms_front", stamps, track, G_laser, np.eye(4), 1000,
                             span=5000)
    R = Rotation.from_euler("ZYX", LMS_FRONT[:2:-1]).as_matrix()
    vehicle = R @ np.array([0.4, -0.5, 0.0]) + np.array(LMS_FRONT[:3]) + [4.0, 0.0, 0.0]
    np.testing.assert_allclose(cloud[:, 0], vehicle, atol=1e-9)
    uv, depth = camera.project(cloud, model, SIZE)
    fx, fy, cx, cy = INTRINSICS
    np.testing.assert_allclose(uv[:, 0], [cx + fx * vehicle[1] / vehicle[0],
                                          cy + fy * vehicle[2] / vehicle[0]], atol=1e-9)
    assert depth[0] == pytest.approx(vehicle[0])
    image = camera.depth_image(uv, depth, SIZE)
    assert image[0, round(uv[1, 0]), round(uv[0, 0])] == pytest.approx(vehicle[0], rel=1e-6)
    assert np.count_nonzero(image) == 1


def test_points_behind_or_outside_are_dropped_and_nearest_wins(tmp_path: Path) -> None:
    model = _model(tmp_path)
    fx, fy, cx, cy = INTRINSICS
    points = np.array([
        [10.0, 0.0, 0.0],  # centre
        [5.0, 0.0, 0.0],  # same pixel, nearer: kept
        [-10.0, 0.0, 0.0],  # behind
        [10.0, 10.0, 0.0],  # u = 180 > W - 1
        [10.0, -7.96, 0.0],  # u = 0.4 < 0.5
        [10.0, (SIZE[1] - 1 - cx) / fx * 10, (SIZE[0] - 1 - cy) / fy * 10],  # corner, kept
    ]).T
    uv, depth = camera.project(points, model, SIZE)
    assert depth.tolist() == pytest.approx([10.0, 5.0, 10.0])
    image = camera.depth_image(uv, depth, SIZE)
    assert image[0, 60, 80] == pytest.approx(5.0)
    assert image[0, SIZE[0] - 1, SIZE[1] - 1] == pytest.approx(10.0)
    assert np.count_nonzero(image) == 2


def test_sdk_accumulation_differs_from_the_correct_one(tmp_path: Path) -> None:
    """SDK (A.10): scan k gets the held pose of scan k+1; the last scan is dropped."""
    track_rows = [(t, [1, 0, 0, 0, 0, 0]) for t in (1000, 2000, 3000, 4000)]
    vo = _vo(tmp_path, track_rows)
    scans = {1500: [[5.0, 0.0, 1.0]], 2500: [[5.0, 0.0, 1.0]], 3500: [[5.0, 0.0, 1.0]]}
    stamps = _write_scans(tmp_path / "lms", scans)
    G = np.eye(4)
    good = laser.accumulate(tmp_path / "lms", stamps, PoseTrack(vo), G, G, 1000, span=3000)
    sdk = laser.accumulate(tmp_path / "lms", stamps, PoseTrack(vo, sdk=True), G, G, 1000,
                           span=3000)
    np.testing.assert_allclose(good[0], [5.5, 6.5, 7.5])  # x = 5 + interpolated travel
    np.testing.assert_allclose(sdk[0], [6.0, 7.0])  # poses of 2500 / 3500 held at 2000 / 3000


def test_truncated_scan_is_reported_by_name(tmp_path: Path) -> None:
    path = tmp_path / "1000.bin"
    path.write_bytes(b"\0" * 30)
    with pytest.raises(formats.ScanReadError, match="1000.bin.*multiple of 24"):
        formats.read_lms_scan(path)
