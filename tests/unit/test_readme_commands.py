"""Every ``python -m md4all.train|evaluate|translate`` line of the README composes as written.

Placeholders (``<run>``) become a path, ``...`` (more overrides) is dropped, a multirun's comma
list contributes its first value; the rest must be keys and choices the configs have.
"""

from __future__ import annotations

import re
import shlex

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from helpers import REPO
from md4all.config import conf_dir

CONFIGS = {"train": "train", "evaluate": "evaluate", "translate": "translate"}


def readme_commands() -> list[tuple[str, list[str]]]:
    """(config name, overrides) of each README command line, continuation lines joined."""
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    commands = []
    for block in blocks:
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            match = re.match(r"python -m md4all\.(train|evaluate|translate) (.*)", line.strip())
            if match:
                args = shlex.split(match.group(2).split(" #", 1)[0].replace("<", "'/x/").replace(">", "'"))
                commands.append((CONFIGS[match.group(1)], args))
    return commands


def _overrides(args: list[str]) -> list[str]:
    out = []
    for arg in args:
        if arg in ("-m", "...") or "=" not in arg:
            continue
        key, value = arg.split("=", 1)
        if "," in value and not value.startswith("["):
            value = value.split(",", 1)[0]
        out.append(f"{key}={value}")
    return out


COMMANDS = readme_commands()


def test_the_readme_has_commands() -> None:
    assert len(COMMANDS) >= 30 and {name for name, _ in COMMANDS} == set(CONFIGS)


@pytest.mark.parametrize(("config", "args"), COMMANDS, ids=[" ".join(a) for _, a in COMMANDS])
def test_a_readme_command_composes(config: str, args: list[str]) -> None:
    overrides = _overrides(args)
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose(config, overrides=[*overrides, "paths.root_dir=/x"],
                      return_hydra_config=True)
    for override in overrides:  # a value the command sets is the value the config holds
        key, value = override.lstrip("+").split("=", 1)
        if "/" in key or key.startswith("hydra") or "." not in key:
            continue
        held = OmegaConf.select(cfg, key, throw_on_resolution_failure=False)
        assert held == yaml.safe_load(value), f"{key}: the README sets {value}, the config holds {held}"
