"""python -m md4all.translation.train: run folder, checkpoints, sample grids, resume; configs."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import DictConfig

from fixtures.translation import translation_config as config
from helpers import run_module
from md4all.config import conf_dir
from md4all.data.augment import RandomErasing
from md4all.translation.image import ImageNight, ImageRain
from md4all.translation.train import train_translation


@pytest.fixture(scope="module")
def first_run(domains: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("translation") / "run"
    trainer = train_translation(config(domains, run_dir))
    assert trainer.current_epoch == 2  # translator.module: 1 constant + 1 decay epoch
    return run_dir


def test_run_folder(first_run: Path) -> None:
    assert (first_run / "config.yaml").is_file()
    assert (first_run / "checkpoints" / "last.ckpt").is_file()
    assert sorted(p.name for p in (first_run / "samples").iterdir()) == ["epoch0000.png",
                                                                         "epoch0001.png"]
    with (first_run / "logs" / "metrics.csv").open() as f:
        columns = next(csv.reader(f))
    for key in ("train/G/cycle_l1", "train/G/rec_l1", "train/D/refinement", "train/classifier"):
        assert key in columns


def test_resume_continues_the_schedule(first_run: Path, domains: tuple[Path, Path]) -> None:
    run_dir = first_run.parent / "resumed"
    trainer = train_translation(config(
        domains, run_dir, f"ckpt_path={first_run / 'checkpoints' / 'last.ckpt'}",
        "translator.module.n_epochs_decay=2"))
    assert trainer.current_epoch == 3
    assert [p.name for p in (run_dir / "samples").iterdir()] == ["epoch0002.png"]
    module = trainer.lightning_module
    lr = module.optimizers()[0].param_groups[0]["lr"]
    assert lr == pytest.approx(2e-4 * (1 - 3 / 3))  # factor(3) with n_epochs 1, decay 2


def test_never_overwrites_a_run(first_run: Path, domains: tuple[Path, Path]) -> None:
    with pytest.raises(FileExistsError, match="already holds a run"):
        train_translation(config(domains, first_run))


def test_bad_inputs_fail_before_a_run_folder_exists(domains: tuple[Path, Path],
                                                    tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="translate.domain_a="):
        train_translation(config(domains, tmp_path / "a", f"translate.domain_a={tmp_path}/none"))
    with pytest.raises(ValueError, match="no networks to train"):
        train_translation(config(domains, tmp_path / "b", "translator=image_night"))
    with pytest.raises(ValueError, match="multiple of 4"):
        train_translation(config(domains, tmp_path / "c", "translate.load_size=[30,30]"))
    assert not any(tmp_path.iterdir())


class TestConfigs:
    def test_translators_compose_with_the_specs_defaults(self, domains: tuple[Path, Path],
                                                         tmp_path: Path) -> None:
        fork = config(domains, tmp_path, "translator=forkgan").translator.module
        assert (fork.architecture, fork.ngf, fork.n_blocks, fork.norm, fork.disc_scales) == (
            "forkgan", 64, 9, "none", 3)
        assert (fork.lambda_cycle, fork.lambda_rec, fork.lambda_perceptual,
                fork.lambda_classifier, fork.lambda_identity) == (10.0, 10.0, 20.0, 1.0, 0.0)
        assert (fork.lr, fork.beta1, fork.eps, fork.pool_size) == (2e-4, 0.5, 1e-4, 50)
        cycle = config(domains, tmp_path, "translator=cyclegan").translator.module
        assert (cycle.architecture, cycle.norm, cycle.disc_scales, cycle.lambda_identity) == (
            "cyclegan", "instance", 1, 0.5)
        tiny = instantiate(config(domains, tmp_path, "translator=cyclegan_tiny").translator.module)
        assert tiny.hparams.ngf == 8 and tiny.architecture == "cyclegan"

    def test_image_translators_instantiate(self, domains: tuple[Path, Path],
                                           tmp_path: Path) -> None:
        night = instantiate(config(domains, tmp_path, "translator=image_night").translator.transform)
        rain = instantiate(config(domains, tmp_path, "translator=image_rain").translator.transform)
        assert isinstance(night, ImageNight) and isinstance(rain, ImageRain)
        assert night.describe() == ImageNight().describe()
        assert rain.describe() == ImageRain().describe()

    @pytest.mark.parametrize(("dataset", "size"), [("nuscenes", (320, 576)),
                                                   ("robotcar", (320, 544)),
                                                   ("synthetic", (64, 128))])
    def test_translate_config_takes_the_datasets_size(self, dataset: str,
                                                      size: tuple[int, int]) -> None:
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            cfg = compose("translate", overrides=[f"dataset={dataset}", "translator=image_rain"])
        assert (cfg.dataset.height, cfg.dataset.width) == size
        assert cfg.translate.split == "train" and cfg.translate.source_condition == "day-clear"
        assert cfg.data.train.conditions == ["day-clear"]


class TestGanTableRows:
    """The paper's GAN table (RobotCar, md4all-DD): ForkGAN, CycleGAN, degraded ForkGAN."""

    @staticmethod
    def row(name: str, *overrides: str) -> DictConfig:
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            return compose("train", overrides=[f"ablation={name}", *overrides])

    def test_rows_exist(self) -> None:
        rows = {p.stem for p in (conf_dir() / "ablation").glob("gan_*.yaml")}
        assert rows == {"gan_cyclegan", "gan_forkgan", "gan_degraded_forkgan"}

    @pytest.mark.parametrize("name", ["gan_forkgan", "gan_cyclegan", "gan_degraded_forkgan"])
    def test_rows_are_robotcar_dd(self, name: str) -> None:
        cfg = self.row(name)
        assert cfg.dataset.name == "robotcar" and cfg.dataset.width == 544
        assert cfg.method._target_ == "md4all.methods.distillation.DayDistillation"
        assert cfg.model.normalizer.mode == "daytime"
        assert cfg.mixing.x is None and len(cfg.mixing.conditions) == 1  # x = 50 %
        assert cfg.augmentation.noise is None
        assert self.row(name, "dataset=synthetic").dataset.name == "synthetic"

    def test_which_translations_and_erasing(self) -> None:
        fork, cycle, degraded = (self.row(n) for n in ("gan_forkgan", "gan_cyclegan",
                                                       "gan_degraded_forkgan"))
        assert fork.mixing.conditions == ["night"] == degraded.mixing.conditions
        assert cycle.mixing.conditions == ["night-cyclegan"]
        assert fork.augmentation.erasing is None and cycle.augmentation.erasing is None
        erasing = degraded.data.erasing
        assert erasing.probability == 0.1 and list(erasing.scale) == [0.05, 0.10]
        assert list(erasing.ratio) == [0.3, 3.3]

    def test_degraded_row_erasing_statistics(self) -> None:
        """10 % of the (translated) inputs get one black patch of 5-10 % of the image area."""
        erasing = RandomErasing(**self.row("gan_degraded_forkgan").augmentation.erasing)
        g = torch.Generator().manual_seed(0)
        image = torch.ones(3, 64, 128)
        erased = [erasing(image, g) for _ in range(2000)]
        changed = [e for e in erased if not torch.equal(e, image)]
        assert 0.08 < len(changed) / len(erased) < 0.12
        areas = [float((e == 0).all(0).float().mean()) for e in changed]
        assert min(areas) >= 0.04 and max(areas) <= 0.11


@pytest.mark.slow
def test_the_entry_point_runs(domains: tuple[Path, Path], tmp_path: Path) -> None:
    out = run_module(
        "md4all.translation.train", "translator=forkgan_tiny",
        f"translate.domain_a={domains[0]}", f"translate.domain_b={domains[1]}",
        "translate.load_size=[24,24]", "translate.num_workers=0", "translate.length=2",
        f"hydra.run.dir={tmp_path / 'run'}", "trainer.enable_progress_bar=false",
        cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "run" / "checkpoints" / "last.ckpt").is_file()
