"""The explicit package list of pyproject.toml names every package of the source tree
(a package left out is missing from a regular install, though an editable one works)."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_every_package_directory_is_in_the_package_list() -> None:
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    listed = set(setup["setuptools"]["packages"])
    found = set()
    for name, folder in setup["setuptools"]["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join([name, *rel.parts]))
    assert found, "no package found under package-dir"
    assert sorted(found - listed) == []
    assert sorted(listed - found) == []
