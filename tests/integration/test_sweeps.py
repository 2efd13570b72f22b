"""Cluster sweeps: the A0-A15 sweep composes job by job, the launchers compose, multiruns run.

The jobs are expanded by Hydra's own BasicSweeper from ``hydra.sweeper.params`` (plus the
command line), never listed by hand, so a sweep of zero jobs or a row without a config file
fails here instead of exiting 0 on a cluster.
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.types import RunMode
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from helpers import run_module
from md4all.config import conf_dir
from md4all.methods.teacher import check_teacher

SWEEP = "+sweep=nuscenes_ablations"
ROW_KEY = "ablation"
DD_ROWS = {"A11", "A12", "A13", "A14", "A15"}
PAPER_ROWS = [f"A{i}" for i in range(16)]
TINY = ["dataset=synthetic", "dataset.world.preset=tiny", "data.num_workers=0",
        "data.batch_size=2", "trainer.max_steps=1", "trainer.val_check_interval=1",
        "+trainer.limit_val_batches=1", "trainer.enable_progress_bar=false",
        "+trainer.enable_model_summary=false", "callbacks.samples.images_per_condition=0"]


def ablation_rows() -> set[str]:
    """The paper rows A<i> that have a file in conf/ablation/ (listed with pathlib)."""
    return {p.stem for p in (conf_dir() / "ablation").glob("*.yaml") if re.fullmatch(r"A\d+", p.stem)}


def _compose(overrides: Sequence[str]) -> DictConfig:
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose("train", overrides=list(overrides), return_hydra_config=True)


@functools.cache
def sweep_jobs(*cli: str) -> list[list[str]]:
    """The jobs' overrides exactly as Hydra's BasicSweeper expands ``-m +sweep=... *cli``."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        master = GlobalHydra.instance().hydra.compose_config(
            "train", [SWEEP, *cli], run_mode=RunMode.MULTIRUN)
    params = [f"{k}={v}" for k, v in (master.hydra.sweeper.params or {}).items()]
    overrides = OverridesParser.create().parse_overrides([*params, SWEEP, *cli])
    batches = BasicSweeper.split_arguments(overrides, max_batch_size=None)
    return [job for batch in batches for job in batch]


def _row_of(job: Sequence[str]) -> str:
    return next(o.split("=", 1)[1] for o in job if o.startswith(f"{ROW_KEY}="))


@contextmanager
def hydra_config(cfg: DictConfig) -> Iterator[None]:
    """Make ``${hydra:...}`` resolvable for a composed config (as it is inside a job)."""
    HydraConfig.instance().set_config(cfg)
    try:
        yield
    finally:
        HydraConfig.instance().cfg = None


def _resolved(cfg: DictConfig) -> dict:
    """The job's config without ``hydra``, resolved as inside the job."""
    job = cfg.copy()
    with open_dict(job):
        del job["hydra"]
    with hydra_config(cfg):
        return OmegaConf.to_container(job, resolve=True)


# ------------------------------------------------------------------------------ composition
def test_the_sweep_has_one_job_per_paper_row_and_every_row_file_exists() -> None:
    jobs = sweep_jobs("teacher=/t")
    rows = [_row_of(job) for job in jobs]
    assert rows == PAPER_ROWS  # never zero jobs, none missing, none twice, in the paper's order
    assert set(rows) <= ablation_rows(), f"no conf/ablation file for {set(rows) - ablation_rows()}"


def test_a_command_line_row_list_replaces_the_sweeps() -> None:
    jobs = sweep_jobs(f"{ROW_KEY}=A11,A4", "seed=1,2")
    assert sorted((_row_of(j), next(o for o in j if o.startswith("seed="))) for j in jobs) == [
        ("A11", "seed=1"), ("A11", "seed=2"), ("A4", "seed=1"), ("A4", "seed=2")]


@pytest.mark.parametrize("row", PAPER_ROWS)
def test_every_sweep_job_composes_to_its_row(row: str) -> None:
    """A job of the sweep is the plain ``ablation=<row> dataset=nuscenes`` run (+ the teacher)."""
    job = next(j for j in sweep_jobs("teacher=/runs/A4") if _row_of(j) == row)
    fixed = ["paths.root_dir=/root", "paths.run_dir=/run"]
    cfg = _compose([*job, *fixed])
    assert cfg.hydra.runtime.choices.ablation == row
    assert cfg.hydra.runtime.choices.dataset == "nuscenes"
    plain = _compose([f"ablation={row}", "dataset=nuscenes", "teacher=/runs/A4", *fixed])
    ours, theirs = _resolved(cfg), _resolved(plain)
    assert ours.pop("sweep") == {"name": "nuscenes_ablations"}
    assert ours == theirs
    assert ("teacher" in ours["method"]) == (row in DD_ROWS)
    if row in DD_ROWS:
        assert ours["method"]["teacher"] == "/runs/A4"


def test_rows_without_dd_need_no_teacher() -> None:
    for job in sweep_jobs(f"{ROW_KEY}=A0,A4,A10"):
        cfg = _compose([*job, "paths.root_dir=/root", "paths.run_dir=/run"])
        assert cfg.teacher is None and "teacher" not in cfg.method
        _resolved(cfg)  # resolves without the teacher


def test_a_dd_row_without_teacher_fails_naming_the_key() -> None:
    cfg = _compose([f"{ROW_KEY}=A14", SWEEP, "paths.root_dir=/root", "paths.run_dir=/run"])
    with pytest.raises(ValueError, match="set teacher="):
        check_teacher(cfg.method)


def test_sweep_folders_are_per_job_and_per_sweep(tmp_path: Path) -> None:
    cfg = _compose([SWEEP, f"{ROW_KEY}=A12", "hydra.job.num=12", f"paths.output_dir={tmp_path}"])
    with hydra_config(cfg):
        sweep_dir = Path(cfg.hydra.sweep.dir)
        assert cfg.hydra.sweep.subdir == "12_A12"
    assert sweep_dir.parent == tmp_path / "sweeps" / "nuscenes_ablations"
    assert re.fullmatch(r"\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d_\d{6}", sweep_dir.name)
    assert cfg.hydra.mode.name == "MULTIRUN"
    assert OmegaConf.to_container(cfg.paths)["run_dir"] == "${hydra:runtime.output_dir}"


# --------------------------------------------------------------------------------- launchers
@pytest.fixture()
def no_submission(monkeypatch: pytest.MonkeyPatch) -> Iterator[list]:
    """Record what submitit would submit instead of calling sbatch."""
    import submitit
    from submitit.slurm.slurm import SlurmExecutor

    submitted: list = []

    def map_array(self: submitit.AutoExecutor, fn: object, *args: Sequence) -> list:
        submitted.append((self, fn, args))
        return []

    monkeypatch.setattr(submitit.AutoExecutor, "map_array", map_array)
    monkeypatch.setattr(SlurmExecutor, "affinity", classmethod(lambda cls: 1))  # "srun found"
    monkeypatch.setattr(subprocess, "check_output", _refuse)
    monkeypatch.setattr(subprocess, "run", _refuse)
    yield submitted


def _refuse(*args: object, **kwargs: object) -> None:
    raise AssertionError(f"the test tried to run a command: {args}")


def test_slurm_preset_composes_and_submitit_accepts_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_submission: list
) -> None:
    monkeypatch.setenv("MD4ALL_SLURM_PARTITION", "gpu-a100")
    monkeypatch.setenv("MD4ALL_SLURM_MEM_GB", "48")
    cfg = _compose([SWEEP, "hydra/launcher=slurm_gpu", "hydra.launcher.timeout_min=90",
                    "hydra.launcher.account=md4all", f"paths.output_dir={tmp_path}"])
    with hydra_config(cfg):
        launcher = instantiate(cfg.hydra.launcher)
        launcher.setup(hydra_context=None, task_function=lambda c: None, config=cfg)
        launcher.launch([[f"{ROW_KEY}=A0"], [f"{ROW_KEY}=A1"]], initial_job_idx=0)
        sweep_dir = Path(cfg.hydra.sweep.dir)
    (executor, _, args), = no_submission
    assert [a[0] for a in zip(*args, strict=True)] == [[f"{ROW_KEY}=A0"], [f"{ROW_KEY}=A1"]]
    params = executor._executor.parameters
    assert params["partition"] == "gpu-a100" and params["account"] == "md4all"
    assert params["time"] == 90 and params["mem"] == "48GB"
    assert params["gpus_per_node"] == 1 and params["ntasks_per_node"] == 1
    assert params["cpus_per_task"] == 10 and params["array_parallelism"] == 16
    sbatch = executor._executor._make_submission_file_text("python -u job.py", "uid")
    for line in ("#SBATCH --partition=gpu-a100", "#SBATCH --gpus-per-node=1",
                 "#SBATCH --ntasks-per-node=1", "#SBATCH --time=90"):
        assert line in sbatch
    assert Path(str(executor.folder)).is_relative_to(sweep_dir / ".submitit")


def test_plain_submitit_slurm_composes_with_a_partition(tmp_path: Path) -> None:
    cfg = _compose([SWEEP, "hydra/launcher=submitit_slurm", "hydra.launcher.partition=p",
                    f"paths.output_dir={tmp_path}"])
    with hydra_config(cfg):
        launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert launcher["partition"] == "p" and launcher["_target_"].endswith("SlurmLauncher")


def test_slurm_preset_defaults_without_environment(monkeypatch: pytest.MonkeyPatch,
                                                   tmp_path: Path) -> None:
    for name in [k for k in os.environ if k.startswith("MD4ALL_SLURM_")]:
        monkeypatch.delenv(name)
    cfg = _compose([SWEEP, "hydra/launcher=slurm_gpu", "hydra.launcher.gpus_per_node=4",
                    f"paths.output_dir={tmp_path}"])
    with hydra_config(cfg):
        launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert launcher["partition"] is None and launcher["timeout_min"] == 2880
    assert launcher["gpus_per_node"] == 4 and launcher["tasks_per_node"] == 4  # one task per GPU


def test_local_parallel_preset_composes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MD4ALL_SWEEP_JOBS", "3")
    cfg = _compose([SWEEP, "hydra/launcher=local_parallel"])
    launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert launcher["n_jobs"] == 3 and launcher["_target_"].endswith("JoblibLauncher")


# ------------------------------------------------------------------------------- real sweeps
def _multirun_in_process(argv: Sequence[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """``python -m md4all.train -m ...`` in this process (Hydra's basic launcher: in-process)."""
    from md4all.train import main

    monkeypatch.setattr(sys, "argv", ["md4all.train", "-m", *argv])
    try:
        main()
    finally:
        GlobalHydra.instance().clear()


def _job_dirs(output_dir: Path) -> list[Path]:
    return sorted(p for p in (output_dir / "sweeps" / "nuscenes_ablations").glob("*/*")
                  if p.is_dir() and not p.name.startswith("."))


@pytest.fixture(scope="module")
def stage_one(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real multirun of the sweep's A4 row on the tiny world (the basic launcher runs it in
    this process; two rows in parallel processes: the slow joblib test)."""
    output_dir = tmp_path_factory.mktemp("sweeps")
    with pytest.MonkeyPatch.context() as monkeypatch:
        _multirun_in_process([SWEEP, f"{ROW_KEY}=A4", *TINY,
                              f"paths.data_dir={tiny_world.parents[1]}",
                              f"paths.output_dir={output_dir}"], monkeypatch)
    return output_dir


def test_multirun_writes_the_jobs_run_folder(stage_one: Path) -> None:
    (job,) = _job_dirs(stage_one)
    assert job.name == "0_A4" and (job.parent / "multirun.yaml").is_file()
    assert (job / "config.yaml").is_file() and (job / "checkpoints" / "last.ckpt").is_file()
    assert not list((job / "checkpoints").glob(".*.tmp"))
    cfg = OmegaConf.load(job / "config.yaml")
    assert cfg.method.loss.velocity_weight > 0.0 and cfg.paths.run_dir == str(job)


def test_dd_rows_distil_the_first_stages_a4(stage_one: Path, tiny_world: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    a4 = next(p for p in _job_dirs(stage_one) if p.name.endswith("_A4"))
    before = {p: p.stat().st_mtime_ns for p in a4.rglob("*") if p.is_file()}
    _multirun_in_process([SWEEP, f"{ROW_KEY}=A14", f"teacher={a4}", *TINY,
                          f"paths.data_dir={tiny_world.parents[1]}",
                          f"paths.output_dir={stage_one}"], monkeypatch)
    dd = [p for p in _job_dirs(stage_one) if p.name == "0_A14"]
    assert len(dd) == 1 and (dd[0] / "checkpoints" / "last.ckpt").is_file()
    assert OmegaConf.load(dd[0] / "config.yaml").method.teacher == str(a4)
    assert len({p.parent for p in _job_dirs(stage_one)}) == 2  # a new sweep folder
    assert before == {p: p.stat().st_mtime_ns for p in a4.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_joblib_multirun_of_two_rows(tiny_world: Path, tmp_path: Path) -> None:
    """The real local parallel launcher: two rows in two worker processes."""
    out = run_module("md4all.train", "-m", SWEEP, f"{ROW_KEY}=A3,A4",
                     "hydra/launcher=local_parallel", "hydra.launcher.n_jobs=2", *TINY,
                     f"paths.data_dir={tiny_world.parents[1]}", f"paths.output_dir={tmp_path}",
                     cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    jobs = _job_dirs(tmp_path)
    assert [p.name for p in jobs] == ["0_A3", "1_A4"] and jobs[0].parent == jobs[1].parent
    for job in jobs:
        ckpt = torch.load(job / "checkpoints" / "last.ckpt", weights_only=True)
        assert ckpt["global_step"] == 1
    assert "Joblib" in out.stdout + out.stderr
