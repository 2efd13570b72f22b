"""Tests for md4all.io: images, point clouds and JSON, and their error messages."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from md4all.io import (
    ImageReadError,
    PointCloudReadError,
    read_image,
    read_lidar_bin,
    write_image_atomic,
    write_json_atomic,
    write_lidar_bin,
)


def _rgb(h: int = 12, w: int = 20) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


class TestReadImage:
    def test_rgb_channel_order(self, tmp_path: Path) -> None:
        bgr = np.zeros((4, 6, 3), dtype=np.uint8)
        bgr[..., 2] = 200  # OpenCV stores BGR: this is a red image
        bgr[0, 0] = (10, 20, 30)
        cv2.imwrite(str(tmp_path / "red.png"), bgr)
        rgb = read_image(tmp_path / "red.png")
        assert rgb.shape == (4, 6, 3) and rgb.dtype == np.uint8
        assert (rgb[1:, :, 0] == 200).all() and (rgb[1:, :, 1:] == 0).all()
        assert tuple(rgb[0, 0]) == (30, 20, 10)

    def test_grey_png_expands_to_three_channels(self, tmp_path: Path) -> None:
        grey = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
        cv2.imwrite(str(tmp_path / "g.png"), grey)
        rgb = read_image(tmp_path / "g.png")
        assert rgb.shape == (3, 4, 3)
        np.testing.assert_array_equal(rgb[..., 1], grey)

    def test_write_read_roundtrip_png_exact_and_no_temp_left(self, tmp_path: Path) -> None:
        img = _rgb()
        write_image_atomic(tmp_path / "sub" / "x.png", img)
        np.testing.assert_array_equal(read_image(tmp_path / "sub" / "x.png"), img)
        assert [p.name for p in (tmp_path / "sub").iterdir()] == ["x.png"]

    def test_write_read_roundtrip_jpeg_close(self, tmp_path: Path) -> None:
        img = np.full((16, 16, 3), (200, 50, 100), dtype=np.uint8)
        write_image_atomic(tmp_path / "x.jpg", img)
        back = read_image(tmp_path / "x.jpg").astype(int)
        assert np.abs(back - img).max() <= 4

    def test_write_rejects_non_rgb(self, tmp_path: Path) -> None:
        with pytest.raises(ValueError, match=r"\[H,W,3\] uint8"):
            write_image_atomic(tmp_path / "x.png", np.zeros((4, 4), dtype=np.uint8))

    def test_missing_file(self, tmp_path: Path) -> None:
        path = tmp_path / "nope.jpg"
        with pytest.raises(ImageReadError, match="does not exist") as err:
            read_image(path)
        assert str(path) in str(err.value) and err.value.path == path
        assert isinstance(err.value, OSError)

    @pytest.mark.parametrize("keep", [0.5, -2, -1])
    def test_truncated_jpeg(self, tmp_path: Path, keep: float) -> None:
        ok, buf = cv2.imencode(".jpg", _rgb(64, 64))
        data = buf.tobytes()
        cut = int(len(data) * keep) if keep > 0 else len(data) + int(keep)
        path = tmp_path / "cut.jpg"
        path.write_bytes(data[:cut])
        with pytest.raises(ImageReadError, match="truncated JPEG") as err:
            read_image(path)
        assert str(path) in str(err.value)

    def test_jpeg_with_trailing_padding_is_accepted(self, tmp_path: Path) -> None:
        write_image_atomic(tmp_path / "a.jpg", _rgb())
        data = (tmp_path / "a.jpg").read_bytes()
        (tmp_path / "b.jpg").write_bytes(data + b"\x00\x00\n")
        np.testing.assert_array_equal(
            read_image(tmp_path / "b.jpg"), read_image(tmp_path / "a.jpg")
        )

    def test_truncated_png(self, tmp_path: Path) -> None:
        ok, buf = cv2.imencode(".png", _rgb())
        path = tmp_path / "cut.png"
        path.write_bytes(buf.tobytes()[:-5])
        with pytest.raises(ImageReadError, match="truncated PNG") as err:
            read_image(path)
        assert str(path) in str(err.value)

    def test_garbage_and_empty(self, tmp_path: Path) -> None:
        (tmp_path / "g.jpg").write_bytes(b"this is not an image at all")
        with pytest.raises(ImageReadError, match="cannot decode"):
            read_image(tmp_path / "g.jpg")
        (tmp_path / "e.jpg").write_bytes(b"")
        with pytest.raises(ImageReadError, match="empty"):
            read_image(tmp_path / "e.jpg")


class TestLidarBin:
    def test_roundtrip_and_devkit_parity(self, tmp_path: Path) -> None:
        from nuscenes.utils.data_classes import LidarPointCloud

        pts = np.random.default_rng(1).normal(size=(37, 5)).astype(np.float32)
        path = tmp_path / "x.pcd.bin"
        write_lidar_bin(path, pts)
        assert path.stat().st_size == 37 * 20
        back = read_lidar_bin(path)
        assert back.dtype == np.float32 and back.shape == (37, 5)
        np.testing.assert_array_equal(back, pts)
        np.testing.assert_array_equal(LidarPointCloud.from_file(str(path)).points, pts[:, :4].T)

    def test_wrong_length_names_file(self, tmp_path: Path) -> None:
        path = tmp_path / "bad.pcd.bin"
        path.write_bytes(np.zeros(21, dtype=np.float32).tobytes())  # 84 bytes = 4.2 points
        with pytest.raises(PointCloudReadError, match="84 bytes is not a multiple of 20") as err:
            read_lidar_bin(path)
        assert str(path) in str(err.value)

    def test_missing_names_file(self, tmp_path: Path) -> None:
        path = tmp_path / "none.pcd.bin"
        with pytest.raises(PointCloudReadError, match="does not exist") as err:
            read_lidar_bin(path)
        assert str(path) in str(err.value)

    def test_write_rejects_wrong_shape(self, tmp_path: Path) -> None:
        with pytest.raises(ValueError, match=r"\[N,5\]"):
            write_lidar_bin(tmp_path / "x.pcd.bin", np.zeros((3, 4)))


def test_write_json_atomic(tmp_path: Path) -> None:
    obj = {"a": [1, 2.5, "x"], "b": None}
    write_json_atomic(tmp_path / "d" / "x.json", obj)
    assert json.loads((tmp_path / "d" / "x.json").read_text()) == obj
    assert [p.name for p in (tmp_path / "d").iterdir()] == ["x.json"]


def test_write_npy_atomic_round_trip_and_no_pickles(tmp_path) -> None:
    import numpy as np
    import pytest

    from md4all.io import write_npy_atomic

    array = np.arange(6, dtype=np.float32).reshape(2, 3)
    write_npy_atomic(tmp_path / "a" / "x.npy", array)
    assert np.array_equal(np.load(tmp_path / "a" / "x.npy"), array)
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["x.npy"]  # no temporary left
    with pytest.raises(ValueError):
        write_npy_atomic(tmp_path / "o.npy", np.array([{"a": 1}], dtype=object))


def test_video_header_known_values_and_unreadable_file(tmp_path: Path) -> None:
    from md4all.io import VideoReadError, video_header

    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 12.0, (32, 16))
    for level in (0, 100, 200):
        writer.write(np.full((16, 32, 3), level, np.uint8))
    writer.release()
    count, fps = video_header(path)
    assert count == 3 and fps == pytest.approx(12.0)
    bad = tmp_path / "notes.mp4"
    bad.write_text("not a video")
    with pytest.raises(VideoReadError, match="notes.mp4: OpenCV cannot open this video"):
        video_header(bad)
