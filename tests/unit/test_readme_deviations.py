"""README "Known deviations": every profile key is documented with its default and official value."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pytest
import yaml

from helpers import REPO
from md4all.config import conf_dir

README = REPO / "README.md"
HEADER = "## Known deviations from the paper and the authors' code"
PROFILE_DIR = conf_dir() / "profile"
NOT_SWITCHES = {"name", "defaults"}  # the profile's label and Hydra's defaults list


def deviations_section(readme: str) -> str:
    """The README text from the Known-deviations header to the next ``## `` header (or the end)."""
    start = readme.find(HEADER)
    if start < 0:
        raise ValueError(f"README.md has no section {HEADER!r}")
    end = readme.find("\n## ", start + len(HEADER))
    return readme[start:] if end < 0 else readme[start:end]


def profile_switches(name: str) -> dict[str, Any]:
    """The switches of ``conf/profile/<name>.yaml`` (without ``name`` and ``defaults``)."""
    data = yaml.safe_load((PROFILE_DIR / f"{name}.yaml").read_text(encoding="utf-8"))
    return {k: v for k, v in data.items() if k not in NOT_SWITCHES}


def as_yaml(value: Any) -> str:
    """A YAML scalar as written in the README, e.g. ``False`` -> ``false``."""
    return str(value).lower() if isinstance(value, bool) else str(value)


def problems(section: str, default: Mapping[str, Any], official: Mapping[str, Any]) -> list[str]:
    """What the section's table gets wrong about the profile keys (empty: nothing).

    Each key needs exactly one table row ``| item naming `profile.<key>` | authors | default |
    official |`` whose default cell names the default value and whose official cell names the
    official value, both in backticks.
    """
    rows = [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in section.splitlines() if line.lstrip().startswith("|")]
    found = []
    for key in default:
        named = [r for r in rows if f"`profile.{key}`" in r[0]]
        if len(named) != 1:
            found.append(f"profile.{key}: {len(named)} table rows name it, expected 1")
            continue
        cells = named[0]
        if len(cells) != 4:
            found.append(f"profile.{key}: row has {len(cells)} cells, expected 4: {cells}")
            continue
        for column, values, cell in (("default", default, cells[2]),
                                     ("official", official, cells[3])):
            if f"`{as_yaml(values.get(key))}`" not in cell:
                found.append(f"profile.{key}: the {column} cell {cell!r} does not name "
                             f"`{as_yaml(values.get(key))}`")
    return found


@pytest.fixture(scope="module")
def section() -> str:
    return deviations_section(README.read_text(encoding="utf-8"))


def test_default_and_official_profiles_set_the_same_keys() -> None:
    default, official = profile_switches("default"), profile_switches("official")
    assert default and sorted(default) == sorted(official)


def test_readme_documents_every_profile_key_with_both_values(section: str) -> None:
    assert problems(section, profile_switches("default"), profile_switches("official")) == []


def test_check_flags_an_undocumented_key_and_a_stale_value(section: str) -> None:
    default, official = profile_switches("default"), profile_switches("official")
    assert problems(section, {**default, "new_quirk": True}, {**official, "new_quirk": False}) == [
        "profile.new_quirk: 0 table rows name it, expected 1"
    ]
    stale = problems(section, default, {**official, "intrinsics": "per_sample"})
    assert len(stale) == 1 and stale[0].startswith("profile.intrinsics: the official cell")


def test_section_ends_at_the_next_header() -> None:
    text = f"intro\n{HEADER}\n\n| a |\n\n## Next\nmore"
    assert deviations_section(text) == f"{HEADER}\n\n| a |\n"
    with pytest.raises(ValueError, match="Known deviations"):
        deviations_section("## Other\n")
