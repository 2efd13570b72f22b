"""RobotCar preparation and reader on the tiny tree: filters, resumability, bad input, items."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fixtures.robotcar import TinyRobotCar, make_tiny_robotcar
from md4all.data.robotcar import formats
from md4all.data.robotcar import prepare as prep
from md4all.data.robotcar.dataset import RobotCarDepth
from md4all.data.robotcar.formats import DAY_SCENE, NIGHT_SCENE
from md4all.data.transforms import SampleTransform
from md4all.io import ImageReadError


@pytest.fixture()
def tree(tmp_path: Path) -> TinyRobotCar:
    prep.scene_context.cache_clear()
    return make_tiny_robotcar(tmp_path / "robotcar")


def _filtered(info: TinyRobotCar, full: bool, sdk: bool) -> set[int]:
    text = prep.filter_path(info.root, full, sdk).read_text().split()
    return {info.frames[DAY_SCENE].index(int(t)) for t in text}


def _outputs(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ("left_rgb" in str(p) or "synchronized" in p.name
                                or "lms_front_synchronized" in str(p) or "filter" in str(p))
            and "translated" not in str(p)}


def test_filters_drop_exactly_the_planted_frames(tree: TinyRobotCar) -> None:
    prep.prepare(tree.root)
    o, j, s, b = tree.overexposed, tree.jump, tree.static, tree.bonnet
    # Each bright frame spoils the keys whose triplet holds it; zero VO motion from s-1 to s
    # makes keys s-1 (next) and s (prev) static.
    expected = {o - 1, o, o + 1, j - 1, j, j + 1, s - 1, s}
    assert _filtered(tree, full=False, sdk=False) == expected
    prep.prepare(tree.root, sdk_interpolation=True, filter_full_image=True)
    # The authors' full-image means (Q13) also see the bright bonnet rows of frame b.
    assert _filtered(tree, full=True, sdk=True) == expected | {b - 1, b, b + 1}


def test_prepare_keeps_raw_images_is_idempotent_and_resumes(tree: TinyRobotCar,
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    raw = tree.root / DAY_SCENE / "stereo" / "left" / f"{tree.frames[DAY_SCENE][3]}.png"
    raw_bytes = raw.read_bytes()
    first = prep.prepare(tree.root)
    reference = _outputs(tree.root)
    assert raw.read_bytes() == raw_bytes
    assert first.counts["rgb_written"] == 16 + 6 and first.counts["depth_written"] == 10
    again = prep.prepare(tree.root)
    assert not any(k.endswith("_written") for k in again.counts), again.counts
    assert _outputs(tree.root) == reference

    # A run killed mid-way: remove some outputs, leave a stale temporary file, interrupt the
    # next run after 3 writes, then resume: the result equals the uninterrupted one.
    removed = [n for n in reference if "left_rgb" in n][:8]
    removed += [n for n in reference if n.endswith(".pcd.bin")][:2] + ["filter/" + next(
        p.name for p in (tree.root / "filter").iterdir())]
    for name in removed:
        (tree.root / name).unlink()
    stale = tree.root / DAY_SCENE / prep.RGB_DIR / ".x.png.abc.tmp"
    stale.write_bytes(b"partial")
    calls = {"n": 0}
    real = prep.write_image_atomic

    def interrupting(path: Path, rgb: np.ndarray) -> None:
        calls["n"] += 1
        if calls["n"] > 3:
            raise KeyboardInterrupt
        real(path, rgb)

    monkeypatch.setattr(prep, "write_image_atomic", interrupting)
    with pytest.raises(KeyboardInterrupt):
        prep.prepare(tree.root)
    monkeypatch.undo()
    assert calls["n"] == 4
    prep.prepare(tree.root)
    assert _outputs(tree.root) == reference
    assert not list(tree.root.rglob("*.tmp"))


def test_sdk_and_correct_depth_gt_differ(tree: TinyRobotCar) -> None:
    prep.prepare(tree.root)
    prep.prepare(tree.root, sdk_interpolation=True)
    t = tree.frames[DAY_SCENE][3]
    good = np.fromfile(prep.depth_dir(tree.root, DAY_SCENE, False) / f"{t}.pcd.bin", "<f4")
    sdk = np.fromfile(prep.depth_dir(tree.root, DAY_SCENE, True) / f"{t}.pcd.bin", "<f4")
    assert good.size != sdk.size or not np.allclose(good, sdk)


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        (lambda r: (r / NIGHT_SCENE / "vo" / "vo.csv").unlink(), "vo.csv does not exist"),
        (lambda r: (r / "models" / "stereo_wide_left.txt").unlink(), "stereo_wide_left.txt"),
        (lambda r: (r / "models" / "stereo_wide_left_distortion_lut.bin").unlink(),
         "distortion_lut.bin does not exist"),
        (lambda r: (r / "extrinsics" / "lms_front.txt").unlink(), "lms_front.txt does not"),
        (lambda r: (r / "splits" / f"{NIGHT_SCENE}_test.txt").unlink(), "_test.txt does not"),
        (lambda r: (r / "splits" / f"{DAY_SCENE}_test.txt").write_text("123\n"),
         "timestamp 123 is not a frame of"),
    ],
)
def test_bad_layout_names_the_file(tree: TinyRobotCar, breakage, message: str) -> None:
    breakage(tree.root)
    with pytest.raises((formats.RobotCarLayoutError, formats.RobotCarFormatError),
                       match=message):
        prep.prepare(tree.root)


def test_corrupt_inputs_fail_by_name_or_are_skipped_and_counted(tree: TinyRobotCar) -> None:
    t = tree.frames[DAY_SCENE][7]
    image = tree.root / DAY_SCENE / "stereo" / "left" / f"{t}.png"
    image.write_bytes(image.read_bytes()[:-30])
    scan = sorted((tree.root / NIGHT_SCENE / "lms_front").glob("*.bin"))[10]
    scan.write_bytes(scan.read_bytes()[:-5])
    with pytest.raises(ImageReadError, match=f"{t}.png.*truncated"):
        prep.prepare(tree.root)
    report = prep.prepare(tree.root, skip_bad=True)
    assert report.counts["rgb_bad"] == 1 and report.counts["depth_bad"] == 5
    assert any(scan.name in m for m in report.bad)
    assert tree.frames[DAY_SCENE].index(t) in _filtered(tree, full=False, sdk=False)


@pytest.mark.parametrize("official", [False, True])
def test_reader_items_crop_and_intrinsics(tree: TinyRobotCar, official: bool) -> None:
    prep.prepare(tree.root, sdk_interpolation=official, filter_full_image=official)
    kwargs = dict(intrinsics_height="official" if official else "cropped",
                  sdk_interpolation=official, filter_full_image=official)
    test = RobotCarDepth(tree.root, "test", ["day-clear", "night-clear"], [0], **kwargs)
    assert test.conditions_of_items() == ["day-clear"] * 2 + ["night-clear"] * 2
    item = test[2]
    H, W = tree.size
    assert item["image"][0].shape == (96, W, 3) and item["depth_gt"].shape == (1, 96, W)
    assert np.count_nonzero(item["depth_gt"]) > 20
    assert item["filename"][0] == f"{NIGHT_SCENE}/stereo/left_rgb/{tree.frames[NIGHT_SCENE][3]}.png"
    K = SampleTransform(64, 128)(item)["K"].numpy()
    fx, fy, cx, cy = tree.intrinsics
    rows = 120 if official else 96  # Q2: the authors scale row 1 by 320/960, not 320/768
    np.testing.assert_allclose([K[0, 0], K[0, 2]], [fx * 128 / W, cx * 128 / W], rtol=1e-6)
    np.testing.assert_allclose([K[1, 1], K[1, 2]], [fy * 64 / rows, cy * 64 / rows], rtol=1e-6)
    train = RobotCarDepth(tree.root, "train", ["day-clear"], [0, -1, 1], load_depth=False,
                          **kwargs)
    assert len(train) == 14 - len(_filtered(tree, official, official))
    sample = train[0]
    # key -> prev camera: the previous frame is step_m behind, so +step_m along the optical z.
    np.testing.assert_allclose(sample["pose_gt"][-1][:3, 3], [0, 0, tree.step_m], atol=1e-5)
    np.testing.assert_allclose(sample["pose_gt"][1][:3, 3], [0, 0, -tree.step_m], atol=0.01)
    assert train.translated_path(0, "night").is_file()


def test_reader_names_missing_prepared_files(tree: TinyRobotCar) -> None:
    with pytest.raises(formats.RobotCarLayoutError, match="filter_train_samples"):
        RobotCarDepth(tree.root, "train")
    with pytest.raises(formats.RobotCarLayoutError, match="val_stride_1.txt"):
        (tree.root / "splits" / f"{DAY_SCENE}_val_stride_1.txt").unlink()
        RobotCarDepth(tree.root, "val", frame_ids=[0])
