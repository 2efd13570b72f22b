"""The translation recipe: md4all's own GANs make the translations of a dataset, end to end::

    python -m md4all.translation.recipe --out outputs/translate-synthetic/run1   # make translate-synthetic
    python -m md4all.translation.recipe --out DIR --job forkgan:night --threads 2
    python -m md4all.translation.recipe --out DIR --set dataset.world.preset=tiny --preset tiny \\
        --size 32 64 --train-set trainer.max_steps=10                              # a smoke run

Four steps, each skipped or resumed when its result is already there, so the same command
continues an interrupted recipe:

1. **Domain lists** of the dataset's training split (:mod:`md4all.translation.domains`) in
   ``<out>/domains/``: ``day-clear.txt``, ``night.txt`` (night-clear + night-rain),
   ``rain.txt``.
2. **Translators**, one process per job (``<translator>:<condition>``; default ForkGAN night,
   ForkGAN rain, CycleGAN night), run in parallel with ``--threads`` each, the config
   ``translator=<translator>_<preset>`` (``conf/translator/forkgan_synthetic.yaml``) at
   ``--size``. Job ``forkgan:night`` trains in ``<out>/forkgan-night/``; a job that stopped
   before its end resumes from its newest ``last.ckpt`` into ``<out>/forkgan-night-attempt2/``
   (and so on; no run folder is ever reused). ``<out>/translators.json`` records each
   finished job's checkpoint.
3. **Translations** of every easy training frame (:mod:`md4all.translate`) into
   ``translated/<condition>-<translator>/`` (``night-forkgan``, ``rain-forkgan``,
   ``night-cyclegan``), next to the renderer's ``night/`` and ``rain/``, never over them;
   existing outputs of the same generator are kept, another generator's folder is refused.
4. **Quality** against paired ground truth (:mod:`md4all.translation.quality`, synthetic worlds
   only) in ``<out>/quality.md`` (+ ``quality.json`` and the picture ``quality.png``; kept when
   present).

Each step's log is ``<out>/logs/<step>.log``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from md4all.cli import UserError, entry_point
from md4all.config import conf_dir
from md4all.data.synthetic.paired import TARGET_CONDITIONS
from md4all.data.synthetic.writer import DATAROOT, WORLD_INFO
from md4all.io import write_json_atomic

log = logging.getLogger(__name__)

DEFAULT_JOBS = ("forkgan:night", "forkgan:rain", "cyclegan:night")
TRANSLATORS = ("forkgan", "cyclegan")
DOMAINS = {"night": "night", "rain": "rain"}  # job condition -> domain list of its B images
SOURCE_DOMAIN = "day-clear"
FINISHED = "translators.json"
PROGRESS_EVERY_S = 60.0  # how often the running jobs' latest log lines are shown


@dataclass(frozen=True)
class Job:
    """One translator to train: ``forkgan:night`` -> ForkGAN day-clear -> night."""

    translator: str
    condition: str

    @classmethod
    def parse(cls, text: str) -> Job:
        """``<translator>:<condition>``, e.g. ``forkgan:night``.

        Raises:
            ValueError: an unknown translator or condition, naming ``--job``.
        """
        translator, _, condition = text.partition(":")
        if translator not in TRANSLATORS or condition not in DOMAINS:
            raise ValueError(f"--job {text!r}: expected <translator>:<condition> with translator "
                             f"one of {list(TRANSLATORS)} and condition one of {list(DOMAINS)}")
        return cls(translator, condition)

    @property
    def name(self) -> str:
        """The run folder's name: ``forkgan-night``."""
        return f"{self.translator}-{self.condition}"

    @property
    def translation(self) -> str:
        """The folder under ``translated/``: ``night-forkgan`` (the target condition first, which
        sets the normalisation and the quality table's truth)."""
        return f"{self.condition}-{self.translator}"


def attempts(out: Path, job: Job) -> list[Path]:
    """The job's run folders in order: ``<job>``, ``<job>-attempt2``, ... (those that exist)."""
    found = []
    for k in range(1, 1000):
        folder = out / (job.name if k == 1 else f"{job.name}-attempt{k}")
        if not folder.exists():
            break
        found.append(folder)
    return found


def resume_point(out: Path, job: Job) -> tuple[Path, Path | None]:
    """The next attempt's run folder and the checkpoint it resumes (``None``: from scratch):
    the newest ``checkpoints/last.ckpt`` among the previous attempts."""
    k = len(attempts(out, job)) + 1
    return out / (job.name if k == 1 else f"{job.name}-attempt{k}"), newest_checkpoint(out, job)


def newest_checkpoint(out: Path, job: Job) -> Path | None:
    """The newest ``checkpoints/last.ckpt`` among the job's attempts (``None``: none yet)."""
    for run in reversed(attempts(out, job)):
        last = run / "checkpoints" / "last.ckpt"
        if last.is_file():
            return last
    return None


def read_finished(out: Path) -> dict[str, str]:
    """Job name -> the final checkpoint of every finished job (``<out>/translators.json``)."""
    path = out / FINISHED
    if not path.is_file():
        return {}
    try:
        return dict(json.loads(path.read_text(encoding="utf-8")))
    except ValueError as error:
        raise ValueError(f"{path}: unreadable ({error}); move it away to retrain") from error


def _command(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def _run(commands: dict[str, list[str]], logs: Path, threads: int) -> dict[str, int]:
    """Run the commands in parallel (``OMP_NUM_THREADS=threads`` each), output to
    ``logs/<key>.log``; returns key -> exit status."""
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    running = {}
    for key, command in commands.items():
        log.info("%s: %s (log: %s)", key, " ".join(command), logs / f"{key}.log")
        handle = open(logs / f"{key}.log", "a", encoding="utf-8")  # noqa: SIM115 (closed below)
        running[key] = (subprocess.Popen(command, stdout=handle, stderr=subprocess.STDOUT,
                                         env=env), handle)
    codes = {}
    shown = time.monotonic()
    try:
        while running:
            if time.monotonic() - shown > PROGRESS_EVERY_S:
                shown = time.monotonic()
                for key in running:
                    log.info("%s: %s", key, _last_line(logs / f"{key}.log"))
            for key in list(running):
                process, handle = running[key]
                if process.poll() is not None:
                    handle.close()
                    codes[key] = process.returncode
                    log.info("%s: finished with status %d", key, process.returncode)
                    del running[key]
            time.sleep(1.0)
    finally:
        for process, handle in running.values():  # interrupted: stop the children too
            process.terminate()
            handle.close()
    return codes


def _last_line(path: Path) -> str:
    """The last non-empty line of a log (a progress bar's latest state)."""
    with path.open("rb") as f:
        f.seek(max(0, path.stat().st_size - 2000))
        text = f.read().decode("utf-8", "replace")
    lines = [line.strip() for line in text.replace("\r", "\n").splitlines() if line.strip()]
    return lines[-1][:160] if lines else "(no output yet)"


def _failed(codes: dict[str, int], logs: Path, step: str) -> None:
    bad = {key: code for key, code in codes.items() if code != 0}
    if bad:
        raise UserError(f"{step} failed: " + ", ".join(
            f"{key} (status {code}, see {logs / (key + '.log')})" for key, code in bad.items()))


def run_recipe(out: Path, jobs: Sequence[Job], *, preset: str = "synthetic",
               size: tuple[int, int] = (64, 128), threads: int = 1, batch_size: int = 4,
               overrides: Sequence[str] = (), train_overrides: Sequence[str] = (),
               quality_frames: int = 64, overwrite_translations: bool = False) -> dict[str, str]:
    """The four steps of the module docstring; returns job name -> final checkpoint.

    Args:
        out: the recipe folder (created; its results are kept across calls).
        jobs: the translators to train.
        preset: ``translator=<translator>_<preset>``.
        size: ``[H, W]`` training size (the dataset's network size).
        threads: CPU threads per process.
        batch_size: images per translator batch.
        overrides: Hydra overrides of the dataset steps (domain lists and translation), e.g.
            ``dataset=nuscenes`` (the configs' default: ``dataset=synthetic``).
        train_overrides: Hydra overrides of the translator training (e.g.
            ``trainer.max_steps=10``).
        quality_frames: key frames of the quality table (0: skip the table).
        overwrite_translations: re-translate into folders another generator made (e.g. after
            retraining); otherwise they are refused.

    Raises:
        UserError: a step's process failed (naming its log).
    """
    out = Path(out).resolve()
    logs = out / "logs"
    domains = out / "domains"
    needed = [SOURCE_DOMAIN, *sorted({DOMAINS[job.condition] for job in jobs})]
    if not all((domains / f"{name}.txt").is_file() for name in needed):
        codes = _run({"domains": _command(
            "md4all.translation.domains", *overrides, f"domains.out={domains}",
            "domains.overwrite=true", f"hydra.run.dir={logs / 'domains'}")}, logs, threads)
        _failed(codes, logs, "the domain lists")

    finished = read_finished(out)
    commands, folders = {}, {}
    for job in jobs:
        if job.name in finished:
            log.info("%s: trained (%s)", job.name, finished[job.name])
            continue
        folder, resume = resume_point(out, job)
        folders[job.name] = folder
        args = [f"translator={job.translator}_{preset}",
                f"translate.domain_a={domains / (SOURCE_DOMAIN + '.txt')}",
                f"translate.domain_b={domains / (DOMAINS[job.condition] + '.txt')}",
                f"translate.target={job.condition}", f"translate.load_size=[{size[0]},{size[1]}]",
                f"translate.batch_size={batch_size}", "translate.num_workers=1",
                "trainer.log_every_n_steps=20", *train_overrides, f"hydra.run.dir={folder}"]
        if resume is not None:
            log.info("%s: resuming from %s", job.name, resume)
            args.append(f"ckpt_path={resume}")
        commands[f"train-{folder.name}"] = _command("md4all.translation.train", *args)
    if commands:
        codes = _run(commands, logs, threads)
        for job in jobs:
            folder = folders.get(job.name)
            last = newest_checkpoint(out, job)
            if folder is not None and codes.get(f"train-{folder.name}") == 0 and last is not None:
                finished[job.name] = str(last)
        write_json_atomic(out / FINISHED, finished, indent=1)
        _failed(codes, logs, "translator training")

    for job in jobs:
        codes = _run({f"translate-{job.translation}": _command(
            "md4all.translate", *overrides, f"translate.checkpoint={finished[job.name]}",
            f"translate.name={job.translation}", "translate.progress=false",
            f"translate.overwrite={str(overwrite_translations).lower()}",
            f"hydra.run.dir={logs / ('translate-' + job.translation)}-{time.strftime('%Y%m%d-%H%M%S')}")},
            logs, max(threads, 1))
        _failed(codes, logs, f"translating with {job.name}")

    quality = out / "quality.md"
    world = dataset_root(overrides) if quality_frames and not quality.exists() else None
    if world is not None and (world / WORLD_INFO).is_file():
        names = [f"{job.translation}={TARGET_CONDITIONS[job.condition]}" for job in jobs]
        renderer = [f"{c}={TARGET_CONDITIONS[c]}" for c in sorted({job.condition for job in jobs})
                    if (world / DATAROOT / "translated" / c).is_dir()]
        args = [arg for name in [*renderer, *names] for arg in ("--translation", name)]
        codes = _run({"quality": _command(
            "md4all.translation.quality", "--world", str(world), *args, "--limit",
            str(quality_frames), "--out", str(quality), "--grid",
            str(quality.with_suffix(".png")), "--no-progress")}, logs, threads)
        _failed(codes, logs, "the quality table")
    return finished


def dataset_root(overrides: Sequence[str]) -> Path:
    """``dataset.root`` of the dataset the ``overrides`` compose (a synthetic world's root holds
    ``world.json``)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("domains", overrides=[f"paths.root_dir={Path.cwd()}", "paths.run_dir=.",
                                            "domains.out=.", *overrides])
    return Path(str(cfg.dataset.root)).resolve()


@entry_point("md4all.translation.recipe")
def main(argv: Sequence[str] | None = None) -> int:
    """Command line: the translation recipe (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m md4all.translation.recipe",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="the recipe folder")
    parser.add_argument("--job", action="append", default=None, metavar="TRANSLATOR:CONDITION",
                        help=f"a translator to train (repeatable; default: {', '.join(DEFAULT_JOBS)})")
    parser.add_argument("--preset", default="synthetic",
                        help="translator=<translator>_<preset> (default: synthetic)")
    parser.add_argument("--size", type=int, nargs=2, default=(64, 128), metavar=("H", "W"),
                        help="training size (default: 64 128, the synthetic network size)")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads per process")
    parser.add_argument("--batch-size", type=int, default=4, help="images per batch (default 4)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="Hydra override of the dataset steps, e.g. dataset.world.preset=tiny")
    parser.add_argument("--train-set", action="append", default=[], metavar="KEY=VALUE",
                        help="Hydra override of the translator training")
    parser.add_argument("--quality-frames", type=int, default=64,
                        help="key frames of the paired quality table (0: no table)")
    parser.add_argument("--overwrite-translations", action="store_true",
                        help="re-translate folders another generator made (after retraining)")
    args = parser.parse_args(argv)
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="[%(asctime)s] %(message)s")
    jobs = [Job.parse(text) for text in (args.job or DEFAULT_JOBS)]
    run_recipe(args.out, jobs, preset=args.preset, size=tuple(args.size), threads=args.threads,
               batch_size=args.batch_size, overrides=args.set, train_overrides=args.train_set,
               quality_frames=args.quality_frames,
               overwrite_translations=args.overwrite_translations)
    return 0


if __name__ == "__main__":
    sys.exit(main())
