"""The baseline LightningModule learns: a few dozen steps on one fixed batch lower its loss."""

from __future__ import annotations

from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from md4all.config import conf_dir
from md4all.data.datamodule import DepthDataModule
from md4all.methods.build import build_module


def _module_and_batch(tiny_world: Path, method: str = "baseline"):
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[
            "dataset=synthetic", f"method={method}", "dataset.world.preset=tiny",
            f"paths.data_dir={tiny_world.parents[1]}", "paths.root_dir=.", "paths.run_dir=.",
            f"paths.cache_dir={tiny_world.parent / 'cache'}", "method.flip_probability=0.0",
            "data.num_workers=0", "data.batch_size=4",
            "data.color_jitter=null",
        ])
    torch.manual_seed(0)
    from hydra.utils import instantiate

    datamodule: DepthDataModule = instantiate(cfg.data)
    batch = next(iter(datamodule.train_dataloader()))
    return build_module(cfg.model, cfg.method), batch


def test_overfit_one_batch_lowers_the_loss(tiny_world: Path) -> None:
    module, batch = _module_and_batch(tiny_world)
    module.train()
    optimizer = torch.optim.Adam(module.parameters(), lr=2e-4)
    losses = []
    for _ in range(40):
        optimizer.zero_grad()
        terms = module.training_losses(batch)
        terms["loss"].backward()
        optimizer.step()
        losses.append(terms["loss"].item())
    assert all(torch.isfinite(torch.tensor(losses)))
    first, last = sum(losses[:3]) / 3, sum(losses[-3:]) / 3
    assert last < 0.8 * first, (first, last)


def test_checkpoint_hparams_rebuild_the_module(tiny_world: Path, tmp_path: Path) -> None:
    from md4all.methods.build import load_module

    module, batch = _module_and_batch(tiny_world, method="md2")
    path = tmp_path / "m.ckpt"
    torch.save({"state_dict": module.state_dict(),
                "hyper_parameters": dict(module.hparams)}, path)
    rebuilt = load_module(path)
    module.eval(), rebuilt.eval()
    image = batch["image"][0]
    with torch.no_grad():
        a = module.depth_net(image, ["day-clear"] * len(image))[0]
        b = rebuilt.depth_net(image, ["day-clear"] * len(image))[0]
    assert torch.equal(a, b)
    assert rebuilt.loss.velocity_weight == 0.0


def test_ad_loss_sees_translations_only_through_the_depth_input(tiny_world: Path) -> None:
    """md4all-AD: pose inputs and loss targets are the easy frames, whatever the depth input."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[
            "dataset=synthetic", "dataset.world.preset=tiny", "mixing=night", "mixing.x=1.0",
            f"paths.data_dir={tiny_world.parents[1]}", "paths.root_dir=.", "paths.run_dir=.",
            f"paths.cache_dir={tiny_world.parent / 'cache'}", "method.flip_probability=0.0",
            "data.num_workers=0", "data.batch_size=4",
        ])
    from hydra.utils import instantiate

    torch.manual_seed(0)
    batch = next(iter(instantiate(cfg.data).train_dataloader()))
    assert batch["is_translated"].all()
    assert list(batch["input_condition"]) == ["night-translated"] * 4
    module = build_module(cfg.model, cfg.method).eval()
    with torch.no_grad():
        fixed = module.depth_net(batch["image_input"], list(batch["input_condition"]))
    seen: list[torch.Tensor] = []

    def stub(image: torch.Tensor, conditions: list[str]) -> list[torch.Tensor]:
        seen.append(image)
        return fixed

    module.depth_net.forward = stub  # type: ignore[method-assign]
    noisy = dict(batch, image_input=torch.rand_like(batch["image_input"]))
    with torch.no_grad():
        a = module.training_losses(batch)
        b = module.training_losses(noisy)
    assert torch.equal(seen[1], noisy["image_input"])
    for key in ("loss", "photometric", "smoothness", "velocity"):
        assert torch.equal(a[key], b[key]), key


def test_the_temporal_consistency_term_adds_its_weighted_value(tiny_world: Path) -> None:
    module, batch = _module_and_batch(tiny_world)
    module.train()
    torch.manual_seed(1)
    plain = module.training_losses(batch)
    module.temporal_consistency_weight = 0.5
    torch.manual_seed(1)
    with_term = module.training_losses(batch)
    assert "temporal_consistency" not in plain
    consistency = with_term["temporal_consistency"]
    assert 0 < float(consistency) < 1
    torch.testing.assert_close(with_term["loss"], plain["loss"] + 0.5 * consistency)
