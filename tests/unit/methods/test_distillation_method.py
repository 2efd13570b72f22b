"""DayDistillation: a frozen, unsaved teacher on the clean frame; the student learns to follow."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch
from hydra import compose, initialize_config_dir
from torch.utils.data import DataLoader

from md4all.config import conf_dir
from md4all.data import keys
from md4all.eval.metrics import DepthMetrics, flip_post_process
from md4all.losses.distillation import DistillationLoss
from md4all.methods.build import build_module, load_module, resolve_checkpoint
from md4all.methods.distillation import DayDistillation
from md4all.methods.teacher import check_teacher, load_teacher_depth_net
from md4all.models.depth_net import DepthNet
from md4all.models.normalization import InputNormalizer

WIDTHS = [8, 8, 16, 16, 32]
SIZE = 64
DAY, NIGHT = (0.6, 0.1), (0.2, 0.3)  # the student's Daytime stats (distinct from the teacher's)


def _encoder(num_input_images: int) -> dict[str, Any]:
    return {"_target_": "md4all.models.resnet.ResNetEncoder", "num_layers": 18,
            "num_input_images": num_input_images, "stage_widths": WIDTHS,
            "blocks_per_stage": [1, 1, 1, 1], "weights": None}


def model_config(normalizer: dict[str, Any]) -> dict[str, Any]:
    """conf/model/resnet18.yaml with the synthetic size, resolved, with tiny widths."""
    return {
        "depth_net": {
            "_target_": "md4all.models.depth_net.DepthNet", "encoder": _encoder(1),
            "decoder": {"_target_": "md4all.models.depth_decoder.DepthDecoder",
                        "num_ch_enc": WIDTHS, "disp_bias_init": -4.6},
            "normalizer": normalizer, "min_depth": 0.1, "max_depth": 80.0,
        },
        "pose_net": {
            "_target_": "md4all.models.pose.PoseNet", "encoder": _encoder(2),
            "decoder": {"_target_": "md4all.models.pose.PoseDecoder", "num_ch_enc": WIDTHS,
                        "translation_scale": 1.0, "translation_bias": [0.0, 0.0, -0.8]},
            "normalizer": normalizer, "rotation_mode": "euler",
        },
    }


TEACHER_NORM = {"_target_": "md4all.models.normalization.InputNormalizer", "mode": "dataset",
                "dataset_stats": [0.45, 0.225]}
STUDENT_NORM = {"_target_": "md4all.models.normalization.InputNormalizer", "mode": "daytime",
                "day_stats": list(DAY), "night_stats": list(NIGHT)}

BASELINE = {  # conf/method/baseline.yaml, resolved
    "_target_": "md4all.methods.self_supervised.SelfSupervised",
    "loss": {"_target_": "md4all.losses.self_supervised.SelfSupervisedLoss",
             "photometric_weight": 1.0, "smoothness_weight": 1e-3, "velocity_weight": 0.02},
    "optimizer": {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 2e-4},
    "scheduler": {"_target_": "torch.optim.lr_scheduler.StepLR", "_partial_": True,
                  "step_size": 5, "gamma": 0.5},
    "flip_probability": 0.5, "eval_min_depth": 0.1, "eval_max_depth": 80.0,
}


def dd_config(teacher: str | None, **overrides: Any) -> dict[str, Any]:
    """conf/method/dd.yaml, resolved, without a scheduler and without flips."""
    return {
        "_target_": "md4all.methods.distillation.DayDistillation", "teacher": teacher,
        "loss": {"_target_": "md4all.losses.distillation.DistillationLoss",
                 "space": "disparity", "scales": None},
        "optimizer": {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 2e-4},
        "scheduler": None, "flip_probability": 0.0, "eval_min_depth": 0.1,
        "eval_max_depth": 80.0, **overrides,
    }


@pytest.fixture(scope="module")
def teacher_ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A baseline checkpoint in md4all.train's format, BN running stats moved off their init."""
    torch.manual_seed(0)
    module = build_module(model_config(TEACHER_NORM), BASELINE)
    module.train()
    with torch.no_grad():
        for _ in range(3):
            module.depth_net(torch.rand(4, 3, SIZE, SIZE), ["day-clear"] * 4)
    path = tmp_path_factory.mktemp("teacher") / "baseline.ckpt"
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams)}, path)
    return path


def make_dd(teacher: Path | str | None, **overrides: Any) -> DayDistillation:
    torch.manual_seed(1)
    teacher = None if teacher is None else str(teacher)
    return build_module(model_config(STUDENT_NORM), dd_config(teacher, **overrides))


def make_batch(n: int = 2, seed: int = 0) -> dict[str, Any]:
    """A collated batch of the contract; the depth input differs from the clean key frame."""
    g = torch.Generator().manual_seed(seed)
    return {
        keys.IMAGE: {0: torch.rand(n, 3, SIZE, SIZE, generator=g)},
        keys.IMAGE_INPUT: torch.rand(n, 3, SIZE, SIZE, generator=g) * 0.3,
        keys.CONDITION: ["day-clear"] * n,
        keys.INPUT_CONDITION: ["night-translated"] * n,
        keys.DEPTH_GT: torch.rand(n, 1, SIZE, SIZE, generator=g) * 40.0 + 1.0,
    }


def loader(batch: dict[str, Any]) -> DataLoader:
    """The batch's samples, re-collated by the default collate into the same batch."""
    n = batch[keys.IMAGE_INPUT].shape[0]
    samples = [{keys.IMAGE: {0: batch[keys.IMAGE][0][i]},
                keys.IMAGE_INPUT: batch[keys.IMAGE_INPUT][i],
                keys.CONDITION: batch[keys.CONDITION][i],
                keys.INPUT_CONDITION: batch[keys.INPUT_CONDITION][i],
                keys.DEPTH_GT: batch[keys.DEPTH_GT][i]} for i in range(n)]
    return DataLoader(samples, batch_size=n, shuffle=False)


def trainer(tmp_path: Path, max_steps: int = 3) -> L.Trainer:
    return L.Trainer(max_steps=max_steps, accelerator="cpu", logger=False,
                     enable_checkpointing=False, enable_progress_bar=False,
                     enable_model_summary=False, default_root_dir=tmp_path)


def reference_teacher(ckpt: Path) -> DepthNet:
    """The teacher as written in the checkpoint, without normalisation, in eval mode."""
    net = load_teacher_depth_net(ckpt)
    net.normalizer = InputNormalizer("none")
    return net.eval()


def test_teacher_frozen_outside_optimizer_and_checkpoints(teacher_ckpt: Path,
                                                          tmp_path: Path) -> None:
    module = make_dd(teacher_ckpt)
    student_before = {k: v.clone() for k, v in module.depth_net.state_dict().items()}
    fit = trainer(tmp_path)
    fit.fit(module, train_dataloaders=loader(make_batch()))
    assert fit.global_step == 3

    teacher = module.teacher
    assert all(not p.requires_grad for p in teacher.parameters())
    stored = load_teacher_depth_net(teacher_ckpt).state_dict()
    for name, value in teacher.state_dict().items():  # weights and BN buffers bit-identical
        assert torch.equal(value, stored[name]), name
    assert any(not torch.equal(v, student_before[k])
               for k, v in module.depth_net.state_dict().items())

    optimised = {id(p) for group in fit.optimizers[0].param_groups for p in group["params"]}
    assert optimised == {id(p) for p in module.depth_net.parameters()}
    assert not optimised & {id(p) for p in teacher.parameters()}

    expected_keys = {f"depth_net.{k}" for k in module.depth_net.state_dict()}
    assert set(module.state_dict()) == expected_keys
    ckpt = tmp_path / "dd.ckpt"
    fit.save_checkpoint(ckpt)
    saved = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert set(saved["state_dict"]) == expected_keys

    moved = tmp_path / "gone.ckpt"
    teacher_ckpt.rename(moved)
    try:
        rebuilt = load_module(ckpt)
    finally:
        moved.rename(teacher_ckpt)
    assert isinstance(rebuilt, DayDistillation)
    image, conditions = make_batch()[keys.IMAGE][0], ["day-clear"] * 2
    module.eval(), rebuilt.eval()
    with torch.no_grad():
        torch.testing.assert_close(rebuilt.depth_net(image, conditions)[0],
                                   module.depth_net(image, conditions)[0], rtol=0, atol=0)


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_teacher_bn_mode(teacher_ckpt: Path, tmp_path: Path, mode: str) -> None:
    module = make_dd(teacher_ckpt, teacher_bn_mode=mode)
    trainer(tmp_path).fit(module, train_dataloaders=loader(make_batch()))
    bn = module.teacher.encoder.encoder.bn1
    stored = load_teacher_depth_net(teacher_ckpt).encoder.encoder.bn1
    assert torch.equal(bn.weight, stored.weight)
    assert torch.equal(bn.running_mean, stored.running_mean) == (mode == "eval")
    assert int(bn.num_batches_tracked - stored.num_batches_tracked) == (3 if mode == "train" else 0)


def test_teacher_normalization(teacher_ckpt: Path) -> None:
    batch = make_batch()
    clean, conditions = batch[keys.IMAGE][0], batch[keys.CONDITION]
    reference = reference_teacher(teacher_ckpt)
    with torch.no_grad():
        own = reference((clean - 0.45) / 0.225, conditions)  # the teacher's Dataset stats
        # the student's Daytime normaliser, chosen by the real condition (day), not the input's
        student = reference((clean - DAY[0]) / DAY[1], conditions)
    for mode, expected in (("teacher", own), ("student", student)):
        module = make_dd(teacher_ckpt, teacher_normalization=mode)
        module.load_teacher()
        got = module.teacher_disparities(batch)
        for g, e in zip(got, expected, strict=True):
            torch.testing.assert_close(g, e)
    assert not torch.allclose(own[0], student[0])


def test_loss_is_student_on_input_vs_teacher_on_clean_frame(teacher_ckpt: Path) -> None:
    module = make_dd(teacher_ckpt)
    module.load_teacher()
    module.train()
    batch = make_batch()
    reference = load_teacher_depth_net(teacher_ckpt).eval()
    with torch.no_grad():
        targets = reference(batch[keys.IMAGE][0], batch[keys.CONDITION])
        student = module.depth_net(batch[keys.IMAGE_INPUT], batch[keys.INPUT_CONDITION])
        expected = DistillationLoss()(student, targets)
        losses = module.training_losses(batch)
    torch.testing.assert_close(losses["loss"], expected)
    torch.testing.assert_close(losses["distillation"], expected)

    noisy = dict(batch, **{keys.IMAGE_INPUT: torch.rand_like(batch[keys.IMAGE_INPUT])})
    for a, b in zip(module.teacher_disparities(noisy), targets, strict=True):
        torch.testing.assert_close(a, b)
    with torch.no_grad():
        assert not torch.allclose(module.training_losses(noisy)["loss"], expected)


def test_student_flip_is_undone(teacher_ckpt: Path) -> None:
    module = make_dd(teacher_ckpt, flip_probability=1.0)
    module.train()
    batch = make_batch()
    image, conditions = batch[keys.IMAGE_INPUT], batch[keys.INPUT_CONDITION]
    with torch.no_grad():
        got = module.predict_disparities(batch)
        mirrored = [d.flip(-1) for d in module.depth_net(image.flip(-1), conditions)]
        plain = module.depth_net(image, conditions)
    for g, m in zip(got, mirrored, strict=True):
        torch.testing.assert_close(g, m)
    assert not torch.allclose(got[0], plain[0])


def test_missing_teacher_fails_at_fit_start(tmp_path: Path) -> None:
    missing = tmp_path / "no_such_baseline.ckpt"
    module = make_dd(missing)  # building does not need the teacher
    with pytest.raises(FileNotFoundError, match=r"no_such_baseline\.ckpt.*teacher=PATH"):
        trainer(tmp_path).fit(module, train_dataloaders=loader(make_batch()))
    with pytest.raises(ValueError, match="needs a teacher.*teacher=PATH"):
        trainer(tmp_path).fit(make_dd(None), train_dataloaders=loader(make_batch()))


def test_test_stage_needs_no_teacher(tmp_path: Path) -> None:
    module = make_dd(tmp_path / "absent.ckpt")
    trainer(tmp_path).test(module, dataloaders=loader(make_batch()), verbose=False)
    assert module.test_results["day-clear/count"] == 2.0
    assert module.test_results["all/abs_rel"] > 0.0


def test_overfit_one_batch_lowers_the_distillation(teacher_ckpt: Path) -> None:
    module = make_dd(teacher_ckpt)
    module.load_teacher()
    module.train()
    optimizer = module.configure_optimizers()
    batch = make_batch(n=4)
    losses = []
    for _ in range(40):
        optimizer.zero_grad()
        loss = module.training_losses(batch)["loss"]
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    first, last = losses[0], sum(losses[-3:]) / 3  # the untrained student, the last steps
    assert last < 0.5 * first, (first, last)


def test_dd_config_composes_and_builds(teacher_ckpt: Path, tmp_path: Path) -> None:
    base = ["dataset=synthetic", "method=dd", "paths.root_dir=.", "paths.run_dir=.",
            f"paths.data_dir={tmp_path}"]
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[*base, f"teacher={teacher_ckpt}"])
        unset = compose("train", overrides=base)
    assert cfg.method.loss.space == "disparity"
    assert cfg.method.teacher_bn_mode == "eval"
    assert cfg.method.teacher_normalization == "teacher"
    assert cfg.method.monitor == "val/night/abs_rel_pp" and cfg.method.val_flip_post_process
    assert cfg.method.teacher_checkpoint == "last"
    module = build_module(model_config(STUDENT_NORM), cfg.method)
    assert isinstance(module, DayDistillation) and module.teacher_path == str(teacher_ckpt)
    assert isinstance(module.configure_optimizers()["optimizer"], torch.optim.Adam)
    assert unset.method.teacher is None  # the top-level teacher; the preflight refuses it
    with pytest.raises(ValueError, match="set teacher="):
        check_teacher(unset.method)


def test_a11_hybrid_mixes_distillation_and_self_supervision_per_sample(teacher_ckpt: Path) -> None:
    """A11: translated samples are distilled, easy ones self-supervised, weighted by count."""
    from md4all.methods.distillation import select

    easy_loss = dict(BASELINE["loss"])
    module = make_dd(teacher_ckpt, easy_loss=easy_loss)
    module.load_teacher()
    module.eval()
    n = 4
    g = torch.Generator().manual_seed(3)
    frames = {fid: torch.rand(n, 3, SIZE, SIZE, generator=g) for fid in (0, -1, 1)}
    K = torch.eye(4).repeat(n, 1, 1)
    K[:, 0, 0] = K[:, 1, 1] = SIZE / 2
    K[:, 0, 2] = K[:, 1, 2] = (SIZE - 1) / 2
    pose = torch.eye(4).repeat(n, 1, 1)
    batch = {
        keys.IMAGE: frames, keys.IMAGE_POSE: frames,
        keys.IMAGE_INPUT: torch.rand(n, 3, SIZE, SIZE, generator=g),
        keys.CONDITION: ["day-clear"] * n, keys.POSE_CONDITION: ["day-clear"] * n,
        keys.INPUT_CONDITION: ["night-translated", "day-clear", "night-translated",
                               "day-rain-translated"],
        keys.IS_TRANSLATED: torch.tensor([True, False, True, True]),
        keys.K: K, keys.INV_K: torch.linalg.inv(K), keys.POSE_GT: {-1: pose, 1: pose},
    }
    assert set(module.networks()) == {"depth_net", "pose_net"}
    with torch.no_grad():
        terms = module.training_losses(batch)
        disps = module.predict_disparities(batch)
        mask = batch[keys.IS_TRANSLATED]
        distill = module.loss([d[mask] for d in disps],
                              module.teacher_disparities(select(batch, mask)))
        easy = select(batch, ~mask)
        poses = {fid: module.pose_net(easy[keys.IMAGE_POSE][0], easy[keys.IMAGE_POSE][fid],
                                      easy[keys.CONDITION]) for fid in (-1, 1)}
        ss = module.easy_loss(images=easy[keys.IMAGE], disps=[d[~mask] for d in disps],
                              poses=poses, K=easy[keys.K], inv_K=easy[keys.INV_K],
                              pose_gt=easy[keys.POSE_GT])["loss"]
    assert torch.allclose(terms["loss"], 0.75 * distill + 0.25 * ss, rtol=1e-5)
    assert torch.allclose(terms["distillation"], distill)
    assert "easy/photometric" in terms


def _run_folder(tmp_path: Path, teacher_ckpt: Path) -> tuple[Path, Path, Path]:
    """A run folder as md4all.train writes it: last.ckpt records a different best checkpoint."""
    folder = tmp_path / "baseline" / "checkpoints"
    folder.mkdir(parents=True)
    last, best = folder / "last.ckpt", folder / "epoch=03-step=40.ckpt"
    state = torch.load(teacher_ckpt, weights_only=True)
    torch.save(state, best)
    changed = {k: v + 1.0 if v.is_floating_point() else v for k, v in state["state_dict"].items()}
    callbacks = {"ModelCheckpoint{'monitor': 'val/day-clear/abs_rel'}":
                 {"best_model_path": str(best), "best_model_score": torch.tensor(0.1)}}
    torch.save({**state, "state_dict": changed, "callbacks": callbacks}, last)
    return folder.parent, last, best


@pytest.mark.parametrize("which", ["last", "best"])
def test_the_teacher_is_the_runs_last_checkpoint_unless_best_is_asked(
        teacher_ckpt: Path, tmp_path: Path, which: str) -> None:
    run, last, best = _run_folder(tmp_path, teacher_ckpt)
    assert resolve_checkpoint(run, which) == {"last": last, "best": best}[which]
    assert resolve_checkpoint(run) == last  # the authors' teacher (spec §9)
    module = make_dd(run, teacher_checkpoint=which)
    teacher = module.load_teacher()
    expected = torch.load({"last": last, "best": best}[which], weights_only=True)["state_dict"]
    key = "depth_net.encoder.encoder.conv1.weight"
    assert torch.equal(teacher.state_dict()[key.removeprefix("depth_net.")], expected[key])
    with pytest.raises(Exception, match="teacher_checkpoint must be one of"):
        make_dd(run, teacher_checkpoint="newest")  # (wrapped by Hydra's instantiate)


def test_validation_logs_the_flip_post_processed_metrics_it_monitors(teacher_ckpt: Path) -> None:
    """``val/{group}/{metric}_pp`` (the DD monitor) equals the metrics of the Monodepth-fused
    disparity of the image and its mirror (spec §10), computed here by hand."""
    module = make_dd(teacher_ckpt).eval()
    batch = make_batch(n=3, seed=4)
    batch[keys.CONDITION] = ["night-clear", "night-rain", "day-clear"]
    logged: dict[str, float] = {}
    module.log_dict = lambda values, **_: logged.update(values)  # type: ignore[method-assign]
    with torch.no_grad():
        module.validation_step(batch, 0)
        module.on_validation_epoch_end()
        image = batch[keys.IMAGE][0]
        disp = module.depth_net(image, batch[keys.CONDITION])[0]
        mirrored = module.depth_net(torch.flip(image, dims=[-1]), batch[keys.CONDITION])[0]
    fused = flip_post_process(disp, torch.flip(mirrored, dims=[-1]))
    assert not torch.allclose(fused, disp)  # the mirror changes the answer: pp is not raw
    reference = DepthMetrics(min_depth=0.1, max_depth=80.0, median_scaling=False)
    reference.update(1.0 / fused, batch[keys.DEPTH_GT], batch[keys.CONDITION])
    for key, value in reference.compute().items():
        assert logged[f"val/{key}_pp"] == pytest.approx(float(value), rel=1e-6)
    assert logged["val/night/abs_rel_pp"] != pytest.approx(logged["val/night/abs_rel"])
    assert not any(k.endswith("_med_pp") for k in logged)
    off = make_dd(teacher_ckpt, val_flip_post_process=False)
    assert off.val_metrics_pp is None
