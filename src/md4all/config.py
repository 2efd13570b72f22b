"""Where the Hydra configuration lives, however md4all is installed.

The ``conf/`` tree sits at the repository root. An editable install (``make install``) finds it
next to ``src/``; any other layout sets ``MD4ALL_CONF_DIR``. The location is resolved to an
absolute path, so it never depends on the current working directory (STYLE.md habit 4).
"""

from __future__ import annotations

import os
from pathlib import Path

CONF_ENV = "MD4ALL_CONF_DIR"


def conf_dir() -> Path:
    """The absolute path of md4all's ``conf/`` directory.

    Raises:
        FileNotFoundError: naming the places searched, if no ``conf/train.yaml`` is found.
    """
    candidates: list[Path] = []
    if env := os.environ.get(CONF_ENV):
        candidates.append(Path(env).expanduser())
    candidates.append(Path(__file__).resolve().parents[2] / "conf")  # <repo>/src/md4all/config.py
    for candidate in candidates:
        if (candidate / "train.yaml").is_file():
            return candidate.resolve()
    searched = ", ".join(str(c) for c in candidates)
    raise FileNotFoundError(
        f"md4all's config directory was not found (searched: {searched}). Install md4all "
        f"editable from its repository (`make install`) or set {CONF_ENV}=<repo>/conf."
    )
