"""The preflight report's pieces (:mod:`md4all.check`): what the check learns about each split
(:class:`SplitState`, :class:`Finding`, :class:`Issues`), the paper's counts it compares with,
and the Markdown sections made from them (dataset layout, key frames, epoch, filters, files read,
checkpoints, disk)."""

from __future__ import annotations

import functools
import math
import shutil
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from omegaconf import DictConfig, OmegaConf

from md4all.data.conditions import (
    DAY_CLEAR,
    DAY_LIGHT_FOG,
    DAY_SNOW,
    DENSE_CONDITIONS,
    FRAME_CONDITIONS,
    NIGHT_CLEAR,
    groups_of,
)

SHOWN = 5  # paths listed per kind of problem
SPLITS = ("train", "val", "test")
KEY_IMAGE, CONTEXT, DEPTH = "key image", "context frame", "depth GT"
TRANSLATION = "translation"  # kinds "translation <condition>", "translation <condition> (context)"

# The 13 tables of a nuScenes release (md4all's reader reads 7 of them: nuscenes_index.TABLES).
DEVKIT_TABLES = (
    "attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map", "sample",
    "sample_annotation", "sample_data", "scene", "sensor", "visibility",
)  # fmt: skip


class PaperSplit(NamedTuple):
    """Frame counts the paper states for a split, per condition group (``all``: every frame,
    comparable only when the split reads exactly ``conditions``)."""

    conditions: tuple[str, ...]
    counts: dict[str, int]


# Paper §4 / spec §2.2, §3.3; splits not listed (nuScenes test, RobotCar val) are not stated.
# The paper's nuScenes val groups sum to 6139, not the 6019 it prints for all of them.
PAPER: dict[str, dict[str, PaperSplit]] = {
    "nuscenes": {
        "train": PaperSplit((DAY_CLEAR,), {DAY_CLEAR: 15129, "all": 15129}),
        "val": PaperSplit(FRAME_CONDITIONS,
                          {DAY_CLEAR: 4449, "day-rain": 1088, "night": 602, "all": 6019}),
    },
    "robotcar": {
        "train": PaperSplit((DAY_CLEAR,), {DAY_CLEAR: 16563, "all": 16563}),
        "test": PaperSplit((DAY_CLEAR, NIGHT_CLEAR), {"night": 709, "all": 1411}),
    },
    # md4all appendix (DENSE): after the CAN filters; no total is stated for val
    "dense": {
        "train": PaperSplit((DAY_CLEAR,), {DAY_CLEAR: 7947, "all": 7947}),
        "val": PaperSplit((DAY_CLEAR, DAY_LIGHT_FOG, DAY_SNOW),
                          {DAY_CLEAR: 289, DAY_LIGHT_FOG: 543, DAY_SNOW: 1281}),
    },
}
# Spec §9: a nuScenes epoch is 2 x 15129 = 30258 items, 1892 steps of 16 (the authors keep the
# last partial batch).
PAPER_EPOCH: dict[str, tuple[int, int]] = {"nuscenes": (30258, 1892)}


@dataclass
class SplitState:
    """What the check learnt about one split."""

    name: str
    read_by_run: bool
    items: int = 0
    conditions: tuple[str, ...] = ()
    per_condition: Counter[str] = field(default_factory=Counter)
    stats: dict[str, Any] = field(default_factory=dict)
    error: str | None = None


@dataclass
class Finding:
    """The outcome of one kind of file in one split."""

    checked: int = 0
    missing: list[Path] = field(default_factory=list)
    bad: list[tuple[Path, str]] = field(default_factory=list)


@dataclass
class Issues:
    """Problems (the run cannot start) and warnings (it can), one line each. A line about files
    counts each distinct file once (a file can be one item's key frame and another's context)."""

    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    files: set[Path] = field(default_factory=set)
    others: int = 0

    def add(self, message: str, problem: bool, files: Iterable[Path] | None = None) -> None:
        if not problem:
            self.warnings.append(message)
            return
        self.problems.append(message)
        if files is None:
            self.others += 1
        else:
            self.files.update(files)

    @property
    def count(self) -> int:
        """The number of problems: distinct files plus other problems."""
        return len(self.files) + self.others



def reader_args(factory: Callable) -> tuple[Callable, dict[str, Any]]:
    """The reader class and keyword arguments a split factory (nested partials) binds."""
    kwargs: dict[str, Any] = {}
    while isinstance(factory, functools.partial):
        kwargs = {**factory.keywords, **kwargs}
        factory = factory.func
    return factory, kwargs


def _n(value: int | None) -> str:
    return "—" if value is None else f"{value:,}"


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """A Markdown table (each cell on one line, ``|`` escaped)."""
    def line(cells: Iterable[Any]) -> str:
        text = (" ".join(str(cell).split()).replace("|", "\\|") for cell in cells)
        return "| " + " | ".join(text) + " |"

    return [line(header), "|" + "---|" * len(header), *(line(row) for row in rows)]


def _found(path: Path) -> str:
    return "found" if path.exists() else "**missing**"


def _count(folder: Path, pattern: str) -> str:
    return _n(sum(1 for _ in folder.glob(pattern))) if folder.is_dir() else "**missing**"


def nuscenes_layout(factories: dict[str, Callable], translations: Sequence[str]) -> list[str]:
    """Dataroot, the 13 tables, split files and folders of each nuScenes version read."""
    from md4all.data import nuscenes_index

    versions: dict[str, tuple[Any, list[str]]] = {}
    for split, factory in factories.items():
        kwargs = reader_args(factory)[1]
        version = nuscenes_index.normalize_version(kwargs.get("version", "trainval"))
        versions.setdefault(version, (kwargs["root"], []))[1].append(split)
    rows, lines = [], []
    for version, (root, splits) in versions.items():
        folders = [f"samples/{nuscenes_index.CAMERA}", f"sweeps/{nuscenes_index.CAMERA}",
                   f"samples/{nuscenes_index.LIDAR}"]
        folders += [f"translated/{c}" for c in translations if "train" in splits]
        name = f"v1.0-{version} ({', '.join(splits)})"
        try:
            dataroot = nuscenes_index.resolve_dataroot(root, version)
        except nuscenes_index.DatasetLayoutError as err:
            lines.append(f"- {name}: **not found**: {str(err).splitlines()[0]}")
            continue
        table_dir = dataroot / f"v1.0-{version}"
        missing = [t for t in DEVKIT_TABLES if not (table_dir / f"{t}.json").is_file()]
        tables = f"{len(DEVKIT_TABLES) - len(missing)}/{len(DEVKIT_TABLES)}"
        if missing:
            read = [t for t in missing if t in nuscenes_index.TABLES]
            tables += (f" (missing {', '.join(missing)}; md4all reads "
                       f"{', '.join(read) if read else 'none of them'})")
        custom = (table_dir / nuscenes_index.SPLITS_FILE).is_file()
        splits_file = "`splits.json`" if custom else "official"
        rows.append((name, f"`{dataroot}`", tables, splits_file,
                     _found(table_dir / nuscenes_index.DYNAMIC_FILE),
                     ", ".join(f"{f} {_found(dataroot / f)}" for f in folders)))
    header = ("version (splits)", "dataroot", "tables", "splits",
              nuscenes_index.DYNAMIC_FILE, "folders")
    return (_table(header, rows) if rows else []) + lines


def robotcar_layout(factories: dict[str, Callable], translations: Sequence[str]) -> list[str]:
    """Scenes, split files and the folders ``robotcar prepare`` writes."""
    from md4all.data.robotcar import formats, prepare
    from md4all.data.robotcar.dataset import SCENE_CONDITIONS

    kwargs = reader_args(next(iter(factories.values())))[1]
    root = Path(kwargs["root"]).expanduser().absolute()
    sdk = bool(kwargs.get("sdk_interpolation", False))
    full = bool(kwargs.get("filter_full_image", False))
    rows = []
    for scene, condition in SCENE_CONDITIONS.items():
        translated = [f"{c}: {_count(root / 'translated' / c / scene / prepare.RGB_DIR, '*.png')}"
                      for c in translations if "train" in prepare.SCENE_MODES[scene]]
        rows.append((f"{scene} ({condition})", _found(root / scene),
                     ", ".join(f"{mode} {_found(formats.split_path(root, scene, mode))}"
                               for mode in prepare.SCENE_MODES[scene]),
                     _count(root / scene / prepare.RGB_DIR, "*.png"),
                     _count(prepare.depth_dir(root, scene, sdk), "*.pcd.bin"),
                     _found(prepare.poses_path(root, scene, sdk)), ", ".join(translated) or "—"))
    header = ("scene", "folder", "split files", f"{prepare.RGB_DIR} images", "depth GT files",
              "pose GT", "translated images")
    model = root / "models" / f"{formats.CAMERA_MODEL}.txt"
    train_filter = prepare.filter_path(root, full, sdk)
    return [*_table(header, rows), "",
            f"- train filter `{train_filter}`: {_found(train_filter)}",
            f"- camera model `{model}`: {_found(model)}"]


def counts_section(dataset: str, states: dict[str, SplitState], sampled: bool) -> list[str]:
    """Key frames per split and condition, beside the paper's counts."""
    rows = []
    for state in states.values():
        if state.error is not None:
            continue
        paper = PAPER.get(dataset, {}).get(state.name)
        stated = paper.counts if paper else {}
        for group in (*state.conditions, *(g for g in ("night",) if g in stated)):
            n = (state.per_condition[group] if group in (*FRAME_CONDITIONS, *DENSE_CONDITIONS) else
                 sum(c for cond, c in state.per_condition.items() if group in groups_of(cond)))
            rows.append((state.name, group, _n(n), _n(stated.get(group))))
        comparable = paper is not None and set(paper.conditions) == set(state.conditions)
        rows.append((state.name, "**all**", _n(state.items),
                     _n(stated.get("all") if comparable else None)))
    lines = _table(("split", "condition", "key frames", "paper"), rows)
    if sampled:
        lines += ["", "The key-frame counts are the full index; the files below cover the sample."]
    return lines


def epoch_line(dataset: str, train: SplitState, datamodule: Any, cfg: DictConfig) -> str:
    """Items and optimiser steps of one training epoch (one device), beside the spec's."""
    from md4all.data.sampling import EpochSampler

    repeat, batch = int(datamodule.repeat), int(datamodule.batch_size)
    items = train.items * repeat
    sampler = EpochSampler(items, seed=0, drop_last=True, batch_size=batch)
    steps = math.ceil(len(sampler) / batch)
    line = (f"One epoch = {_n(train.items)} train key frames x {repeat} "
            f"(`data.repeat`, the authors' TRAINING.REPEAT) = {_n(items)} items; "
            f"batch {batch} -> {_n(steps)} steps on one device (the last partial batch is "
            f"dropped)")
    if dataset in PAPER_EPOCH:
        paper_items, paper_steps = PAPER_EPOCH[dataset]
        line += f"; paper: {_n(paper_items)} items, {_n(paper_steps)} steps"
    epochs = OmegaConf.select(cfg, "trainer.max_epochs")
    if isinstance(epochs, int) and epochs > 0:
        line += f". `trainer.max_epochs={epochs}`: {_n(steps * epochs)} steps"
    max_steps = OmegaConf.select(cfg, "trainer.max_steps")
    if isinstance(max_steps, int) and max_steps > 0:
        line += f" (`trainer.max_steps={max_steps}` stops earlier if smaller)"
    return line + "."


def filter_rows(states: dict[str, SplitState]) -> list[str]:
    """What the static / train filters drop, per split."""
    rows = []
    for state in states.values():
        stats = state.stats
        if "dropped_static" in stats:  # nuScenes reader
            rows.append((state.name, stats["static_filter"], _n(stats["dropped_static"]),
                         _n(stats["dropped_context"])))
        elif "filtered" in stats:  # RobotCar reader
            name = stats["filter"] if stats["filter"] == "off" else f"`{stats['filter']}`"
            rows.append((state.name, name, _n(stats["filtered"]), "—"))
        elif "dropped" in stats:  # DENSE reader: labels and CAN filters, by reason
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(stats["dropped"].items()))
            rows.append((state.name, f"labels + CAN ({reasons or 'none'})",
                         _n(sum(stats["dropped"].values())), "—"))
    header = ("split", "static filter", "key frames dropped", "dropped: no context frame")
    return _table(header, rows) if rows else ["(the readers report no filter counts)"]


def _loads(load: Callable[[], str], what: str, issues: Issues) -> str:
    """``load()``'s description of a loadable file, or the error (a problem)."""
    try:
        return f"loadable: {load()}"
    except (OSError, ValueError) as err:
        issues.add(f"{what} not loadable: {err}", True)
        return f"**not loadable**: {err}"


def encoder_status(key: str, family: str | None, source: str | None, issues: Issues) -> str:
    """A weight file checked as the run checks it (its family's architecture, its SHA-256
    name); a URL only in torch's hub cache (the run downloads it: a warning)."""
    from md4all.models.pretrained import check_family_file
    from md4all.models.weights import cached_url_path, is_url, load_state_dict_source

    def check(path: str) -> str:
        if family is None:
            return f"{len(load_state_dict_source(path))} tensors"
        check_family_file(family, path, key)
        return f"fits the {family} encoder"

    if not source:
        return "none (random initialisation)"
    if not is_url(str(source)):
        return _loads(functools.partial(check, str(source)), "encoder weights", issues)
    cached = cached_url_path(str(source))
    if cached.is_file():
        return f"in torch's hub cache `{cached}`, " + _loads(
            functools.partial(check, str(cached)), "encoder weights", issues)
    issues.add(f"the run downloads {key} from {source}", False)
    return f"not in torch's hub cache (`{cached}`): the run downloads it from {source}"


def check_checkpoints(cfg: DictConfig, issues: Issues) -> list[str]:
    """The teacher, the encoder's ImageNet weights and a resume checkpoint, loaded as the run
    loads them (``weights_only=True``: pickled code is refused, never run; nothing downloaded)."""

    from md4all.checkpoint_io import RESUME_KEYS, validate_checkpoint
    from md4all.methods.build import resolve_checkpoint
    from md4all.models.weights import is_url

    def teacher() -> str:
        path = resolve_checkpoint(cfg.method.teacher, cfg.method.get("teacher_checkpoint", "last"))
        state = validate_checkpoint(path, "method.teacher", require=("state_dict",))
        return f"`{path}` ({len(state['state_dict'])} tensors)"

    def resume() -> str:
        validate_checkpoint(cfg.ckpt_path, "ckpt_path", require=RESUME_KEYS)
        return "a full Lightning checkpoint"

    rows = []
    if "teacher" in cfg.method.keys():  # `in` is False for a missing (???) value
        if OmegaConf.is_missing(cfg.method, "teacher") or cfg.method.teacher is None:
            status = "**not set**: set teacher=<baseline run folder or .ckpt>"
            issues.add("method.teacher is not set (this method distils a baseline)", True)
        else:
            status = _loads(teacher, "teacher", issues)
        rows.append(("teacher", f"`teacher={OmegaConf.select(cfg, 'method.teacher')}`",
                     status))
    families = OmegaConf.to_container(cfg.weights, resolve=True) if "weights" in cfg else {}
    used = OmegaConf.select(cfg, "model.encoder.weights")
    sources = {f"weights.{family}": (family, source) for family, source in families.items()}
    if used not in families.values():  # model.encoder.weights set on its own
        sources["model.encoder.weights"] = (None, used)
    for key, (family, source) in sources.items():
        if source == used:
            rows.append(("encoder ImageNet weights", f"`{key}={source or 'null'}`",
                         encoder_status(key, family, source, issues)))
        elif source and not is_url(str(source)):  # the run checks every local family file
            rows.append((f"{family} ImageNet weights (not used)", f"`{key}={source}`",
                         encoder_status(key, family, source, issues)))
    if cfg.get("ckpt_path"):
        rows.append(("resume", f"`ckpt_path={cfg.ckpt_path}`",
                     _loads(resume, "resume checkpoint", issues)))
    return _table(("what", "config", "status"), rows)


def disk_line(output_dir: Path, min_free_gb: float, issues: Issues) -> str:
    """Free space of the disk that will hold ``output_dir`` (its nearest existing parent)."""
    folder = output_dir.expanduser().absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    free = shutil.disk_usage(folder).free / 1e9
    line = f"outputs `{output_dir}` (`paths.output_dir`): {free:,.1f} GB free"
    if free < min_free_gb:
        issues.add(f"only {free:.1f} GB free for the outputs (< {min_free_gb:g} GB)", False)
        line += f" — **warning: below {min_free_gb:g} GB**"
    return line


def findings_section(findings: dict[tuple[str, str], Finding], states: dict[str, SplitState],
                     skip_translations: bool, issues: Issues) -> list[str]:
    """The table of files read, and one issue per split, kind and outcome (every file counts)."""
    def order(key: tuple[str, str]) -> tuple[int, int, str]:
        split, kind = key
        return SPLITS.index(split), {KEY_IMAGE: 0, CONTEXT: 1, DEPTH: 2}.get(kind, 3), kind

    rows = []
    for (split, kind), finding in sorted(findings.items(), key=lambda entry: order(entry[0])):
        rows.append((split, kind, _n(finding.checked), _n(len(finding.missing)),
                     _n(len(finding.bad))))
        read = states[split].read_by_run
        skippable = kind.startswith(TRANSLATION) and skip_translations
        outcomes = (("missing", [(path, "") for path in finding.missing], read and not skippable),
                    ("undecodable" if kind != DEPTH else "unreadable", finding.bad, read))
        for what, entries, problem in outcomes:
            if not entries:
                continue
            listed = "; ".join(f"`{path}`" + (f" ({why})" if why else "")
                               for path, why in entries[:SHOWN])
            if len(entries) > SHOWN:
                listed += f" and {len(entries) - SHOWN} more"
            note = ""
            if not read:
                note = " (not read by this run)"
            elif not problem:
                note = " (`mixing.on_missing=skip`: the run feeds the easy frame instead)"
            issues.add(f"{split}, {kind}: {len(entries)} {what}{note}: {listed}", problem,
                       files=[path for path, _ in entries])
    return _table(("split", "files", "checked", "missing", "undecodable"), rows)
