"""md4all.methods.build: checkpoints written before the issue-15 redesign still load."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import torch

from golden.configs import GOLDEN
from md4all.data import keys
from md4all.methods.build import build_module, drop_retired_keys, load_module

#: Golden rows (recorded from the configs before issue 15): one per method class.
OLD_ROWS = ("dataset=synthetic", "ablation=A11 dataset=synthetic",
            "ablation=sup_all dataset=synthetic")


@pytest.mark.parametrize("row", OLD_ROWS)
def test_a_build_config_with_the_old_keys_still_loads(row: str, tmp_path: Path) -> None:
    """A checkpoint whose build_config holds a golden row's networks and method, with every key
    the methods took then (e.g. ``sample_images_per_condition``), rebuilds the same module."""
    values = json.loads(GOLDEN.read_text())[row]
    model = {net: values[net] for net in ("depth_net", "pose_net") if net in values}
    method = values["module"]
    assert "sample_images_per_condition" in method
    with pytest.raises(Exception, match="unexpected keyword argument"):
        build_module(model, method)  # the old keys really are gone from the constructors
    torch.manual_seed(0)
    reference = build_module(model, drop_retired_keys(copy.deepcopy(method))).eval()
    path = tmp_path / "old.ckpt"
    torch.save({"state_dict": reference.state_dict(),
                "hyper_parameters": {"build_config": json.dumps({"model": model,
                                                                 "method": method})}}, path)
    loaded = load_module(path).eval()
    assert type(loaded) is type(reference)
    assert loaded.monitor == method["monitor"]
    batch = {keys.IMAGE: {0: torch.rand(1, 3, 64, 128, generator=torch.Generator().manual_seed(0))},
             keys.CONDITION: ["night-rain"]}
    with torch.no_grad():
        torch.testing.assert_close(loaded.predict_depth(batch), reference.predict_depth(batch),
                                   rtol=0, atol=0)


def test_retired_keys_are_dropped_only_where_they_are_retired() -> None:
    config = {
        "_target_": "md4all.methods.self_supervised.SelfSupervised",
        "sample_images_per_condition": 2, "pose_temporal_ordering": True,
        "scheduler": {"_target_": "torch.optim.lr_scheduler.StepLR", "step_size": 5},
        "easy_loss": None,
    }
    assert drop_retired_keys(config) == {
        "_target_": "md4all.methods.self_supervised.SelfSupervised",
        "pose_temporal_ordering": True,  # the self-supervised methods still take it
        "scheduler": {"_target_": "torch.optim.lr_scheduler.StepLR", "step_size": 5},
        "easy_loss": None,
    }
    supervised = {"_target_": "md4all.methods.supervised.Supervised",
                  "pose_temporal_ordering": False,
                  "scheduler": {"_target_": "md4all.methods.supervised.one_cycle",
                                "pct_start": 0.3, "step_size": 1000}}
    assert drop_retired_keys(supervised) == {
        "_target_": "md4all.methods.supervised.Supervised",
        "scheduler": {"_target_": "md4all.methods.supervised.one_cycle", "pct_start": 0.3}}
