"""md4all.translation.data.list_images: folders and .txt lists of images."""

from __future__ import annotations

from pathlib import Path

import pytest

from fixtures.translation import write_domain
from md4all.translation.data import UnpairedImages, list_images


def test_list_file_relative_and_absolute_paths(tmp_path: Path) -> None:
    paths = write_domain(tmp_path / "images", 3, 0.5, (1.0, 1.0, 1.0), (8, 8), seed=0)
    listing = tmp_path / "domain.txt"
    listing.write_text(f"# day frames\nimages/{paths[2].name}\n\n{paths[0]}\n")
    assert list_images(listing) == [tmp_path / "images" / paths[2].name, paths[0]]
    assert list_images(tmp_path / "images") == paths


def test_list_file_errors_name_the_key_and_line(tmp_path: Path) -> None:
    listing = tmp_path / "domain.txt"
    listing.write_text("# nothing\n")
    with pytest.raises(FileNotFoundError, match="pretrain.domain_a=.*names no image"):
        list_images(listing, "pretrain.domain_a")
    listing.write_text("a.png\n")
    write_domain(tmp_path / "images", 1, 0.5, (1.0, 1.0, 1.0), (8, 8), seed=0)
    with pytest.raises(FileNotFoundError, match=r"pretrain.domain_b=.*line 1 names .*a.png"):
        UnpairedImages(tmp_path / "images", listing, load_size=(8, 8), config_key="pretrain")
