"""``dtem sim``: a seeded 2D robot simulator (corridors, rooms, laser, sonar, odometry).

A **world** is an ASCII occupancy grid with a scale (metres per cell), named
places and a route through them. A robot drives the route (shortest paths
between the places, smoothed, at a speed that varies per leg and along it),
and its sensors are sampled at a fixed rate:

- **laser**: a planar laser of ``beams`` beams over the forward 180° (first
  beam rightmost, as in the CARMEN logs), Gaussian range noise, dropouts (a
  dropped beam reads the maximum range, "no return");
- **sonar**: a ring of ``sonars`` sonars, each a cone of ``cone_deg``; a cone
  reads the minimum range over its rays that return an echo; a ray meeting a
  surface at more than ``max_incidence_deg`` from its normal is reflected away
  (specular miss), and a cone without an echo reads the maximum range;
- **odometry**: forward speed and turn rate (m/s, rad/s) with Gaussian noise;
- **landmarks**: the class of a labelled place, once each time the robot
  enters the place's radius (scripted manual input).

Steps are ``(t, {modality: sample}, pose)`` exactly as
:func:`dtem.tools.publish.log_steps` yields them (float32 samples), so they feed
learners in process (:func:`dtem.core.fusion.run_fused`) or a mesh through
:class:`dtem.mesh.feeder.Feeder` (``dtem sim --publish``). Modality names:
``laser``, ``laser_left``, ``laser_right``, ``NAME=START:STOP`` (beams of the
laser), ``sonar``, ``odometry``, ``landmarks``.

World files (``tools/worlds/*.txt``)
------------------------------------
::

    # a comment
    name office            # optional, default: the file's stem
    scale 0.5              # metres per cell
    route A B C A D        # places to visit in order (at least two)
    landmark A kitchen     # optional: place A is the landmark "kitchen"
    map                    # the grid follows, one row a line, top row = north
    ##########
    #A..#...B#
    #...g..o.#
    ##########

Cells: ``#`` wall (seen by laser and sonar), ``g`` glass (sonar only: the
laser passes through), ``o`` thin poles (laser only: too thin for a sonar
echo), ``.`` or a space free, ``A``-``Z`` a named free place. Outside the grid
is wall. ``x`` grows to the east (columns), ``y`` to the north (rows).

Everything is a pure function of the world, the configuration and the seed:
one random generator per sensor (spawned from the seed), so changing one
sensor's noise leaves the route and the other sensors unchanged.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dtem.core.errors import DtemError
from dtem.core.types import Pose

__all__ = [
    "FREE",
    "GLASS",
    "POLE",
    "WALL",
    "SimConfig",
    "SimRun",
    "World",
    "WorldError",
    "builtin_worlds",
    "cast_rays",
    "laser_sees",
    "load_world",
    "parse_world",
    "register",
    "simulate",
    "sonar_sees",
]

FREE, WALL, GLASS, POLE = 0, 1, 2, 3
_CELLS = {"#": WALL, "g": GLASS, "o": POLE, ".": FREE, " ": FREE}

Step = tuple[float, dict[str, np.ndarray], Pose | None]


class WorldError(DtemError, ValueError):  # type: ignore[misc, unused-ignore]
    """A world file or name cannot be understood."""


# -- worlds ------------------------------------------------------------------------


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
    """Read a world from the text format in the module docstring.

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


# -- the route ---------------------------------------------------------------------


def _clearance(free: np.ndarray, cells: int) -> np.ndarray:
    """Free cells at least ``cells`` cells (Chebyshev) from any non-free cell."""
    ok = free.copy()
    for _ in range(cells):
        pad = np.pad(ok, 1, constant_values=False)
        shrunk = ok.copy()
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                shrunk &= pad[1 + di : 1 + di + ok.shape[0], 1 + dj : 1 + dj + ok.shape[1]]
        ok = shrunk
    return ok


def _shortest(
    passable: np.ndarray, cost: np.ndarray, a: tuple[int, int], b: tuple[int, int]
) -> list[tuple[int, int]]:
    """Dijkstra on the 8-connected grid (deterministic tie order)."""
    rows, cols = passable.shape
    dist = np.full(passable.shape, np.inf)
    prev: dict[tuple[int, int], tuple[int, int]] = {}
    dist[a] = 0.0
    heap: list[tuple[float, int, int]] = [(0.0, a[0], a[1])]
    steps = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]
    while heap:
        d, i, j = heapq.heappop(heap)
        if (i, j) == b:
            break
        if d > dist[i, j]:
            continue
        for di, dj in steps:
            ni, nj = i + di, j + dj
            if not (0 <= ni < rows and 0 <= nj < cols) or not passable[ni, nj]:
                continue
            if di and dj and not (passable[i, nj] and passable[ni, j]):
                continue  # no corner cutting
            nd = d + math.hypot(di, dj) * cost[ni, nj]
            if nd < dist[ni, nj]:
                dist[ni, nj] = nd
                prev[(ni, nj)] = (i, j)
                heapq.heappush(heap, (nd, ni, nj))
    if not math.isfinite(dist[b]):
        raise WorldError(f"no path from cell {a} to cell {b}")
    path = [b]
    while path[-1] != a:
        path.append(prev[path[-1]])
    return path[::-1]


def _route_polyline(world: World, clearance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre path through the route, ``(k, 2)`` metres, and the leg of each point."""
    free = world.grid == FREE
    # prefer the middle of corridors: the cost falls with the distance to obstacles
    # (``depth``: 1 next to an obstacle, 2 one cell further, ...)
    depth = np.zeros(free.shape)
    layer = free.copy()
    for _ in range(max(1, round(clearance_m / world.scale)) + 2):
        depth += layer
        layer = _clearance(layer, 1)
    cost = 1.0 + 4.0 * np.exp(-(depth - 1.0))
    route = list(world.route)
    if route[-1] != route[0]:  # drive back to the start: laps join without a jump
        route.append(route[0])
    pts: list[tuple[int, int]] = []
    legs: list[int] = []
    for k in range(len(route) - 1):
        a, b = _place_cell(world, route[k]), _place_cell(world, route[k + 1])
        seg = _shortest(free, cost, a, b)
        if pts:
            seg = seg[1:]
        pts += seg
        legs += [k] * len(seg)
    xy = np.array([world.centre(i, j) for i, j in pts], dtype=np.float64)
    return xy, np.array(legs, dtype=np.int64)


def _place_cell(world: World, place: str) -> tuple[int, int]:
    x, y = world.places[place]
    r, c = world.cell(np.array([x]), np.array([y]))
    return int(r[0]), int(c[0])


def _smooth(xy: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or xy.shape[0] < 3:
        return xy
    pad = window // 2
    ext = np.concatenate([np.repeat(xy[:1], pad, 0), xy, np.repeat(xy[-1:], pad, 0)])
    kernel = np.ones(window) / window
    return np.stack([np.convolve(ext[:, d], kernel, mode="valid") for d in range(2)], axis=1)[
        : xy.shape[0]
    ]


# -- sensors -----------------------------------------------------------------------


def cast_rays(
    world: World,
    opaque: np.ndarray,
    origins: np.ndarray,
    angles: np.ndarray,
    max_range: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Ranges along rays, vectorised; ``origins`` ``(p, 2)``, ``angles`` ``(p, n)``.

    Marches each ray in steps of a quarter cell (in blocks; a ray stops at its
    first hit). Returns ``(ranges, cos_incidence)``, both ``(p, n)``: the
    distance to the first opaque cell (``max_range`` where none) and the cosine
    of the angle between the ray and the normal of the cell face it entered by
    (0 with no hit).
    """
    step = world.scale / 4.0
    d_all = np.arange(step, max_range + step / 2, step)
    shape = angles.shape
    c = np.cos(angles).reshape(-1)
    s = np.sin(angles).reshape(-1)
    ox = np.broadcast_to(origins[:, 0, None], shape).reshape(-1)
    oy = np.broadcast_to(origins[:, 1, None], shape).reshape(-1)
    m = c.size
    ranges = np.full(m, float(max_range))
    cos_inc = np.zeros(m)
    rows, cols = opaque.shape
    active = np.arange(m)
    # previous cell of each ray: its origin's cell
    pr, pc = world.cell(ox, oy)
    block = 24  # march in blocks of samples; a ray stops at its first hit
    for lo in range(0, d_all.size, block):
        if active.size == 0:
            break
        d = d_all[lo : lo + block]
        ca, sa = c[active], s[active]
        row, col = world.cell(
            ox[active, None] + ca[:, None] * d, oy[active, None] + sa[:, None] * d
        )
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        hit = np.ones(row.shape, dtype=bool)
        hit[inside] = opaque[row[inside], col[inside]]
        got = hit.any(axis=1)
        first = np.argmax(hit, axis=1)
        idx = np.flatnonzero(got)
        if idx.size:
            k = first[idx]
            rays = active[idx]
            ranges[rays] = d[k] - step / 2
            r1, c1 = row[idx, k], col[idx, k]
            before = k > 0
            r0 = np.where(before, row[idx, np.maximum(k - 1, 0)], pr[active[idx]])
            c0 = np.where(before, col[idx, np.maximum(k - 1, 0)], pc[active[idx]])
            cos_inc[rays] = _incidence(
                world, opaque, ox[rays], oy[rays], ca[idx], sa[idx], d[k] - step, r0, c0, r1, c1
            )
        keep = ~got
        pr[active[keep]] = row[keep, -1]
        pc[active[keep]] = col[keep, -1]
        active = active[keep]
    return ranges.reshape(shape), cos_inc.reshape(shape)


def laser_sees(world: World) -> np.ndarray:
    """Cells that stop a laser beam: walls and poles (glass lets it through)."""
    result: np.ndarray = (world.grid == WALL) | (world.grid == POLE)
    return result


def sonar_sees(world: World) -> np.ndarray:
    """Cells that echo a sonar ping: walls and glass (poles are too thin)."""
    result: np.ndarray = (world.grid == WALL) | (world.grid == GLASS)
    return result


def _incidence(
    world: World,
    opaque: np.ndarray,
    ox: np.ndarray,
    oy: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    d_prev: np.ndarray,
    r0: np.ndarray,
    c0: np.ndarray,
    r1: np.ndarray,
    c1: np.ndarray,
) -> np.ndarray:
    """Cosine between each ray and the normal of the face by which it entered the
    hit cell ``(r1, c1)`` from the free cell ``(r0, c0)`` of its previous sample."""
    col_changed, row_changed = c1 != c0, r1 != r0
    out: np.ndarray = np.where(col_changed, np.abs(c), np.abs(s))
    both = np.flatnonzero(col_changed & row_changed)
    if both.size:
        sc = world.scale
        b = both
        xp = ox[b] + c[b] * np.maximum(d_prev[b], 0.0)
        yp = oy[b] + s[b] * np.maximum(d_prev[b], 0.0)
        xb = np.maximum(c0[b], c1[b]) * sc
        yb = (world.grid.shape[0] - np.maximum(r0[b], r1[b])) * sc
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = np.abs((xb - xp) / c[b])
            dy = np.abs((yb - yp) / s[b])
        col_first = dx < dy
        # the cell between: (r0, c1) if the column changed first, else (r1, c0)
        rows, cols = opaque.shape
        mr = np.where(col_first, r0[b], r1[b])
        mc = np.where(col_first, c1[b], c0[b])
        ok = (mr >= 0) & (mr < rows) & (mc >= 0) & (mc < cols)
        mid = np.ones(b.size, dtype=bool)
        mid[ok] = opaque[mr[ok], mc[ok]]
        # an opaque middle cell was entered by the first crossing, else by the second
        by_col = np.where(mid, col_first, ~col_first)
        out[b] = np.where(by_col, np.abs(c[b]), np.abs(s[b]))
    return out


@dataclass(frozen=True)
class SimConfig:
    """What the simulator does; every field has a default (see ``dtem sim --help``)."""

    duration: float = 600.0
    """Seconds to drive; the route is repeated as often as needed."""
    rate: float = 4.0
    """Samples per second (every sensor)."""
    speed: float = 0.6
    """Mean forward speed, m/s; each leg gets a factor in [1 - speed_spread, 1 + speed_spread]."""
    speed_spread: float = 0.35
    clearance: float = 0.75
    """Metres the route keeps from obstacles where the map allows."""
    beams: int = 180
    laser_range: float = 20.0
    laser_noise: float = 0.01
    """Standard deviation of the laser's range noise, m."""
    laser_dropout: float = 0.0
    """Probability that a beam reads the maximum range."""
    sonars: int = 16
    cone_deg: float = 25.0
    rays_per_cone: int = 7
    sonar_range: float = 6.0
    sonar_noise: float = 0.03
    """Standard deviation of the sonar's range noise, m (plus 1 % of the range)."""
    sonar_dropout: float = 0.02
    max_incidence_deg: float = 60.0
    odometry_noise: float = 0.02
    """Standard deviation of the odometry's speed (m/s) and turn rate (rad/s) noise."""
    landmark_radius: float = 1.5
    """A landmark input fires when the robot comes within this many metres of its place."""


@dataclass(frozen=True, eq=False)
class SimRun:
    """One simulated drive: per step ``t`` ``(n,)``, ``poses`` ``(n, 3)``, and the
    sensors' readings ``laser`` ``(n, beams)``, ``sonar`` ``(n, sonars)``,
    ``odometry`` ``(n, 2)``; ``landmarks`` ``int64`` ``(n,)`` is the landmark class
    entered at the step (-1 for none), ``landmark_labels`` names the classes."""

    world: World
    config: SimConfig
    seed: int
    t: np.ndarray
    poses: np.ndarray
    laser: np.ndarray
    sonar: np.ndarray
    odometry: np.ndarray
    landmarks: np.ndarray
    landmark_labels: tuple[str, ...]
    laser_angles: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def steps(self, modalities: Sequence[str] = ("laser",)) -> Iterator[Step]:
        """``(t, {modality: float32 sample}, pose)`` per step, as ``log_steps``.

        ``landmarks`` has a sample (``[class]``) only at the steps where the robot
        enters a landmark's radius.
        """
        from dtem.tools.publish import splitter

        laser_parts = []
        other = []
        for spec in modalities:
            name = spec.partition("=")[0]
            if name in ("sonar", "odometry", "landmarks"):
                other.append(name)
            else:
                laser_parts.append(splitter(spec))
        for i in range(len(self)):
            samples: dict[str, np.ndarray] = {}
            for name, f in laser_parts:
                samples[name] = np.ascontiguousarray(f(self.laser[i]), dtype=np.float32)
            for name in other:
                if name == "sonar":
                    samples[name] = self.sonar[i].astype(np.float32)
                elif name == "odometry":
                    samples[name] = self.odometry[i].astype(np.float32)
                elif self.landmarks[i] >= 0:
                    samples[name] = np.array([self.landmarks[i]], dtype=np.float32)
            p = self.poses[i]
            yield float(self.t[i]), samples, (float(p[0]), float(p[1]), float(p[2]))

    def scans(self) -> list[Any]:
        """The laser readings as :class:`dtem.tools.logs.Scan` objects (with the true
        poses), for :mod:`dtem.tools.evaluate`'s ground truth and baselines."""
        from dtem.tools.logs import Scan

        a0, a1 = float(self.laser_angles[0]), float(self.laser_angles[-1])
        return [
            Scan(
                t=float(self.t[i]),
                ranges=self.laser[i].astype(np.float64),
                pose=(float(p[0]), float(p[1]), float(p[2])),
                max_range=self.config.laser_range,
                index=i,
                angle_min=a0,
                angle_max=a1,
            )
            for i, p in enumerate(self.poses)
        ]

    def save(self, path: str | Path) -> None:
        """Write every array and the configuration to an ``.npz`` file."""
        meta = {
            "world": self.world.name,
            "seed": self.seed,
            "config": self.config.__dict__,
            "landmark_labels": list(self.landmark_labels),
        }
        np.savez_compressed(
            path,
            t=self.t,
            poses=self.poses,
            laser=self.laser,
            sonar=self.sonar,
            odometry=self.odometry,
            landmarks=self.landmarks,
            laser_angles=self.laser_angles,
            meta=np.array(json.dumps(meta)),
        )


def _trajectory(
    world: World, cfg: SimConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``(n, 3)`` and true ``(speed, turn rate)`` ``(n, 2)`` at the sample times."""
    xy, legs = _route_polyline(world, cfg.clearance)
    xy = _smooth(xy, max(1, round(1.5 / world.scale)) | 1)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-9])
    xy, legs = xy[keep], legs[keep]
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    heading = np.unwrap(np.arctan2(*np.gradient(xy, axis=0)[:, ::-1].T))
    n_legs = int(legs.max()) + 1
    dt = 1.0 / cfg.rate
    n = round(cfg.duration * cfg.rate)
    # speed: a factor per leg (and per lap), a slow wave, slower in turns
    poses = np.zeros((n, 3))
    s, lap = 0.0, 0
    factors = 1.0 + cfg.speed_spread * rng.uniform(-1.0, 1.0, size=(1 + n, n_legs))
    phase = rng.uniform(0, 2 * np.pi)
    curvature = np.abs(np.gradient(heading, arc, edge_order=1)) if arc[-1] > 0 else heading * 0
    for i in range(n):
        k = int(np.searchsorted(arc, s, side="right") - 1)
        k = min(max(k, 0), arc.shape[0] - 1)
        x = np.interp(s, arc, xy[:, 0])
        y = np.interp(s, arc, xy[:, 1])
        th = np.interp(s, arc, heading)
        poses[i] = (x, y, th)
        v = cfg.speed * factors[lap, legs[k]] * (1.0 + 0.15 * math.sin(phase + 0.05 * i))
        v = min(v, 0.8 / max(float(curvature[k]), 1e-6))  # at most 0.8 rad/s in turns
        s += max(v, 0.05) * dt
        if s >= arc[-1]:  # drive the route again, from its first place
            s -= arc[-1]
            lap += 1
    poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    d = np.diff(poses[:, :2], axis=0)
    dth = np.diff(np.unwrap(poses[:, 2]))
    back = np.hypot(d[:, 0], d[:, 1]) / dt
    # a jump back to the route's start (a new lap) is not driven: repeat the speed
    jump = back > 5 * cfg.speed * (1 + cfg.speed_spread)
    back[jump] = 0.0
    dth[jump] = 0.0
    motion = np.zeros((n, 2))
    motion[1:, 0] = back
    motion[1:, 1] = dth / dt
    return poses, motion


def simulate(
    world: World | str | Path, config: SimConfig | None = None, *, seed: int = 0
) -> SimRun:
    """Drive ``world`` (a :class:`World`, a built-in name or a file) with ``config``.

    Deterministic in ``(world, config, seed)``.
    """
    w = world if isinstance(world, World) else load_world(world)
    cfg = config or SimConfig()
    r_route, r_laser, r_sonar, r_odom = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)
    )
    poses, motion = _trajectory(w, cfg, r_route)
    n = poses.shape[0]
    t = np.round(np.arange(n) / cfg.rate, 6)

    # laser: walls and poles
    laser_angles = np.linspace(-np.pi / 2, np.pi / 2, cfg.beams)
    laser_opaque = laser_sees(w)
    laser = np.empty((n, cfg.beams))
    chunk = 128
    for a in range(0, n, chunk):
        p = poses[a : a + chunk]
        r, _ = cast_rays(w, laser_opaque, p[:, :2], p[:, 2:3] + laser_angles, cfg.laser_range)
        laser[a : a + chunk] = r
    laser += r_laser.normal(0.0, cfg.laser_noise, size=laser.shape) if cfg.laser_noise else 0.0
    if cfg.laser_dropout:
        laser[r_laser.random(laser.shape) < cfg.laser_dropout] = cfg.laser_range
    np.clip(laser, 0.0, cfg.laser_range, out=laser)

    # sonar: walls and glass, specular misses, min over each cone
    centres = np.arange(cfg.sonars) * (2 * np.pi / cfg.sonars)
    spread = np.radians(cfg.cone_deg) * (np.linspace(-0.5, 0.5, cfg.rays_per_cone))
    sonar_angles = (centres[:, None] + spread[None, :]).reshape(-1)
    sonar_opaque = sonar_sees(w)
    cos_max = math.cos(math.radians(cfg.max_incidence_deg))
    sonar = np.empty((n, cfg.sonars))
    chunk = 128
    for a in range(0, n, chunk):
        p = poses[a : a + chunk]
        r, cos_inc = cast_rays(w, sonar_opaque, p[:, :2], p[:, 2:3] + sonar_angles, cfg.sonar_range)
        r = np.where(cos_inc >= cos_max, r, cfg.sonar_range)
        sonar[a : a + chunk] = r.reshape(p.shape[0], cfg.sonars, cfg.rays_per_cone).min(axis=2)
    noise = cfg.sonar_noise + 0.01 * sonar
    sonar += r_sonar.normal(0.0, 1.0, size=sonar.shape) * noise
    if cfg.sonar_dropout:
        sonar[r_sonar.random(sonar.shape) < cfg.sonar_dropout] = cfg.sonar_range
    np.clip(sonar, 0.0, cfg.sonar_range, out=sonar)

    odometry = motion + r_odom.normal(0.0, cfg.odometry_noise, size=motion.shape)

    # landmarks: entering a labelled place's radius
    labels = tuple(sorted(set(w.labels.values())))
    landmarks = np.full(n, -1, dtype=np.int64)
    for place, label in sorted(w.labels.items()):
        px, py = w.places[place]
        inside = np.hypot(poses[:, 0] - px, poses[:, 1] - py) <= cfg.landmark_radius
        enter = inside & ~np.concatenate([[False], inside[:-1]])
        landmarks[enter & (landmarks < 0)] = labels.index(label)
    return SimRun(
        world=w,
        config=cfg,
        seed=seed,
        t=t,
        poses=poses,
        laser=laser,
        sonar=sonar,
        odometry=odometry,
        landmarks=landmarks,
        landmark_labels=labels,
        laser_angles=laser_angles,
    )


# -- the command -------------------------------------------------------------------


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sim",
        help="simulate a robot in a 2D world (laser, sonar, odometry, landmarks)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--world",
        default="office",
        metavar="NAME|FILE",
        help="a built-in world (office, aliased, loop) or a world file (default office)",
    )
    p.add_argument("--list-worlds", action="store_true", help="name the built-in worlds")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration", type=float, default=600.0, help="seconds (default 600)")
    p.add_argument("--rate", type=float, default=4.0, help="samples per second (default 4)")
    p.add_argument("--laser-noise", type=float, default=0.01, metavar="M", help="range σ, m")
    p.add_argument("--laser-dropout", type=float, default=0.0, metavar="P", help="per beam")
    p.add_argument("--out", metavar="FILE.npz", help="write the run's arrays")
    p.add_argument(
        "--sim-modalities",
        default="laser,sonar,odometry",
        metavar="SPEC,...",
        help="modalities to feed: laser, laser_left, laser_right, NAME=START:STOP, sonar, "
        "odometry, landmarks (default laser,sonar,odometry)",
    )
    p.add_argument(
        "--publish", action="store_true", help="publish the steps to a mesh (lock-step feeder)"
    )
    g = p.add_argument_group("publishing to a mesh (--publish)")
    g.add_argument("--mesh", help="mesh name to publish to")
    g.add_argument(
        "--rate-factor",
        type=float,
        default=None,
        metavar="R",
        help="pace at R times the simulated clock (default: as fast as the mesh takes it)",
    )
    g.add_argument("--no-sync", action="store_true", help="windowed instead of lock-step")
    from dtem.mesh.session import add_zenoh_args

    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.list_worlds:
        for name in builtin_worlds():
            print(name)
        return 0
    cfg = SimConfig(
        duration=args.duration,
        rate=args.rate,
        laser_noise=args.laser_noise,
        laser_dropout=args.laser_dropout,
    )
    sim = simulate(args.world, cfg, seed=args.seed)
    mods = [m for m in args.sim_modalities.split(",") if m]
    if args.out:
        sim.save(args.out)
    if args.publish:
        if not args.mesh:
            raise WorldError("--publish needs --mesh")
        from tqdm import tqdm

        from dtem.mesh.feeder import Feeder
        from dtem.mesh.session import open_session, options_from_args
        from dtem.mesh.transport import ZenohTransport

        names = [m.partition("=")[0] for m in mods]
        tp = ZenohTransport(open_session(options_from_args(args)))
        try:
            feeder = Feeder(tp, args.mesh, names, sync=not args.no_sync, rate=args.rate_factor)
            try:
                feeder.wait_ready()
                with tqdm(total=len(sim), unit="step", file=sys.stderr, desc=args.mesh) as bar:
                    feeder.feed(sim.steps(mods), progress=bar.update)
            finally:
                feeder.close()
        finally:
            tp.close()
    dist = float(np.hypot(*np.diff(sim.poses[:, :2], axis=0).T).sum())
    print(
        json.dumps(
            {
                "world": sim.world.name,
                "seed": sim.seed,
                "steps": len(sim),
                "duration_s": float(sim.t[-1]) if len(sim) else 0.0,
                "path_m": round(dist, 1),
                "landmark_inputs": int((sim.landmarks >= 0).sum()),
                "out": args.out,
                "published": bool(args.publish),
            }
        )
    )
    return 0
