"""The route: shortest paths between the places, smoothed, driven at varying speeds."""

from __future__ import annotations

import heapq
import math

import numpy as np

from .config import SimConfig
from .world import FREE, World, WorldError

__all__ = [
    "trajectory",
]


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


def trajectory(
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
