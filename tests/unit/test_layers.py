"""The package's shape: no import cycle, imports only run down the layers, no file over 600 lines.

Every module under ``src/md4all`` is parsed with :mod:`ast` (nothing is imported); its md4all
imports, function-level ones included, are the arrows of the graph. Importing ``md4all.a.b``
also runs the package ``md4all.a`` (its ``__init__``), so that is an arrow too, unless the
importer lives inside that package.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pytest

import md4all

SRC = Path(md4all.__file__).resolve().parent
MAX_LINES = 600

# Layers, lowest first: ``(rank, name, members)``; a member is a top-level module or a package
# (every module inside it). A module imports only modules of a lower rank or of its own group;
# a group is one package of a layer, or the whole layer for the layers of top-level modules.
LAYERS: tuple[tuple[int, str, tuple[str, ...]], ...] = (
    (0, "bottom", ("ops", "config", "cli", "runs", "checkpoint_io", "callbacks", "io", "loggers", "timing",
                   "trim")),
    (1, "geometry", ("geometry",)),
    (2, "data|models|losses|viz|temporal", ("data", "models", "losses", "viz", "temporal")),
    (3, "eval|translation", ("eval", "translation")),
    (4, "methods", ("methods",)),
    (5, "deploy", ("deploy",)),
    (
        6,
        "entry",
        (
            "train",
            "evaluate",
            "evaluate_artifacts",
            "predict",
            "translate",
            "report",
            "bench",
            "speed",  # run.channels_last/compile = auto: times the methods' training steps
            "experiments",
            "convert",
            "check",
            "check_report",  # the check's report pieces (split out of check.py for length)
            "data.__main__",
            "translation.train",
        ),
    ),
)
TOP_LEVEL_LAYERS = {"bottom", "entry"}  # layers whose members import each other freely
ROOT = ""  # md4all/__init__.py: the version string only


@dataclass(frozen=True)
class Arrow:
    """One import: ``source`` imports ``target`` (module names relative to ``md4all``)."""

    source: str
    target: str
    line: int
    via_package: bool = False  # the target is a package run because one of its modules is

    def __str__(self) -> str:
        how = " (its package __init__)" if self.via_package else ""
        return f"{self.source or 'md4all'} -> {self.target}{how}  [{self.source_path}:{self.line}]"

    @property
    def source_path(self) -> str:
        return module_path(self.source)


def module_name(path: Path, root: Path) -> str:
    """``root/data/nuscenes.py`` -> ``data.nuscenes``; ``root/data/__init__.py`` -> ``data``."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def module_path(name: str) -> str:
    """Where a module of this repository's package lives, for messages."""
    return "src/md4all/" + (name.replace(".", "/") + ".py" if name else "__init__.py")


def find_modules(root: Path) -> dict[str, Path]:
    """Every module of the package at ``root``: name -> file."""
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def _is_package(name: str, modules: dict[str, Path]) -> bool:
    return name in modules and modules[name].name == "__init__.py"


def _resolve(importer: str, node: ast.ImportFrom, modules: dict[str, Path]) -> str | None:
    """The module named by ``from X import ...`` relative to ``md4all`` (None: not md4all)."""
    if node.level:
        package = importer if _is_package(importer, modules) else importer.rpartition(".")[0]
        parts = package.split(".") if package else []
        if node.level - 1 > len(parts):
            raise ValueError(
                f"{module_path(importer)}:{node.lineno}: relative import beyond md4all"
            )
        base = ".".join(parts[: len(parts) - (node.level - 1)])
        return ".".join(p for p in (base, node.module or "") if p)
    if node.module == "md4all":
        return ROOT
    if node.module and node.module.startswith("md4all."):
        return node.module.removeprefix("md4all.")
    return None


def imports_of(importer: str, tree: ast.AST, modules: dict[str, Path]) -> list[Arrow]:
    """The md4all arrows out of one module, function-level imports included."""
    arrows: list[Arrow] = []
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [
                a.name.removeprefix("md4all.") for a in node.names if a.name.startswith("md4all.")
            ]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(importer, node, modules)
            if base is None:
                continue
            for alias in node.names:
                sub = ".".join(p for p in (base, alias.name) if p)
                targets.append(sub if sub in modules else base)
        for target in targets:
            if target not in modules:
                raise ValueError(
                    f"{module_path(importer)}:{node.lineno}: no module md4all.{target}"
                )
            arrows.append(Arrow(importer, target, node.lineno))
            parts = target.split(".")
            for depth in range(1, len(parts)):
                package = ".".join(parts[:depth])
                if not (importer == package or importer.startswith(package + ".")):
                    arrows.append(Arrow(importer, package, node.lineno, via_package=True))
    return [a for a in arrows if a.target != a.source and a.target != ROOT]


def import_graph(root: Path) -> list[Arrow]:
    """Every md4all arrow of the package at ``root`` (each source/target pair once)."""
    modules = find_modules(root)
    seen: dict[tuple[str, str], Arrow] = {}
    for name, path in modules.items():
        for arrow in imports_of(name, ast.parse(path.read_text(), str(path)), modules):
            key = (arrow.source, arrow.target)
            if key not in seen or (seen[key].via_package and not arrow.via_package):
                seen[key] = arrow
    return sorted(seen.values(), key=lambda a: (a.source, a.target))


def cycles(arrows: Iterable[Arrow]) -> list[list[str]]:
    """One cycle ``[a, b, ..., a]`` per strongly connected component of more than one module."""
    graph: dict[str, list[str]] = {}
    for a in arrows:
        graph.setdefault(a.source, []).append(a.target)
        graph.setdefault(a.target, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_cycle_in(component, graph) for component in sorted(components)]


def _cycle_in(component: list[str], graph: dict[str, list[str]]) -> list[str]:
    """A shortest cycle through the first module of a strongly connected component."""
    members, start = set(component), component[0]
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w == start:
                    return paths[v] + [start]
                if w in members and w not in paths:
                    paths[w] = paths[v] + [w]
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start} in {component}")  # a component has one


def layer_of(name: str) -> tuple[int, str, str] | None:
    """``(rank, layer, group)`` of a module, or None if no layer names it."""
    best: tuple[int, tuple[int, str, str]] | None = None
    for rank, layer, members in LAYERS:
        for member in members:
            if name == member or name.startswith(member + "."):
                group = layer if layer in TOP_LEVEL_LAYERS else member.split(".")[0]
                if best is None or len(member) > best[0]:  # data.__main__ beats data
                    best = (len(member), (rank, layer, group))
    return None if best is None else best[1]


def layering_offences(arrows: Iterable[Arrow], modules: Iterable[str]) -> list[str]:
    """Each module no layer names, and each arrow that does not run down the layers."""
    out = [f"{module_path(m)}: md4all.{m} is in no layer of LAYERS" for m in sorted(modules)
           if m != ROOT and layer_of(m) is None]  # fmt: skip
    for a in arrows:
        src, dst = layer_of(a.source), layer_of(a.target)
        if src is None or dst is None or a.via_package:  # a package ranks as its modules
            continue
        if dst[0] < src[0] or dst[2] == src[2]:
            continue
        out.append(f"{a}: {src[2]} (rank {src[0]}) may not import {dst[2]} (rank {dst[0]})")
    return out


def long_files(root: Path, limit: int = MAX_LINES) -> list[str]:
    """``path: N lines`` for every module longer than ``limit`` lines."""
    out = []
    for name, path in find_modules(root).items():
        count = len(path.read_text().splitlines())
        if count > limit:
            out.append(f"{module_path(name)}: {count} lines")
    return out


# ------------------------------------------------------------------------------------------
# The checker itself, on a small package written for the test
# ------------------------------------------------------------------------------------------


def _package(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_graph_reads_every_kind_of_import(tmp_path: Path) -> None:
    root = _package(
        tmp_path,
        {
            "__init__.py": "",
            "ops.py": "import os\n",
            "geometry/__init__.py": "",
            "geometry/camera.py": "from md4all import ops\n",
            "data/__init__.py": "",
            "data/keys.py": "",
            "data/reader.py": (
                "from md4all.data import keys\nfrom .keys import *\n"
                "def f():\n    import md4all.geometry.camera\n"
            ),
            "models/__init__.py": "",
            "models/net.py": "from ..data.reader import f\n",
        },
    )
    got = {(a.source, a.target, a.line, a.via_package) for a in import_graph(root)}
    assert got == {
        ("geometry.camera", "ops", 1, False),
        ("data.reader", "data.keys", 1, False),
        ("data.reader", "geometry.camera", 4, False),
        ("data.reader", "geometry", 4, True),
        ("models.net", "data.reader", 1, False),
        ("models.net", "data", 1, True),
    }
    offences = layering_offences(import_graph(root), find_modules(root))
    assert offences == [
        "models.net -> data.reader  [src/md4all/models/net.py:1]: "
        "models (rank 2) may not import data (rank 2)"
    ]


def test_cycles_and_upward_arrows_are_reported(tmp_path: Path) -> None:
    root = _package(
        tmp_path,
        {
            "__init__.py": "",
            "ops.py": "def g():\n    from md4all.train import main\n",
            "config.py": "import md4all.ops\n",
            "train.py": "from md4all.config import x\n",
            "geometry/__init__.py": "",
            "geometry/a.py": "from md4all.geometry import b\n",
            "geometry/b.py": "from md4all.geometry.a import y\n",
            "stray.py": "",
        },
    )
    arrows = import_graph(root)
    assert cycles(arrows) == [
        ["config", "ops", "train", "config"],
        ["geometry.a", "geometry.b", "geometry.a"],
    ]
    offences = layering_offences(arrows, find_modules(root))
    assert offences[0] == "src/md4all/stray.py: md4all.stray is in no layer of LAYERS"
    assert offences[1].startswith("ops -> train  [src/md4all/ops.py:2]: bottom (rank 0)")
    assert len(offences) == 2  # same-layer arrows inside a package or the bottom layer are fine


def test_long_files(tmp_path: Path) -> None:
    root = _package(tmp_path, {"__init__.py": "", "a.py": "x = 1\n" * 4, "b.py": "x = 1\n" * 3})
    assert long_files(root, limit=3) == ["src/md4all/a.py: 4 lines"]


def test_unknown_md4all_import_is_an_error(tmp_path: Path) -> None:
    root = _package(tmp_path, {"__init__.py": "", "ops.py": "from md4all.nothere import x\n"})
    with pytest.raises(ValueError, match=r"src/md4all/ops.py:1: no module md4all.nothere"):
        import_graph(root)


# ------------------------------------------------------------------------------------------
# The package as it is
# ------------------------------------------------------------------------------------------

def test_no_import_cycle() -> None:
    found = cycles(import_graph(SRC))
    assert not found, "import cycles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_imports_run_down_the_layers() -> None:
    offences = layering_offences(import_graph(SRC), find_modules(SRC))
    assert not offences, f"{len(offences)} arrows against the layering:\n" + "\n".join(offences)


def test_no_source_file_over_600_lines() -> None:
    offenders = long_files(SRC)
    assert not offenders, f"files over {MAX_LINES} lines:\n" + "\n".join(offenders)
