"""Sensors: rays cast through the grid, and the cells a laser and a sonar see."""

from __future__ import annotations

import numpy as np

from .world import GLASS, POLE, WALL, World

__all__ = [
    "cast_rays",
    "laser_sees",
    "sonar_sees",
]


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
