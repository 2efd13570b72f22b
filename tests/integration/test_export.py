"""md4all.deploy: ONNX, TorchScript and AOTInductor parity with PyTorch, metadata, CLI."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from helpers import randomize_batchnorm_statistics, run_module
from md4all.config import conf_dir
from md4all.convert import write_checkpoint
from md4all.deploy.export import SUFFIXES, export, main
from md4all.deploy.model import DeployedDepthNet, ExportError, load_depth_net
from md4all.deploy.runtime import TorchScriptRunner, load_exported
from md4all.methods.build import build_module

SIZE = (64, 128)


def _checkpoint(path: Path, mode: str = "dataset", seed: int = 0) -> Path:
    """A small random md4all checkpoint (synthetic ResNet, normalisation ``mode``) at 64x128."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["dataset=synthetic", f"model.normalizer.mode={mode}",
                                          "paths.root_dir=.", "paths.run_dir=."])
    torch.manual_seed(seed)
    module = build_module(cfg.model, cfg.method)
    randomize_batchnorm_statistics(module)
    return write_checkpoint(module, path, extra={"input_size": list(SIZE)})


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _checkpoint(tmp_path_factory.mktemp("export") / "model.ckpt")


def _images(batch: int, seed: int = 5) -> torch.Tensor:
    return torch.rand(batch, 3, *SIZE, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("fmt", ["onnx", "torchscript", "aoti"])
def test_exported_model_matches_pytorch(tmp_path: Path, checkpoint: Path, fmt: str) -> None:
    if fmt == "onnx":
        pytest.importorskip("onnxruntime")
    out = tmp_path / f"depth{SUFFIXES[fmt]}"
    result = export(checkpoint, fmt, out)
    assert result.max_abs_error < 1e-3  # metres
    assert result.info.input_size == SIZE and result.info.format == fmt
    runner = load_exported(out)
    assert runner.info == result.info
    reference = DeployedDepthNet(load_depth_net(checkpoint), fold=False)
    folded = DeployedDepthNet(load_depth_net(checkpoint))
    images = _images(3)  # another batch size than the export's example: the batch is dynamic
    with torch.inference_mode():
        expected = reference(images)
        expected_net = load_depth_net(checkpoint).predict_depth(images, ["day"] * 3)
        expected_folded = folded(images)
    actual = runner(images)
    assert actual.shape == (3, 1, *SIZE) and actual.dtype == torch.float32
    torch.testing.assert_close(actual, expected, rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(expected, expected_net, rtol=0, atol=0)
    torch.testing.assert_close(expected_folded, expected, rtol=1e-5, atol=1e-4)
    assert float(actual.min()) >= 0.1 - 1e-5 and float(actual.max()) <= 80.0 + 1e-3
    if fmt == "aoti":
        with pytest.raises(ExportError, match="compiled for the CPU"):
            load_exported(out, device="cuda")


def test_onnx_file_has_a_recent_opset_and_a_dynamic_batch(tmp_path: Path, checkpoint: Path
                                                          ) -> None:
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    export(checkpoint, "onnx", tmp_path / "depth.onnx")
    model = onnx.load(str(tmp_path / "depth.onnx"))
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    dims = model.graph.input[0].type.tensor_type.shape.dim
    assert dims[0].dim_param == "batch" and [d.dim_value for d in dims[1:]] == [3, *SIZE]
    assert "BatchNormalization" not in {n.op_type for n in model.graph.node}  # folded


@pytest.mark.parametrize("mode", ["image", "batch"])
def test_image_statistics_normalisation_exports(tmp_path: Path, mode: str) -> None:
    pytest.importorskip("onnxruntime")
    ckpt = _checkpoint(tmp_path / "model.ckpt", mode=mode)
    for fmt, name in (("onnx", "depth.onnx"), ("torchscript", "depth.pt")):
        assert export(ckpt, fmt, tmp_path / name).max_abs_error < 1e-3


def test_daytime_normalisation_is_exported_per_condition(tmp_path: Path) -> None:
    ckpt = _checkpoint(tmp_path / "model.ckpt", mode="daytime")
    with pytest.raises(ExportError, match="--condition day or --condition night"):
        export(ckpt, "torchscript", tmp_path / "none.pt")
    assert not (tmp_path / "none.pt").exists()
    net = load_depth_net(ckpt)
    images = _images(2)
    outputs = {}
    for condition in ("day", "night"):
        result = export(ckpt, "torchscript", tmp_path / f"{condition}.pt", condition=condition)
        assert result.info.condition == condition and result.max_abs_error < 1e-3
        outputs[condition] = TorchScriptRunner(result.path)(images)
        with torch.inference_mode():
            expected = net.predict_depth(images, [f"{condition}-clear"] * 2)
        torch.testing.assert_close(outputs[condition], expected, rtol=1e-5, atol=1e-3)
    assert not torch.allclose(outputs["day"], outputs["night"])


def test_refuses_to_overwrite(tmp_path: Path, checkpoint: Path) -> None:
    out = tmp_path / "depth.pt"
    out.write_bytes(b"keep me")
    with pytest.raises(FileExistsError, match="refusing to overwrite"):
        export(checkpoint, "torchscript", out)
    assert out.read_bytes() == b"keep me"
    export(checkpoint, "torchscript", out, overwrite=True)
    assert load_exported(out).info.input_size == SIZE


def test_a_checkpoint_of_another_module_is_refused(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import lightning as L

    import md4all.methods.build as build

    monkeypatch.setattr(build, "load_module", lambda path: L.LightningModule())
    with pytest.raises(ExportError, match=r"gan.ckpt holds no md4all depth method"):
        load_depth_net(tmp_path / "gan.ckpt")


def test_export_entry_point_prints_the_parity(tmp_path: Path, checkpoint: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    assert main([str(checkpoint), "--format", "torchscript", "--out", str(tmp_path / "depth.pt"),
                 "--height", "64", "--width", "192"]) == 0
    out = capsys.readouterr().out
    assert "max abs error vs PyTorch:" in out and "[B,3,64,192]" in out
    assert main([str(checkpoint), "--format", "torchscript", "--out", str(tmp_path / "x.pt"),
                 "--height", "70", "--width", "128"]) == 2
    assert "multiples of 32" in capsys.readouterr().err


def test_format_auto_writes_the_fastest_format(tmp_path: Path, checkpoint: Path,
                                               monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture) -> None:
    import md4all.deploy.export as export_module

    formats = ("onnx", "torchscript") if importlib.util.find_spec("onnxruntime") else (
        "torchscript",)
    monkeypatch.setattr(export_module, "AUTO_FORMATS", formats)  # AOTInductor: the slow test
    result = export(checkpoint, "auto", tmp_path / "depth.onnx")
    assert set(result.timings) == set(formats) and all(t > 0 for t in result.timings.values())
    assert result.format == min(result.timings, key=result.timings.__getitem__)
    assert result.path == tmp_path / f"depth{export_module.SUFFIXES[result.format]}"
    assert result.path.is_file() and result.max_abs_error < 1e-3
    assert main([str(checkpoint), "--format", "auto", "--out", str(tmp_path / "again")]) == 0
    assert "written: " + str(tmp_path / "again") in capsys.readouterr().out


def test_format_auto_leaves_out_what_cannot_be_built(checkpoint: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import md4all.deploy.export as export_module

    real = export_module.serialize

    def serialize(model, fmt, *args, **kwargs):  # AOTInductor without a compiler, say
        if fmt == "aoti":
            raise RuntimeError("no C++ compiler")
        return real(model, fmt, *args, **kwargs)

    monkeypatch.setattr(export_module, "serialize", serialize)
    depth_net = load_depth_net(checkpoint)
    best, ms = export_module.fastest_format(
        lambda f: export_module.deployed_model(depth_net, f), SIZE, ("aoti", "torchscript"),
        timer=lambda calls: {name: 0.5 for name in calls})
    assert (best, ms) == ("torchscript", {"torchscript": 500.0})
    with pytest.raises(ExportError, match="no format could be exported"):
        export_module.fastest_format(lambda f: export_module.deployed_model(depth_net, f), SIZE,
                                     ("aoti",))


@pytest.mark.slow
def test_format_auto_times_all_three(tmp_path: Path, checkpoint: Path) -> None:
    result = export(checkpoint, "auto", tmp_path / "depth")
    assert set(result.timings) == {"onnx", "torchscript", "aoti"} and result.path.is_file()


@pytest.mark.slow
def test_module_entry_point_runs(tmp_path: Path, checkpoint: Path) -> None:
    """``python -m md4all.deploy.export`` reaches :func:`main` (one subprocess)."""
    done = run_module("md4all.deploy.export", str(checkpoint), "--format", "torchscript", "--out",
                      str(tmp_path / "depth.pt"), cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    assert "max abs error vs PyTorch:" in done.stdout and (tmp_path / "depth.pt").is_file()
