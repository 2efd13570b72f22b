"""User errors print one line ``md4all.<command>: error: ...`` and exit 2 (md4all.cli).

The real entry points run as subprocesses with a refused checkpoint (a pickle that would run code),
a missing path, and, for the Hydra ones, unknown keys. One case per entry point is in the default
suite (each subprocess costs ~5 s of imports); the others are marked slow.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

import md4all
from helpers import run_module
from md4all.checkpoint_io import validate_checkpoint
from md4all.cli import (
    EXIT_USER_ERROR,
    TRACEBACK_ENV,
    UserError,
    entry_point,
    hydra_entry_point,
    user_error_message,
)
from md4all.config import conf_dir
from md4all.predict import PredictError

HYDRA = ("md4all.train", "md4all.evaluate", "md4all.evaluate_artifacts", "md4all.translate",
         "md4all.translation.train", "md4all.translation.domains")


class _RunsCode:
    """Unpickles to ``exec(code)``: what a malicious checkpoint does under ``weights_only=False``."""

    def __init__(self, code: str) -> None:
        self.code = code

    def __reduce__(self) -> tuple[Callable[..., Any], tuple[str]]:
        return exec, (self.code,)


def write_crafted_checkpoint(path: Path, marker: Path) -> Path:
    """A Lightning-looking ``.ckpt`` whose unpickling creates ``marker``."""
    payload = _RunsCode(f"open({str(marker)!r}, 'w').close()")
    torch.save({"state_dict": payload, "hyper_parameters": {}, "global_step": 0}, path)
    return path


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    """The inputs of the cases: a crafted checkpoint, its marker, a missing path, one image."""
    import cv2

    marker = tmp_path / "MARKER"
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), np.zeros((8, 8, 3), np.uint8))
    return {"evil": write_crafted_checkpoint(tmp_path / "crafted.ckpt", marker),
            "marker": marker, "missing": tmp_path / "no-such-file.ckpt", "image": image,
            "tmp": tmp_path}


def test_the_crafted_checkpoint_runs_code_when_unpickled(tmp_path: Path) -> None:
    """Sanity check of the payload: without ``weights_only`` it does create the marker."""
    marker = tmp_path / "MARKER"
    write_crafted_checkpoint(tmp_path / "crafted.ckpt", marker)
    assert not marker.exists()
    torch.load(tmp_path / "crafted.ckpt", weights_only=False)
    assert marker.exists()


# ----------------------------------------------------------------- the real entry points
# (module, arguments with {evil} {missing} {image} {tmp} placeholders, text the line must hold)
EVIL, MISSING = "{evil}", "{missing}"
CHECKPOINT_KEY = {"md4all.train": "ckpt_path", "md4all.evaluate": "checkpoint",
                  "md4all.evaluate_artifacts": "checkpoint",
                  "md4all.translate": "translate.checkpoint",
                  "md4all.translation.train": "ckpt_path"}
CASES = [
    *[(m, [f"{key}={path}"], path) for m, key in CHECKPOINT_KEY.items() for path in (EVIL, MISSING)],
    *[(m, [override], override.split("=")[0]) for m in CHECKPOINT_KEY
      for override in ("nosuchkey=1", "trainer.nosuchkey=1")],
    ("md4all.translation.train", ["translate.domain_a={missing}"], MISSING),
    ("md4all.predict", ["{evil}", "{image}", "--out", "{tmp}/out"], EVIL),
    ("md4all.predict", ["{missing}", "{image}", "--out", "{tmp}/out"], MISSING),
    ("md4all.deploy.export", ["{evil}", "--format", "torchscript", "--out", "{tmp}/x.pt"], EVIL),
    ("md4all.deploy.export", ["{missing}", "--format", "torchscript", "--out", "{tmp}/x.pt"],
     MISSING),
    ("md4all.convert", ["{evil}", "{tmp}/out.ckpt"], EVIL),
    ("md4all.convert", ["{missing}", "{tmp}/out.ckpt"], MISSING),
    ("md4all.report", ["table1", "--root", "{missing}"], MISSING),
    ("md4all.experiments", ["list", "nosuchtable"], "nosuchtable"),
    ("md4all.experiments", ["run", "table1", "--root", "{tmp}/exp", "nosuchkey=1"], "nosuchkey"),
    ("md4all.experiments", ["run", "table1", "--root", "{tmp}/exp",
                            "model.encoder.weights={missing}"], MISSING),
    ("md4all.data", ["robotcar", "prepare", "--root", "{missing}"], MISSING),
    ("md4all.data", ["stats", "nosuchkey=1"], "nosuchkey"),
    ("md4all.data", ["dense", "lut", "--root", "{missing}"], MISSING),
    ("md4all.data", ["drives", "prepare", "--root", "{missing}"], MISSING),
    ("md4all.data", ["export-drives", "--world", "{missing}", "--out", "{tmp}/drives"], MISSING),
    ("md4all.data", ["synthetic", "--out", "{tmp}", "--preset", "tiny"], "{tmp}"),
    ("md4all.bench", ["nosuchkey=1"], "nosuchkey"),  # bench takes no paths, only overrides
    ("md4all.translation.boreas", ["--root", "{missing}", "--tags", "{missing}", "--out", "{tmp}"],
     MISSING),
    ("md4all.translation.quality", ["--world", "{missing}"], MISSING),
    ("md4all.translation.domains", [], "domains.out"),
    ("md4all.translation.recipe", ["--out", "{tmp}/recipe", "--job", "forkgan:dusk"],
     "forkgan:dusk"),
]
# One case per entry point, where the error comes before any heavy work.
FAST = [
    ("md4all.train", ["ckpt_path={evil}"], EVIL),
    ("md4all.evaluate", ["checkpoint={evil}"], EVIL),
    ("md4all.evaluate_artifacts", ["nosuchkey=1"], "nosuchkey"),
    ("md4all.translate", ["trainer.nosuchkey=1"], "trainer.nosuchkey"),
    ("md4all.translation.train", ["ckpt_path={missing}"], MISSING),
    ("md4all.predict", ["{evil}", "{image}", "--out", "{tmp}/out"], EVIL),
    ("md4all.deploy.export", ["{evil}", "--format", "torchscript", "--out", "{tmp}/x.pt"], EVIL),
    ("md4all.convert", ["{missing}", "{tmp}/out.ckpt"], MISSING),
    ("md4all.report", ["table1", "--root", "{missing}"], MISSING),
    ("md4all.experiments", ["list", "nosuchtable"], "nosuchtable"),
    ("md4all.data", ["robotcar", "prepare", "--root", "{missing}"], MISSING),
    ("md4all.bench", ["nosuchkey=1"], "nosuchkey"),
    ("md4all.translation.boreas", ["--root", "{missing}", "--tags", "{missing}", "--out", "{tmp}"],
     MISSING),
    ("md4all.translation.quality", ["--world", "{missing}"], MISSING),
    ("md4all.translation.domains", [], "domains.out"),
    ("md4all.translation.recipe", ["--out", "{tmp}/recipe", "--job", "forkgan:dusk"],
     "forkgan:dusk"),
]
SLOW = [case for case in CASES if case not in FAST]
# md4all.convert logs that it reads a file outside torch's allow-list with its restricted
# unpickler (an INFO line on stderr) before it refuses the file.
LOGS_FIRST = {("md4all.convert", EVIL)}


def _fill(text: str, files: dict[str, Path]) -> str:
    return text.format(**{k: str(v) for k, v in files.items()})


def _check_one_error_line(module: str, args: list[str], needle: str,
                          files: dict[str, Path]) -> None:
    argv = [_fill(a, files) for a in args]
    if module in HYDRA:
        argv.append(f"hydra.run.dir={files['tmp'] / 'run'}")
    out = run_module(module, *argv, cwd=files["tmp"], timeout=300)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    context = f"rc={out.returncode}\nstderr:\n{out.stderr[-3000:]}"
    assert out.returncode == EXIT_USER_ERROR, context
    assert "Traceback" not in out.stderr, context
    if (module, needle) in LOGS_FIRST:
        lines = lines[-1:]
    assert len(lines) == 1, context
    assert lines[0].startswith(f"{module}: error: "), context
    assert _fill(needle, files) in lines[0], context
    assert not files["marker"].exists(), "the crafted checkpoint ran its code"


@pytest.mark.parametrize(("module", "args", "needle"), FAST, ids=[c[0] for c in FAST])
def test_an_entry_point_reports_one_error_line(module: str, args: list[str], needle: str,
                                               files: dict[str, Path]) -> None:
    _check_one_error_line(module, args, needle, files)


@pytest.mark.slow
@pytest.mark.parametrize(("module", "args", "needle"), SLOW,
                         ids=[f"{c[0]} {' '.join(c[1])}" for c in SLOW])
def test_every_user_error_is_one_line(module: str, args: list[str], needle: str,
                                      files: dict[str, Path]) -> None:
    _check_one_error_line(module, args, needle, files)


def test_every_entry_point_has_a_fast_case() -> None:
    """Each ``python -m md4all.<x>`` module with a ``main`` is in the default suite once."""
    package = Path(md4all.__file__).parent
    found = set()
    for path in package.rglob("*.py"):
        text = path.read_text()
        if "\ndef main(" in text and 'if __name__ == "__main__"' in text:
            parts = path.relative_to(package.parent).with_suffix("").parts
            found.add(".".join(parts[:-1] if parts[-1] == "__main__" else parts))
    assert sorted(c[0] for c in FAST) == sorted(found)
    assert all(case in CASES for case in FAST)


# ----------------------------------------------------------- the classification, in process
def _raised(error: BaseException) -> BaseException:
    try:
        raise error
    except BaseException as caught:  # noqa: BLE001 - to get a traceback
        return caught


def _from(call: Callable[[], object]) -> BaseException:
    with pytest.raises(BaseException) as info:
        call()
    return info.value


def _compose_error(*overrides: str) -> BaseException:
    def run() -> None:
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            compose("train", overrides=list(overrides))
    return _from(run)


def test_composition_errors_name_the_key() -> None:
    assert user_error_message(_compose_error("nosuchkey=1")) == (
        "Could not override 'nosuchkey'. To append to your config use +nosuchkey=1 "
        "(Key 'nosuchkey' is not in struct)")
    nested = user_error_message(_compose_error("trainer.nosuchkey=1"))
    assert nested is not None and "(trainer.nosuchkey: Key 'nosuchkey' is not in struct)" in nested
    group = user_error_message(_compose_error("model=nosuch"))
    assert group is not None and group.startswith("In 'train': Could not find 'model/nosuch'")
    assert "(available: " in group and "resnet18" in group and "\n" not in group
    syntax = user_error_message(_compose_error("a=[1"))
    assert syntax is not None and syntax.startswith("override 'a=[1': ")


def test_our_checks_are_user_errors_and_library_errors_are_not(tmp_path: Path) -> None:
    evil = write_crafted_checkpoint(tmp_path / "crafted.ckpt", tmp_path / "MARKER")
    refused = _from(lambda: validate_checkpoint(evil, "ckpt_path"))
    message = user_error_message(refused)
    assert message is not None and message.startswith(f"ckpt_path={evil}: not a checkpoint")
    assert "\x1b[" not in message and "\n" not in message  # torch's bold escapes are dropped
    missing = _from(lambda: validate_checkpoint(tmp_path / "none.ckpt", "checkpoint"))
    assert user_error_message(missing) == f"checkpoint={tmp_path / 'none.ckpt'}: no such checkpoint file"
    # A ValueError raised outside md4all (here: the json module) is a programming error.
    assert user_error_message(_from(lambda: json.loads("{"))) is None
    assert user_error_message(_raised(ValueError("raised by a test, not md4all"))) is None
    assert user_error_message(_raised(KeyError("k"))) is None
    assert user_error_message(_raised(TypeError("t"))) is None
    # md4all's own exception classes, wherever raised; FileNotFoundError / FileExistsError.
    assert user_error_message(_raised(PredictError("bad input"))) == "bad input"
    assert user_error_message(_raised(UserError("\x1b[1mbold\x1b[0m\n  two"))) == "bold two"
    assert user_error_message(_raised(FileExistsError("occupied"))) == "occupied"


def test_an_instantiation_error_is_a_user_error_only_through_its_cause(tmp_path: Path) -> None:
    missing = tmp_path / "none.ckpt"
    ours = _from(lambda: instantiate({"_target_": "md4all.checkpoint_io.validate_checkpoint",
                                      "path": str(missing), "key": "method.teacher"}))
    message = user_error_message(ours)
    assert message is not None and f"teacher={missing}: no such checkpoint" in message
    theirs = _from(lambda: instantiate({"_target_": "json.loads", "s": "{"}))
    assert user_error_message(theirs) is None


def test_entry_point_prints_one_line_and_returns_2(capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    @entry_point("md4all.demo")
    def main(error: BaseException | None = None) -> int | None:
        if error is not None:
            raise error
        return None

    monkeypatch.delenv(TRACEBACK_ENV, raising=False)
    assert main() == 0
    assert main(FileNotFoundError("/x/y: no such file")) == EXIT_USER_ERROR
    assert capsys.readouterr().err == "md4all.demo: error: /x/y: no such file\n"
    with pytest.raises(KeyError):  # a programming error keeps its traceback
        main(KeyError("k"))
    monkeypatch.setenv(TRACEBACK_ENV, "1")
    with pytest.raises(FileNotFoundError):
        main(FileNotFoundError("/x/y"))
    assert capsys.readouterr().err == ""


def test_hydra_entry_point_in_process(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Composition errors and the task's user errors: one line, 2; other errors propagate."""
    from hydra.core.global_hydra import GlobalHydra

    raised: list[BaseException] = []

    @hydra_entry_point("md4all.demo", "train")
    def main(cfg: Any) -> None:
        raise raised[0]

    def run(*overrides: str) -> int:
        monkeypatch.setattr(sys, "argv", ["demo", *overrides, f"hydra.run.dir={tmp_path}/run"])
        try:
            return main()
        finally:
            GlobalHydra.instance().clear()

    monkeypatch.delenv(TRACEBACK_ENV, raising=False)
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    assert run("nosuchkey=1") == EXIT_USER_ERROR
    assert capsys.readouterr().err.startswith("md4all.demo: error: Could not override 'nosuchkey'")
    raised.append(UserError("a bad value"))
    with pytest.raises(SystemExit) as exit_info:
        run()
    assert exit_info.value.code == EXIT_USER_ERROR
    assert capsys.readouterr().err == "md4all.demo: error: a bad value\n"
    raised[0] = ZeroDivisionError("a bug")
    with pytest.raises(ZeroDivisionError):
        run()
    assert "HYDRA_FULL_ERROR" not in os.environ  # restored


def test_the_subprocess_helper_reports_the_exit_status(tmp_path: Path) -> None:
    out = run_module("json.tool", "--no-such-option", cwd=tmp_path)
    assert isinstance(out, subprocess.CompletedProcess) and out.returncode == 2
    assert "--no-such-option" in out.stderr
