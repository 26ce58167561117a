"""The explicit package list of pyproject.toml names every package of the source tree
(a package left out is missing from a regular install, though an editable one works),
and tools/README.md gives every file of tools/ its role."""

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


def _tools_readme_sections() -> dict[str, str]:
    text = (ROOT / "tools" / "README.md").read_text(encoding="utf-8")
    return {part.split("\n", 1)[0]: part.split("\n", 1)[1] for part in text.split("\n## ")[1:]}


def test_tools_readme_names_every_file_of_tools() -> None:
    """tools/README.md gives each file its role: a file added without one fails."""
    text = (ROOT / "tools" / "README.md").read_text(encoding="utf-8")
    tools = ROOT / "tools"
    entries = [p for p in tools.iterdir() if p.name not in {"__init__.py", "README.md"}]
    entries += [p for p in (tools / "dev").iterdir() if p.name != "__init__.py"]
    missing = []
    for p in entries:
        if p.name == "__pycache__" or p.name.startswith("."):
            continue
        rel = p.relative_to(tools).as_posix() + ("/" if p.is_dir() else "")
        if f"`{rel}`" not in text:
            missing.append(rel)
    assert missing == []


def test_tools_readme_commands_are_the_registered_ones() -> None:
    from dtem.cli import COMMANDS

    section = next(v for k, v in _tools_readme_sections().items() if k.startswith("Commands"))
    listed = [
        line.split("`")[1].removesuffix(".py").removesuffix("/")
        for line in section.splitlines()
        if line.startswith("| `")
    ]
    assert sorted("dtem.tools." + name for name in listed) == sorted(COMMANDS)
    for name in listed:  # a command has its parser: register(subparsers)
        path = ROOT / "tools" / name
        files = (
            [path / "cli.py", path / "__init__.py"]
            if path.is_dir()
            else [path.parent / (name + ".py")]
        )
        sources = "".join(f.read_text(encoding="utf-8") for f in files if f.exists())
        assert "\ndef register(" in sources, name
