"""Worlds: the ASCII grid format, its parser, and the built-in worlds."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from dtem.core.errors import DtemError

__all__ = [
    "FREE",
    "GLASS",
    "POLE",
    "WALL",
    "World",
    "WorldError",
    "builtin_worlds",
    "load_world",
    "parse_world",
]


FREE, WALL, GLASS, POLE = 0, 1, 2, 3
_CELLS = {"#": WALL, "g": GLASS, "o": POLE, ".": FREE, " ": FREE}


class WorldError(DtemError, ValueError):  # type: ignore[misc, unused-ignore]
    """A world file or name cannot be understood."""


@dataclass(frozen=True, eq=False)
class World:
    """A grid world: ``grid`` ``uint8`` ``(rows, cols)`` of cell kinds, top row north."""

    name: str
    grid: np.ndarray
    scale: float
    places: dict[str, tuple[float, float]]
    """Place letter → centre ``(x, y)`` in metres."""
    route: tuple[str, ...]
    labels: dict[str, str] = field(default_factory=dict)
    """Place letter → landmark label."""

    @property
    def size(self) -> tuple[float, float]:
        """Width and height in metres."""
        return self.grid.shape[1] * self.scale, self.grid.shape[0] * self.scale

    def cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of points (floor; may fall outside the grid)."""
        col = np.floor(x / self.scale).astype(np.int64)
        row = self.grid.shape[0] - 1 - np.floor(y / self.scale).astype(np.int64)
        return row, col

    def centre(self, row: int, col: int) -> tuple[float, float]:
        return ((col + 0.5) * self.scale, (self.grid.shape[0] - row - 0.5) * self.scale)


def parse_world(text: str, name: str = "world") -> World:
    """Read a world from the text format in the package docstring.

    Raises
    ------
    WorldError
        Unknown keywords or cells, no ``map``, a route through unknown places.
    """
    scale = 1.0
    route: list[str] = []
    labels: dict[str, str] = {}
    rows: list[str] | None = None
    for n, raw in enumerate(text.splitlines(), start=1):
        if rows is not None:
            if raw.strip():
                rows.append(raw.rstrip("\n"))
            continue
        line = raw.split("#", 1)[0].strip() if not raw.lstrip().startswith("map") else "map"
        if not line:
            continue
        word, _, rest = line.partition(" ")
        rest = rest.strip()
        try:
            if word == "name":
                name = rest
            elif word == "scale":
                scale = float(rest)
                if not scale > 0:
                    raise ValueError("scale must be positive")
            elif word == "route":
                route = rest.split()
            elif word == "landmark":
                place, _, label = rest.partition(" ")
                if not label.strip():
                    raise ValueError("landmark PLACE LABEL")
                labels[place] = label.strip()
            elif word == "map":
                rows = []
            else:
                raise ValueError(f"unknown keyword {word!r}")
        except ValueError as exc:
            raise WorldError(f"{name}:{n}: {exc}") from None
    if not rows:
        raise WorldError(f"{name}: no map (a line 'map' followed by the grid)")
    width = max(len(r) for r in rows)
    grid = np.full((len(rows), width), WALL, dtype=np.uint8)
    places: dict[str, tuple[int, int]] = {}
    for i, r in enumerate(rows):
        for j, ch in enumerate(r):
            if ch.isupper():
                if ch in places:
                    raise WorldError(f"{name}: place {ch} appears twice")
                places[ch] = (i, j)
                grid[i, j] = FREE
            elif ch in _CELLS:
                grid[i, j] = _CELLS[ch]
            else:
                raise WorldError(f"{name}: unknown cell {ch!r} in map row {i + 1}")
    world = World(
        name=name,
        grid=grid,
        scale=scale,
        places={},
        route=tuple(route),
        labels=labels,
    )
    centres = {p: world.centre(i, j) for p, (i, j) in places.items()}
    world = replace(world, places=centres)
    if len(route) < 2:
        raise WorldError(f"{name}: the route needs at least two places")
    for p in [*route, *labels]:
        if p not in centres:
            raise WorldError(f"{name}: place {p} is not on the map")
    return world


def builtin_worlds() -> list[str]:
    """Names of the worlds shipped in ``tools/worlds``."""
    root = resources.files("dtem.tools") / "worlds"
    return sorted(p.name[:-4] for p in root.iterdir() if p.name.endswith(".txt"))


def load_world(spec: str | Path) -> World:
    """A built-in world by name, or a world file by path."""
    path = Path(spec)
    if path.suffix == ".txt" or path.exists():
        try:
            return parse_world(path.read_text(encoding="utf-8"), path.stem)
        except OSError as exc:
            raise WorldError(f"{spec}: {exc.strerror or exc}") from exc
    res = resources.files("dtem.tools") / "worlds" / f"{spec}.txt"
    if not res.is_file():
        raise WorldError(f"no world {spec!r}: built-in worlds are {builtin_worlds()}")
    return parse_world(res.read_text(encoding="utf-8"), str(spec))
