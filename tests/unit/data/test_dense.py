"""DENSE reader (md4all.data.dense) on a tiny tree in the real on-disk formats."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from scipy.spatial.transform import Rotation

from fixtures.dense import (
    HEIGHT,
    SCALE,
    TRANSFORMS,
    WIDTH,
    TinyDense,
    make_tiny_dense,
    surface_scan,
)
from md4all.check import run_check
from md4all.config import conf_dir
from md4all.data import keys
from md4all.data.conditions import (
    DAY_CLEAR,
    DAY_DENSE_FOG,
    DAY_LIGHT_FOG,
    DAY_SNOW,
    DENSE_CONDITIONS,
    groups_of,
)
from md4all.data.dense import formats, lidar
from md4all.data.dense.dataset import DenseDepth
from md4all.io import ImageReadError, PointCloudReadError

VAL_FILES = ["val_clear_day", "light_fog_day", "dense_fog_day", "snow_day"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> TinyDense:
    return make_tiny_dense(tmp_path_factory.mktemp("dense"))


def val_reader(tiny: TinyDense, **kwargs) -> DenseDepth:
    args = {"split": "val", "split_files": VAL_FILES, "conditions": DENSE_CONDITIONS,
            "frame_ids": [0], "load_depth": True, **kwargs}
    return DenseDepth(tiny.root, **args)


def train_reader(tiny: TinyDense, **kwargs) -> DenseDepth:
    args = {"split": "train", "split_files": ["train_clear_day"], "frame_ids": [0, -1, 1],
            "load_depth": False, "history_range": [-2, 2], **kwargs}
    return DenseDepth(tiny.root, **args)


class TestFormats:
    def test_split_ids(self, tiny):
        ids = formats.read_split(tiny.root / "splits" / "snow_day.txt")
        assert ids == [tiny.ids["snow"], tiny.ids["snow_cover"], tiny.ids["fog"]]

    def test_bad_split_line_names_file_and_line(self, tmp_path):
        path = tmp_path / "x.txt"
        path.write_text("2018-02-03_10-00-00,00100\n2018-02-03_10-00-00_00200\n")
        with pytest.raises(formats.DenseFormatError, match=r"x\.txt:2"):
            formats.read_split(path)
        with pytest.raises(formats.DenseLayoutError, match="missing.txt"):
            formats.read_split(tmp_path / "missing.txt")

    @pytest.mark.parametrize(("labels", "expected"), [
        ({"daytime": {"day": True}, "weather": {"clear": True}}, DAY_CLEAR),
        ({"daytime": {"day": True}, "weather": {"light_fog": True}}, DAY_LIGHT_FOG),
        ({"daytime": {"day": True}, "weather": {"dense_fog": True}}, DAY_DENSE_FOG),
        ({"daytime": {"day": True}, "weather": {"snow": True}}, DAY_SNOW),
        ({"daytime": {"day": True}, "weather": {"clear": True},
          "meta": {"environment": {"full_snow_coverage": True}}}, DAY_SNOW),
        ({"daytime": {"day": False, "night": True}, "weather": {"clear": True}}, None),
        ({"daytime": {"day": True}, "weather": {"rain": True}}, None),
        ({"bad_sensor": True, "daytime": {}, "weather": {}}, None),  # the label tool's form
        ({}, None),
    ])
    def test_condition_of_labels(self, labels, expected):
        assert formats.condition_of_labels(labels) == expected

    def test_truncated_json_names_file(self, tiny, tmp_path):
        root = tmp_path / "root"
        make_calibration_copy(tiny, root)
        path = root / formats.CAMERA_CALIB
        path.write_text(path.read_text()[:200])
        with pytest.raises(formats.DenseFormatError, match="calib_cam_stereo_left.json"):
            formats.read_calibration(root)
        (root / formats.TF_TREE).unlink()
        (root / formats.CAMERA_CALIB).write_text((tiny.root / formats.CAMERA_CALIB).read_text())
        with pytest.raises(formats.DenseLayoutError, match="calib_tf_tree_full.json"):
            formats.read_calibration(root)

    def test_can_value(self, tiny, tmp_path):
        sid = tiny.ids["train"]
        assert formats.read_can_value(tiny.root, formats.SPEED_FOLDER, formats.SPEED_KEY,
                                      sid) == pytest.approx(36.6)
        assert formats.read_can_value(tmp_path, formats.SPEED_FOLDER, formats.SPEED_KEY,
                                      sid) is None
        bad = tmp_path / formats.SPEED_FOLDER / f"{sid}.json"
        bad.parent.mkdir(parents=True)
        bad.write_text(json.dumps({"VehSpd": 3.0}))
        with pytest.raises(formats.DenseFormatError, match="VehSpd_Disp"):
            formats.read_can_value(tmp_path, formats.SPEED_FOLDER, formats.SPEED_KEY, sid)


def make_calibration_copy(tiny: TinyDense, root):
    root.mkdir()
    for name in (formats.CAMERA_CALIB, formats.TF_TREE):
        (root / name).write_text((tiny.root / name).read_text())


class TestCalibration:
    def test_chain_matches_independent_composition(self, tiny):
        cal = formats.read_calibration(tiny.root)
        poses = {}
        for child in ("lidar_hdl64_s3_roof", "cam_stereo_left_optical"):
            _, t, q = TRANSFORMS[child]
            poses[child] = (Rotation.from_quat(q).as_matrix(), np.asarray(t))
        R_l, t_l = poses["lidar_hdl64_s3_roof"]
        R_c, t_c = poses["cam_stereo_left_optical"]
        # x_cam = R_c^T (R_l x_lidar + t_l - t_c)
        np.testing.assert_allclose(cal.T_cam_lidar[:3, :3], R_c.T @ R_l, atol=1e-12)
        np.testing.assert_allclose(cal.T_cam_lidar[:3, 3], R_c.T @ (t_l - t_c), atol=1e-12)
        # the official KITTI export's Tr_velo_to_cam (spec §5, 6 decimals)
        expected = [[0.008166, -0.999965, -0.001533, 0.087497],
                    [-0.007155, 0.001475, -0.999973, -0.416403],
                    [0.999941, 0.008176, -0.007143, -0.695558]]
        np.testing.assert_allclose(cal.T_cam_lidar[:3], expected, atol=2e-6)

    def test_projection_by_hand(self, tiny):
        cal = formats.read_calibration(tiny.root)
        assert cal.size == (HEIGHT, WIDTH)
        fx, cx, cy = 2355.722801 / SCALE, 988.138054 / SCALE, 508.051838 / SCALE
        points = np.array([[20.0, 1.0, 0.5], [10.0, -2.0, -1.0], [-5.0, 0.0, 0.0],
                           [15.0, 30.0, 0.0]])
        uv, depth = lidar.project_to_image(points, cal.T_cam_lidar, cal.P, cal.size)
        cam = (cal.T_cam_lidar[:3, :3] @ points[:2].T).T + cal.T_cam_lidar[:3, 3]
        np.testing.assert_allclose(depth, cam[:, 2])  # behind and far-left points are dropped
        np.testing.assert_allclose(uv[0], fx * cam[:, 0] / cam[:, 2] + cx)
        np.testing.assert_allclose(uv[1], fx * cam[:, 1] / cam[:, 2] + cy)
        K = cal.intrinsics()
        assert K[0, 0] == pytest.approx(fx) and K[1, 2] == pytest.approx(cy)


class TestClutterFilter:
    def test_dror_removes_planted_clutter_and_keeps_surfaces(self, tiny):
        for role in ("fog", "dense_fog", "snow", "snow_cover", "val_clear"):
            sid = tiny.ids[role]
            scan = DenseDepth.read_points(tiny.root / formats.lidar_relpath(sid, "strongest"))
            surfaces = len(tiny.surfaces[sid])
            assert len(scan) == surfaces + tiny.clutter[sid]
            keep = lidar.dror_mask(scan[:, :3])
            assert keep.sum() == surfaces, role  # every surface point, no clutter point
            assert lidar.clutter_mask(scan[:, :3], "none").sum() == len(scan)
        assert tiny.clutter[tiny.ids["snow"]] == 30

    def test_dror_radius_rule(self):
        # two points 0.1 m apart at 10 m: radius 3 * 0.16 deg * 10 m = 0.084 m < 0.1 -> removed
        pair = np.array([[10.0, 0.0, 0.0], [10.0, 0.1, 0.0]])
        assert not lidar.dror_mask(pair, min_neighbors=1).any()
        assert lidar.dror_mask(pair, radius_multiplier=4.0, min_neighbors=1).all()  # 0.112 m
        assert lidar.dror_mask(pair * 0.01, min_neighbors=1).all()  # min_radius 0.04 m wins

    def test_depth_map_equals_clutter_free_scan(self, tiny):
        reader = val_reader(tiny)
        index = reader.conditions_of_items().index(DAY_SNOW)
        sid = reader.samples[index]["id"]
        cal = reader.calibration
        clean = lidar.depth_map(tiny.surfaces[sid], cal.T_cam_lidar, cal.P, cal.size, "none")
        filtered = reader.depth(index)
        unfiltered = val_reader(tiny, clutter_filter="none").depth(index)
        np.testing.assert_array_equal(filtered, clean)
        assert (unfiltered != clean).sum() > 5  # the planted flakes are in view

    def test_prefilter(self):
        points = np.array([[1.0, 0.5, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [-9.0, 0.0, 0.0]])
        np.testing.assert_array_equal(lidar.prefilter(points), points[2:3])


class TestReader:
    def test_conditions_and_groups(self, tiny):
        reader = val_reader(tiny)
        # the fog sample, also listed in snow_day, is read once (label: light fog)
        assert reader.conditions_of_items() == [DAY_CLEAR, DAY_LIGHT_FOG, DAY_DENSE_FOG,
                                                DAY_SNOW, DAY_SNOW]
        groups = [groups_of(c) for c in reader.conditions_of_items()]
        assert groups[1] == ["fog", "all"] and groups[2] == ["dense-fog", "all"]
        assert groups[3] == ["snow", "all"] and groups[0] == ["day-clear", "all"]
        only_fog = val_reader(tiny, conditions=[DAY_LIGHT_FOG])
        assert [s["id"] for s in only_fog.samples] == [tiny.ids["fog"]]

    def test_item_contract(self, tiny):
        reader = val_reader(tiny)
        item = reader[0]
        assert item[keys.IMAGE][0].shape == (HEIGHT, WIDTH, 3)
        assert item[keys.DEPTH_GT].shape == (1, HEIGHT, WIDTH)
        assert item[keys.DEPTH_GT].max() <= 20.0 * 1.1
        assert item[keys.SAMPLE_ID] == tiny.ids["val_clear"]
        assert item[keys.FILENAME] == {0: f"cam_stereo_left_lut/{tiny.ids['val_clear']}.png"}
        assert keys.POSE_GT not in item
        assert reader.translated_path(0, "fog").relative_to(tiny.root).as_posix() == (
            f"translated/fog/cam_stereo_left_lut/{tiny.ids['val_clear']}.png")

    def test_can_filters(self, tiny):
        reader = train_reader(tiny)
        assert [s["id"] for s in reader.samples] == [tiny.ids["train"]]
        assert reader.stats["dropped"] == {"static": 1, "turning": 1, "no CAN": 1,
                                           "other condition": 1, "unlabelled": 1}
        loose = train_reader(tiny, min_speed_kmh=0.0, max_steering_deg=30.0)
        assert {s["id"] for s in loose.samples} == {tiny.ids[r] for r in
                                                     ("train", "train_static", "train_turning")}
        unfiltered = train_reader(tiny, use_can_filters=False, frame_ids=[0])
        assert len(unfiltered) == 4  # no-CAN sample kept too

    def test_keyframe_triplet_and_velocity(self, tiny):
        item = train_reader(tiny)[0]
        sid = tiny.ids["train"]
        assert item[keys.FILENAME] == {-1: f"cam_stereo_left_raw_history_-1/{sid}.png",
                                       0: f"cam_stereo_left_lut/{sid}.png",
                                       1: f"cam_stereo_left_raw_history_1/{sid}.png"}
        step = 36.6 / 3.6 / 10.0  # km/h -> m per frame at 10 Hz
        for fid in (-1, 1):
            pose = item[keys.POSE_GT][fid]
            assert np.linalg.norm(pose[:3, 3]) == pytest.approx(step, rel=1e-6)
            np.testing.assert_array_equal(pose[:3, :3], np.eye(3))
        faster = train_reader(tiny, frame_rate_hz=30.0)[0][keys.POSE_GT][1]
        assert np.linalg.norm(faster[:3, 3]) == pytest.approx(step / 3, rel=1e-6)

    def test_clip_targets(self, tiny):
        reader = train_reader(tiny, targets="clip")
        assert len(reader) == 3  # offsets -1, 0, +1 have both neighbours in -2..2
        ids = [reader[i][keys.SAMPLE_ID] for i in range(3)]
        sid = tiny.ids["train"]
        assert ids == [f"{sid}@-1", sid, f"{sid}@+1"]
        assert reader.filenames(0) == {-1: f"cam_stereo_left_raw_history_-2/{sid}.png",
                                       0: f"cam_stereo_left_raw_history_-1/{sid}.png",
                                       1: f"cam_stereo_left_lut/{sid}.png"}
        with pytest.raises(ValueError, match="load_depth needs targets='keyframe'"):
            train_reader(tiny, targets="clip", load_depth=True)

    def test_missing_and_truncated_files_name_the_file(self, tiny):
        reader = val_reader(tiny)
        scan = reader.depth_path(0)
        backup = scan.read_bytes()
        try:
            scan.write_bytes(backup[:-7])
            with pytest.raises(PointCloudReadError, match=scan.name):
                reader[0]
            scan.unlink()
            with pytest.raises(PointCloudReadError, match=scan.name):
                reader[0]
        finally:
            scan.write_bytes(backup)
        image = tiny.root / reader.filenames(1)[0]
        backup = image.read_bytes()
        try:
            image.write_bytes(backup[: len(backup) // 2])
            with pytest.raises(ImageReadError, match=image.name):
                reader[1]
        finally:
            image.write_bytes(backup)
        with pytest.raises(formats.DenseLayoutError, match="nope.txt"):
            val_reader(tiny, split_files=["nope"])

    def test_bad_arguments(self, tiny):
        with pytest.raises(ValueError, match="unknown DENSE conditions"):
            val_reader(tiny, conditions=["night-clear"])
        with pytest.raises(ValueError, match="lidar echo"):
            val_reader(tiny, lidar_echo="first")
        with pytest.raises(ValueError, match="clutter_filter"):
            val_reader(tiny, clutter_filter="dbscan")


def test_surface_scan_is_a_full_ring_pattern():
    scan = surface_scan()
    assert len(scan) == 26 * math.ceil(360 / 0.16)
    assert np.hypot(scan[:, 0], scan[:, 1]).max() == pytest.approx(20.0, rel=1e-5)


def test_dataset_dense_composes_and_reads_the_fixture(tiny):
    """``dataset=dense`` composes for training; its val/train factories read the fixture."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["dataset=dense", "paths.root_dir=/x",
                                          f"dataset.root={tiny.root}",
                                          "dataset.reader.history_range=[-2,2]"])
    val = instantiate(cfg.data.val)(transform=None)
    assert val.conditions_of_items() == [DAY_CLEAR, DAY_LIGHT_FOG, DAY_SNOW, DAY_SNOW]
    train = instantiate(cfg.data.train)(transform=None)
    assert len(train) == 3 and train.frame_ids == (-1, 0, 1)  # clip targets


def test_preflight_check_counts_next_to_the_paper(tiny, tmp_path):
    """``python -m md4all.data check dataset=dense`` counts per split and condition."""
    result = run_check(["dataset=dense", f"dataset.root={tiny.root}",
                        "dataset.reader.history_range=[-2,2]", f"paths.root_dir={tmp_path}"],
                       sample=None, workers=1, min_free_gb=0.0)
    for row in ("| train | day-clear | 3 | 7,947 |", "| val | day-clear | 1 | 289 |",
                "| val | day-light-fog | 1 | 543 |", "| val | day-snow | 2 | 1,281 |"):
        assert row in result.report
    assert "static 1, turning 1, unlabelled 1" in result.report


def test_datamodule_serves_dense_batches(tiny, tmp_path):
    """A training batch holds the velocity targets; a val batch the GT at the rectified size."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[
            "dataset=dense", f"paths.root_dir={tmp_path}", f"dataset.root={tiny.root}",
            "dataset.reader.history_range=[-2,2]", "data.num_workers=0", "data.batch_size=2",
            "data.eval_batch_size=2", "dataset.height=64", "dataset.width=128", "mixing=none"])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    assert batch[keys.IMAGE_INPUT].shape == (2, 3, 64, 128)
    assert batch[keys.K][0, 0, 0] == pytest.approx(2355.722801 / SCALE * 128 / WIDTH, rel=1e-5)
    speed = batch[keys.POSE_GT][1][:, :3, 3].norm(dim=1)
    assert speed.tolist() == pytest.approx([36.6 / 3.6 / 10.0] * 2, rel=1e-5)
    val = next(iter(datamodule.val_dataloader()))
    assert val[keys.DEPTH_GT].shape == (2, 1, HEIGHT, WIDTH)
    assert list(val[keys.CONDITION]) == [DAY_CLEAR, DAY_LIGHT_FOG]
