"""ImageNet encoder files: real-data defaults, routing per family, preflight checks, hub cache.

No test touches the network: URLs point at a closed local port, and TORCH_HOME is a fresh folder
(tests/conftest.py); the weight files are random tensors in the public files' key layout.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from helpers import REPO, run_module
from md4all.config import conf_dir
from md4all.eval.tables import load_tables, run_registry
from md4all.models.efficientnet import EfficientNet
from md4all.models.pretrained import FAMILIES, check_encoder_weights
from md4all.models.resnet import ResNetEncoder
from md4all.models.weights import WeightsError, WeightsMismatchError, cached_url_path

OFFLINE = "http://127.0.0.1:9"  # the discard port: connection refused at once
TARGET_FAMILY = {"md4all.models.resnet.ResNetEncoder": "resnet18",
                 "md4all.models.efficientnet.EfficientNet": "efficientnet_b5_ap"}


def _compose(*overrides: str):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose("train", overrides=[*overrides, "paths.root_dir=/tmp",
                                           "paths.run_dir=/tmp/run"])


@pytest.fixture(scope="module")
def family_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A random ResNet-18 and EfficientNet-B5 file in the public layout (no hash in the name)."""
    folder = tmp_path_factory.mktemp("imagenet")
    files = {"resnet18": folder / "resnet18.pth", "efficientnet_b5_ap": folder / "b5_ap.pth"}
    torch.save(ResNetEncoder(18).encoder.state_dict(), files["resnet18"])
    torch.save(EfficientNet(keep_classifier=True).state_dict(), files["efficientnet_b5_ap"])
    return files


def test_real_data_defaults_to_the_public_imagenet_files() -> None:
    resnet = _compose("dataset=nuscenes").model
    assert Path(resnet.encoder.weights).name == FAMILIES["resnet18"].file_name
    assert resnet.depth_net.encoder.weights == resnet.pose_net.encoder.weights \
        == resnet.encoder.weights
    assert _compose("dataset=robotcar").model.encoder.weights == resnet.encoder.weights
    adabins = _compose("dataset=nuscenes", "ablation=sup_all").model.depth_net.encoder.weights
    assert Path(adabins).name == FAMILIES["efficientnet_b5_ap"].file_name
    # from scratch: the synthetic world, weights=none, or the model's own key
    assert _compose("dataset=synthetic").model.depth_net.encoder.weights is None
    assert _compose("dataset=nuscenes", "weights=none").model.depth_net.encoder.weights is None
    assert _compose("dataset=nuscenes", "model.encoder.weights=null") \
        .model.pose_net.encoder.weights is None


def test_every_table_row_gets_the_file_of_its_encoder_family(tmp_path: Path) -> None:
    """The README's one command line for all rows: each row loads its own family's file."""
    args = ["weights.resnet18=/w/resnet18.pth", "weights.efficientnet_b5_ap=/w/b5.pth"]
    expected = {"resnet18": "/w/resnet18.pth", "efficientnet_b5_ap": "/w/b5.pth"}
    seen = set()
    for spec in run_registry(load_tables().values()).values():
        teacher = [f"teacher={tmp_path}"] if spec.teacher else []
        model = _compose(f"dataset={spec.dataset}", *spec.train, *teacher, *args).model
        for net in ("depth_net", "pose_net"):
            if net in model:
                family = TARGET_FAMILY[model[net].encoder._target_]
                assert model[net].encoder.weights == expected[family], (spec.name, net)
                seen.add(family)
    assert seen == set(FAMILIES)


def test_local_family_files_are_checked_against_their_family(family_files, tmp_path) -> None:
    resnet, b5 = str(family_files["resnet18"]), str(family_files["efficientnet_b5_ap"])
    check_encoder_weights({"resnet18": resnet, "efficientnet_b5_ap": b5}, resnet)
    with pytest.raises(WeightsMismatchError, match=rf"weights\.efficientnet_b5_ap={resnet}.*"
                       r"tf_efficientnet_b5_ap-9e82fae8\.pth"):
        check_encoder_weights({"resnet18": resnet, "efficientnet_b5_ap": resnet}, resnet)
    truncated = tmp_path / "resnet18-cut.pth"
    truncated.write_bytes(family_files["resnet18"].read_bytes()[:4096])
    with pytest.raises(WeightsError, match=rf"weights\.resnet18={truncated}"):
        check_encoder_weights({"resnet18": str(truncated)}, None)
    with pytest.raises(FileNotFoundError, match=rf"weights\.resnet18={tmp_path / 'nope.pth'}"):
        check_encoder_weights({"resnet18": str(tmp_path / "nope.pth")}, None)
    with pytest.raises(WeightsError, match="weights.resnet50: unknown encoder family"):
        check_encoder_weights({"resnet50": resnet}, None)


def test_a_file_whose_name_carries_a_hash_is_verified(family_files, tmp_path) -> None:
    named = tmp_path / "resnet18-f37072fd.pth"  # the public name, random content
    named.write_bytes(family_files["resnet18"].read_bytes())
    with pytest.raises(WeightsError, match=rf"{named}: SHA-256 .* f37072fd"):
        check_encoder_weights({"resnet18": str(named)}, None)


def test_offline_the_run_stops_with_the_file_its_url_and_the_keys(tmp_path: Path) -> None:
    url = f"{OFFLINE}/resnet18-f37072fd.pth"
    with pytest.raises(WeightsError) as error:
        check_encoder_weights({"resnet18": url}, url)
    message = str(error.value)
    for part in ("weights.resnet18:", url, str(cached_url_path(url)),
                 "weights.resnet18=/path/to/resnet18-f37072fd.pth", "weights.resnet18=null"):
        assert part in message
    assert "\n" not in message


def test_offline_a_real_data_run_prints_one_line_and_claims_nothing(tmp_path: Path) -> None:
    """``md4all.train dataset=nuscenes`` with the default ImageNet URL and no network: one error
    line (exit 2) before any work; here the URL's host is a closed local port."""
    url = f"{OFFLINE}/resnet18-f37072fd.pth"
    out = run_module("md4all.train", "dataset=nuscenes", f"weights.resnet18={url}",
                     f"paths.data_dir={tmp_path / 'data'}", f"hydra.run.dir={tmp_path / 'run'}",
                     cwd=tmp_path)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert lines[0].startswith("md4all.train: error: weights.resnet18: cannot download")
    assert url in lines[0] and "weights.resnet18=/path/to/resnet18-f37072fd.pth" in lines[0]
    assert not (tmp_path / "run" / "config.yaml").exists()  # not claimed


def test_a_url_is_read_from_the_hub_cache_and_hash_checked(family_files) -> None:
    data = family_files["resnet18"].read_bytes()
    url = f"{OFFLINE}/resnet18-{hashlib.sha256(data).hexdigest()[:8]}.pth"
    cached = cached_url_path(url)
    assert cached.is_relative_to(os.environ["TORCH_HOME"])
    cached.parent.mkdir(parents=True, exist_ok=True)
    cached.write_bytes(data)
    check_encoder_weights({"resnet18": url}, url)  # no download: it is in the cache
    loaded = ResNetEncoder(18, num_input_images=2, weights=url).encoder.state_dict()
    saved = torch.load(family_files["resnet18"], weights_only=True)
    assert torch.equal(loaded["layer3.1.conv2.weight"], saved["layer3.1.conv2.weight"])
    assert torch.allclose(loaded["conv1.weight"], saved["conv1.weight"].repeat(1, 2, 1, 1) / 2)
    cached.write_bytes(data[:-1] + bytes([data[-1] ^ 1]))  # one flipped bit
    with pytest.raises(WeightsError, match="SHA-256"):
        check_encoder_weights({"resnet18": url}, url)
    cached.unlink()


def test_table1_smoke_runs_every_row_with_both_family_files(family_files, tiny_world: Path,
                                                            tmp_path: Path) -> None:
    """``make table1-smoke ARGS=...`` as the README writes it (the command once crashed when the
    ResNet file reached the AdaBins rows)."""
    stamp = tmp_path / "installed"  # the venv this test runs in is installed
    stamp.touch()
    time.sleep(0.01)
    args = " ".join(f"weights.{k}={v}" for k, v in family_files.items())
    env = {**os.environ, "MD4ALL_DATA_DIR": str(tiny_world.parents[1]), "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        ["make", "-C", str(REPO), "table1-smoke", f"ARGS={args}", f"SMOKE_DIR={tmp_path / 'smoke'}",
         f"PY={sys.executable}", f"STAMP={stamp}"],
        capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    report = (tmp_path / "smoke" / "table1" / "table1.md").read_text()
    assert "(missing)" not in report
    # every training gets the files; the evaluations (networks from the checkpoint) do not
    assert result.stdout.count(args) >= len(load_tables()["table1"].our_rows)
    evaluations = [line for line in result.stdout.splitlines() if "md4all.evaluate " in line]
    assert evaluations and all(args not in line for line in evaluations)
    # and a swapped pair of files stops the first row before any work, naming the key and file
    swapped = (f"weights.resnet18={family_files['efficientnet_b5_ap']} "
               f"weights.efficientnet_b5_ap={family_files['resnet18']}")
    result = subprocess.run(
        ["make", "-C", str(REPO), "table1-smoke", f"ARGS={swapped}",
         f"SMOKE_DIR={tmp_path / 'swapped'}", f"PY={sys.executable}", f"STAMP={stamp}"],
        capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode != 0
    assert f"weights.resnet18={family_files['efficientnet_b5_ap']}" in result.stderr
    assert not list((tmp_path / "swapped").rglob("*.ckpt"))


def test_a_legacy_format_file_is_checked_too(tmp_path: Path) -> None:
    """The family check memory-maps the file; a pre-zip (legacy) file cannot be mapped and is
    read in full instead, as the run reads it."""
    legacy = tmp_path / "resnet18-legacy.pth"
    torch.save(ResNetEncoder(18).encoder.state_dict(), legacy, _use_new_zipfile_serialization=False)
    check_encoder_weights({"resnet18": str(legacy)}, str(legacy))
