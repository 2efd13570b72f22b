"""Shared fixtures: a tiny synthetic world and a mini fog / snow world generated once per test
session, and the translation tests' image sets and tiny ForkGAN (tests/fixtures/translation.py)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
import torch

from fixtures.translation import domains, tiny_checkpoint  # noqa: F401 - fixtures
from helpers import MINI_DENSE


def pytest_configure(config: pytest.Config) -> None:
    torch.set_num_threads(max(1, int(os.environ.get("OMP_NUM_THREADS", "2"))))
    # Tests never read or fill the user's torch hub cache (ImageNet files of real-data configs):
    # a URL they name resolves in this empty folder (subprocesses inherit it).
    os.environ["TORCH_HOME"] = tempfile.mkdtemp(prefix="md4all-torch-home-")
    # run.channels_last=auto trains NCHW without timing candidates (tests/unit/test_speed.py
    # measures with the variable unset)
    os.environ["MD4ALL_SPEED_AUTO"] = "off"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    skip_gpu = pytest.mark.skip(reason="needs a CUDA device")
    for item in items:
        if "gpu" in item.keywords and not torch.cuda.is_available():
            item.add_marker(skip_gpu)


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny synthetic world (nuScenes format) shared by the whole session."""
    from md4all.data.synthetic import WorldConfig, generate_world

    root = tmp_path_factory.mktemp("data") / "synthetic" / "tiny-seed0"
    return generate_world(root, WorldConfig.preset("tiny", seed=0), workers=1)


@pytest.fixture(scope="session")
def mini_dense_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``WorldConfig.preset("tiny", **MINI_DENSE)`` (nuScenes format), shared by the session."""
    from md4all.data.synthetic import WorldConfig, generate_world

    root = tmp_path_factory.mktemp("data") / "synthetic" / "mini-dense-seed0"
    return generate_world(root, WorldConfig.preset("tiny", **MINI_DENSE), workers=1)
