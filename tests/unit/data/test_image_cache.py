"""The resized-image cache gives exactly the uncached items and skips the decode when warm."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

import md4all.data.image_cache as image_cache
from md4all.config import conf_dir
from md4all.data import keys


def _val_dataset(tiny_world: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[
            "dataset=synthetic", "dataset.world.preset=tiny", "paths.run_dir=.",
            f"paths.root_dir={tiny_world.parents[2]}", f"paths.data_dir={tiny_world.parents[1]}",
            # smaller than the world's 128x64 images, so the cache really resizes
            "data.height=32", "data.width=64", *overrides,
        ])
    return instantiate(cfg.data).dataset("val")


def test_cached_items_equal_uncached(tiny_world: Path, tmp_path: Path,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    plain = _val_dataset(tiny_world)
    cached = _val_dataset(tiny_world, f"dataset.reader.image_cache_dir={tmp_path}")
    for i in (0, len(plain) - 1):
        a, b = plain[i], cached[i]
        assert a[keys.IMAGE_INPUT].shape == (3, 32, 64)
        for fid in a[keys.IMAGE]:
            assert torch.equal(a[keys.IMAGE][fid], b[keys.IMAGE][fid])
        assert torch.equal(a[keys.K], b[keys.K])
        assert torch.equal(a[keys.DEPTH_GT], b[keys.DEPTH_GT])  # projected at full size
    assert list(tmp_path.rglob("*.npz"))
    # Warm: the cache never decodes a source image again.
    monkeypatch.setattr(image_cache, "read_image", lambda path: pytest.fail(f"decoded {path}"))
    assert torch.equal(cached[0][keys.IMAGE_INPUT], plain[0][keys.IMAGE_INPUT])


def test_a_changed_source_is_read_again(tmp_path: Path) -> None:
    import cv2
    import numpy as np

    source = tmp_path / "img.png"
    cv2.imwrite(str(source), np.zeros((64, 128, 3), np.uint8))
    cache = image_cache.ResizedImageCache(tmp_path / "cache", 32, 64)
    first, size = cache.load(source)
    assert size == (64, 128) and first.shape == (32, 64, 3) and first.max() == 0
    cv2.imwrite(str(source), np.full((64, 128, 3), 200, np.uint8))
    import os
    os.utime(source, ns=(source.stat().st_atime_ns, source.stat().st_mtime_ns + 10**9))
    second, _ = cache.load(source)
    assert second.min() == 200


@pytest.mark.parametrize("intrinsics_height", ["cropped", "official"])
def test_robotcar_cached_items_equal_uncached(tmp_path: Path, intrinsics_height: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """The cache crops the bonnet before resizing, and K is scaled by the cropped size."""
    from fixtures.robotcar import make_tiny_robotcar
    from md4all.data.robotcar import prepare
    from md4all.data.robotcar.dataset import RobotCarDepth
    from md4all.data.transforms import SampleTransform

    prepare.scene_context.cache_clear()
    root = make_tiny_robotcar(tmp_path / "robotcar").root  # 160x120 images, 96 rows kept
    prepare.prepare(root)
    transform = SampleTransform(32, 64)
    common = dict(split="val", conditions=["day-clear", "night-clear"], frame_ids=[0, -1, 1],
                  intrinsics_height=intrinsics_height, transform=transform)
    plain = RobotCarDepth(root, **common)
    cached = RobotCarDepth(root, image_cache_dir=tmp_path / "cache", image_size=[32, 64],
                           **common)
    for i in (0, len(plain) - 1):
        a, b = plain[i], cached[i]
        assert b[keys.IMAGE_INPUT].shape == (3, 32, 64)
        for fid in a[keys.IMAGE]:
            assert torch.equal(a[keys.IMAGE][fid], b[keys.IMAGE][fid])
        assert torch.equal(a[keys.K], b[keys.K]) and torch.equal(a[keys.INV_K], b[keys.INV_K])
        assert b[keys.DEPTH_GT].shape == (1, 96, 160)  # cropped full resolution
        assert torch.equal(a[keys.DEPTH_GT], b[keys.DEPTH_GT])
    assert [p.name for p in (tmp_path / "cache").iterdir()] == ["32x64-bonnet-crop"]
    monkeypatch.setattr(image_cache, "read_image", lambda path: pytest.fail(f"decoded {path}"))
    assert torch.equal(cached[0][keys.IMAGE_INPUT], plain[0][keys.IMAGE_INPUT])


def test_a_crop_needs_a_tag(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="needs a tag"):
        image_cache.ResizedImageCache(tmp_path, 32, 64, keep_rows=lambda h: h // 2)
