"""Loading generators (ours, exported, the authors' released ForkGAN layout) and translators."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from md4all.translation.image import ImageNight, ImageRain
from md4all.translation.networks import CycleGenerator, ForkGenerator
from md4all.translation.translators import (
    GeneratorTranslator,
    authors_target,
    export_generator,
    file_sha256,
    load_generator,
)

from .test_networks import authors_layout

NAME = "forkgan_nuscenes_day_night"


@pytest.fixture(scope="module")
def authors_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``checkpoints/<name>/`` as the authors ship it, built from the spec's key layout only:
    G_A with plain keys, G_B saved from a DataParallel-style ``module.`` wrapper, a scaler."""
    folder = tmp_path_factory.mktemp("authors") / "checkpoints" / NAME
    folder.mkdir(parents=True)
    for suffix, prefix, seed in (("G_A", "", 1), ("G_B", "module.", 2)):
        g = torch.Generator().manual_seed(seed)
        state = {prefix + k: 0.02 * torch.randn(shape, generator=g)
                 for k, shape in authors_layout().items()}
        torch.save(state, folder / f"{NAME}_net_{suffix}.pth")
    torch.save({"scale": 65536.0, "growth_factor": 2.0}, folder / f"{NAME}_scaler.pth")
    return folder


class TestAuthorsWeights:
    def test_folder_loads_the_day_to_adverse_generator(self, authors_folder: Path) -> None:
        generator, source, target = load_generator(authors_folder)
        assert isinstance(generator, ForkGenerator) and not generator.training
        assert target == "night" and source["format"] == "authors"
        file = authors_folder / f"{NAME}_net_G_A.pth"
        assert source["path"] == str(file.resolve()) and source["sha256"] == file_sha256(file)
        saved = torch.load(file, weights_only=True)
        torch.testing.assert_close(generator.state_dict()["model_rec.17.weight"],
                                   saved["model_rec.17.weight"], rtol=0, atol=0)

    def test_b2a_reads_g_b_and_strips_the_module_prefix(self, authors_folder: Path) -> None:
        generator, source, target = load_generator(authors_folder / f"{NAME}_net_G_A.pth", "b2a")
        assert source["path"].endswith(f"{NAME}_net_G_B.pth") and target is None
        saved = torch.load(authors_folder / f"{NAME}_net_G_B.pth", weights_only=True)
        torch.testing.assert_close(generator.state_dict()["model_enc.1.weight"],
                                   saved["module.model_enc.1.weight"], rtol=0, atol=0)

    def test_translates_with_our_code(self, authors_folder: Path) -> None:
        generator, source, target = load_generator(authors_folder)
        translator = GeneratorTranslator(generator, source, target)
        images = torch.rand(2, 3, 32, 48)
        out = translator.translate(images)
        assert out.shape == images.shape and 0 <= out.min() and out.max() <= 1
        assert torch.equal(out, translator.translate(images))  # noise off (Q17)
        noisy = GeneratorTranslator(generator, source, target, noise=True)
        assert torch.equal(noisy.translate(images, [1, 2]), noisy.translate(images, [1, 2]))
        assert not torch.equal(noisy.translate(images, [1, 2]), out)

    def test_wrong_architecture_is_named(self, authors_folder: Path) -> None:
        with pytest.raises(ValueError, match="do not fit the generator"):
            load_generator(authors_folder, architecture={"ngf": 32})

    def test_converter_writes_an_md4all_generator(self, authors_folder: Path,
                                                  tmp_path: Path) -> None:
        out = export_generator(authors_folder, tmp_path / "night.pt")
        generator, source, target = load_generator(out)
        assert source["format"] == "md4all-export" and target == "night"
        original, _, _ = load_generator(authors_folder)
        for key, value in original.state_dict().items():
            assert torch.equal(generator.state_dict()[key], value)
        with pytest.raises(FileExistsError):
            export_generator(authors_folder, out)

    def test_target_from_the_released_names(self) -> None:
        assert authors_target("forkgan_nuscenes_day_rain") == "rain"
        assert authors_target("forkgan_robotcar_day_night") == "night"
        assert authors_target("latest") is None


def test_our_checkpoint_and_run_folder(tiny_checkpoint: Path) -> None:
    generator, source, target = load_generator(tiny_checkpoint.parents[1])  # the run folder
    assert source["format"] == "md4all" and target == "night"
    assert source["architecture"]["ngf"] == 8 and source["path"] == str(tiny_checkpoint)
    back, _, back_target = load_generator(tiny_checkpoint, "b2a")
    assert back_target is None
    assert not torch.equal(back.state_dict()["model_enc.1.weight"],
                           generator.state_dict()["model_enc.1.weight"])


def test_missing_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="translate.checkpoint"):
        load_generator(tmp_path / "nothing")
    with pytest.raises(FileNotFoundError, match="last.ckpt"):
        load_generator(tmp_path)
    torch.save({"weights": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="neither"):
        load_generator(tmp_path / "other.pt")


def test_cyclegan_generator_ignores_noise() -> None:
    translator = GeneratorTranslator(CycleGenerator(ngf=8, n_blocks=1), {"format": "test"},
                                     noise=True)
    assert translator.describe()["noise"] is False


class TestImageTranslators:
    @pytest.mark.parametrize("cls", [ImageNight, ImageRain])
    def test_shape_range_and_seeds(self, cls: type) -> None:
        translator = cls()
        images = torch.rand(2, 3, 32, 64)
        out = translator.translate(images, [7, 8])
        assert out.shape == images.shape and 0 <= out.min() and out.max() <= 1
        torch.testing.assert_close(translator.translate(images[1:], [8]), out[1:])
        assert not torch.equal(translator.translate(images, [9, 8])[0], out[0])

    def test_night_darkens_and_rain_flattens(self) -> None:
        images = torch.rand(1, 3, 32, 64) * 0.5 + 0.3
        assert ImageNight().translate(images, [0]).mean() < 0.5 * images.mean()
        assert ImageRain().translate(images, [0]).std() < images.std()

    def test_describe_is_json_able(self) -> None:
        import json

        record = ImageNight(exposure=0.2).describe()
        assert json.loads(json.dumps(record))["params"]["exposure"] == 0.2
        assert record["target"] == "night" and ImageRain().target == "rain"
