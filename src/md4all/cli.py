"""One error line for user errors, shared by every entry point.

A *user error* prints exactly one line ``md4all.<command>: error: <message>`` to stderr and exits
with status 2, without a traceback:

* Hydra's override and composition errors (unknown key, missing config group option, override
  syntax) and OmegaConf's missing mandatory values (``???``) and failed interpolations;
* a missing file or folder (``FileNotFoundError``) or an occupied output (``FileExistsError``);
* any exception class defined in md4all (``UserError``, ``PredictError``, ``ExportError``, ...);
* a ``ValueError`` raised by md4all's own code (its innermost frame is in the package): the
  value checks, e.g. a checkpoint that ``torch.load(weights_only=True)`` refuses;
* a Hydra ``InstantiationException`` caused by one of the above (a bad constructor argument).

Anything else is a programming error and keeps its traceback. ``MD4ALL_TRACEBACK=1`` shows the
traceback of user errors too.

Hydra's ``hydra.main`` reports errors itself (exit 1): composition errors before the task runs,
and the task's exceptions after an ``Error executing job`` line. :func:`hydra_entry_point`
therefore reports user errors raised by the task inside the task (then ``SystemExit(2)``, which
Hydra lets through), and runs Hydra with ``HYDRA_FULL_ERROR=1`` so that composition errors
reach :func:`entry_point` instead of being printed by Hydra.
"""

from __future__ import annotations

import functools
import inspect
import os
import re
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import hydra
from hydra.errors import (
    ConfigCompositionException,
    InstantiationException,
    MissingConfigException,
    OverrideParseException,
    SearchPathException,
)
from omegaconf import DictConfig
from omegaconf.errors import (
    InterpolationResolutionError,
    MissingMandatoryValue,
    OmegaConfBaseException,
)

from md4all.config import conf_dir

TRACEBACK_ENV = "MD4ALL_TRACEBACK"
EXIT_USER_ERROR = 2
_PACKAGE = Path(__file__).resolve().parent
_ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*m")  # terminal styling (torch's messages use bold)


class UserError(Exception):
    """A problem with the user's input or files, reported as one line (where no builtin fits)."""


def _one_line(text: str) -> str:
    """``text`` without terminal styling, its lines stripped and joined by spaces."""
    text = _ANSI_ESCAPE.sub("", text)
    return " ".join(line.strip() for line in text.splitlines() if line.strip())


def _in_package(file: str | None) -> bool:
    """Whether a source file lies inside the md4all package."""
    return file is not None and Path(file).resolve().is_relative_to(_PACKAGE)


def _defined_in_md4all(error: BaseException) -> bool:
    """Whether the error's class (or a base class) is defined in md4all (``__main__`` too)."""
    for cls in type(error).__mro__:
        try:
            if _in_package(inspect.getfile(cls)):
                return True
        except TypeError:  # a builtin class
            continue
    return False


def _raised_in_md4all(error: BaseException) -> bool:
    """Whether the innermost frame of the error's traceback is md4all code."""
    tb = error.__traceback__
    if tb is None:
        return False
    while tb.tb_next is not None:
        tb = tb.tb_next
    return _in_package(tb.tb_frame.f_code.co_filename)


def _omegaconf_line(error: OmegaConfBaseException) -> str:
    """The first line of an OmegaConf error, with its key when the line does not name it."""
    line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    if error.full_key and error.full_key not in line:
        line = f"{error.full_key}: {line}"
    return line


def user_error_message(error: BaseException) -> str | None:
    """The one-line message of a user error (see the module docstring), or None for any other
    exception (a programming error, to be shown with its traceback)."""
    if isinstance(error, InstantiationException):
        cause = error.__cause__
        return _one_line(str(error)) if cause and user_error_message(cause) else None
    if isinstance(error, MissingConfigException):
        options = f" (available: {', '.join(error.options)})" if error.options else ""
        return str(error).strip().splitlines()[0] + options
    if isinstance(error, OverrideParseException):
        return f"override '{error.override}': {_one_line(error.message)}"
    if isinstance(error, (ConfigCompositionException, SearchPathException)):
        cause = error.__cause__
        detail = f" ({_omegaconf_line(cause)})" if isinstance(cause, OmegaConfBaseException) else ""
        return _one_line(str(error)) + detail
    if isinstance(error, (MissingMandatoryValue, InterpolationResolutionError)):
        return _omegaconf_line(error)
    if (isinstance(error, (FileNotFoundError, FileExistsError)) or _defined_in_md4all(error)
            or (isinstance(error, ValueError) and _raised_in_md4all(error))):
        return _one_line(str(error)) or type(error).__name__
    return None


def _report(command: str, error: Exception) -> bool:
    """Print the error line of a user error (True); False for a programming error or when
    ``MD4ALL_TRACEBACK=1`` asks for the traceback."""
    message = user_error_message(error)
    if message is None or os.environ.get(TRACEBACK_ENV, "") not in ("", "0"):
        return False
    print(f"{command}: error: {message}", file=sys.stderr)
    return True


@contextmanager
def _hydra_full_error() -> Iterator[None]:
    """``HYDRA_FULL_ERROR=1`` for the duration: Hydra re-raises instead of printing."""
    before = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = before


def entry_point(command: str) -> Callable[[Callable[..., int | None]], Callable[..., int]]:
    """Decorate a ``main``: a user error prints one line and returns 2; it returns ``main``'s
    code otherwise (0 for None), for ``sys.exit(main())``.

    Args:
        command: the name in the error line, e.g. ``md4all.predict``.
    """

    def decorate(main: Callable[..., int | None]) -> Callable[..., int]:
        @functools.wraps(main)
        def guarded(*args: Any, **kwargs: Any) -> int:
            try:
                code = main(*args, **kwargs)
            except Exception as error:
                if not _report(command, error):
                    raise
                return EXIT_USER_ERROR
            return 0 if code is None else int(code)

        return guarded

    return decorate


def hydra_entry_point(command: str, config_name: str) -> Callable[[Callable[[DictConfig], Any]],
                                                                   Callable[..., int]]:
    """``hydra.main`` on md4all's config folder, with :func:`entry_point`'s error reporting.

    Args:
        command: the name in the error line, e.g. ``md4all.train``.
        config_name: the primary config, e.g. ``train``.
    """

    def decorate(task: Callable[[DictConfig], Any]) -> Callable[..., int]:
        @functools.wraps(task)
        def guarded_task(cfg: DictConfig) -> Any:
            try:
                return task(cfg)
            except Exception as error:
                if not _report(command, error):
                    raise
                raise SystemExit(EXIT_USER_ERROR) from None

        hydra_main = hydra.main(version_base="1.3", config_path=str(conf_dir()),
                                config_name=config_name)(guarded_task)

        @functools.wraps(hydra_main)
        def run(*args: Any, **kwargs: Any) -> Any:
            with _hydra_full_error():
                return hydra_main(*args, **kwargs)

        return entry_point(command)(run)

    return decorate
