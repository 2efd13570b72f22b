"""Run directories: one per run, never reused, holding the resolved config."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

PROTECTED = ("config.yaml", "checkpoints", "metrics.json", "metrics.csv")


def claim_run_dir(run_dir: Path, cfg: DictConfig) -> Path:
    """Make ``run_dir`` this run's folder and write ``config.yaml`` there.

    Raises:
        FileExistsError: if the folder already holds another run's results (nothing is
            overwritten; pass a new ``hydra.run.dir``).
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    taken = [name for name in PROTECTED if (run_dir / name).exists()]
    if taken:
        raise FileExistsError(
            f"run dir {run_dir} already holds a run ({', '.join(taken)}); md4all never "
            "overwrites results: choose another hydra.run.dir"
        )
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return run_dir
