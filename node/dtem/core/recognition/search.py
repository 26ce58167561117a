"""A correlative search for the scan matcher's start: the pose with most inliers.

ICP converges from a guess near the right alignment. A place revisited a
metre or three aside, turned, shares only part of its structure with the old
scan, and none of the matcher's fixed guesses may lie in ICP's reach
(docs/algorithm.md, change 15). This search scores every pose of a grid
(translations within ``window`` metres at ``resolution``, headings within
``headings`` radians at ``heading_step``) by the query points that land on
the target's structure, and returns the best, for ICP to refine.

Its result is the best of the whole lattice (within :data:`BUDGET`), its
work far less: branch and bound over translations (Olson, "Real-time
correlative scan matching", ICRA 2009; the scheme of Cartographer's fast
correlative matcher). The target's grid of inlier cells comes with a
pyramid: level ``h`` holds, at each cell, the maximum of level 0 over the
``2^h × 2^h`` cells from it, so a block of translations scored on level
``h`` bounds every translation in it from above, and blocks that cannot
beat the best leaf found are never opened. Pure and deterministic (of equal
counts, the pose nearest no motion is opened first).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import kernel

__all__ = ["InlierGrid", "best_pose", "inlier_grid"]

F64 = NDArray[np.float64]
LEVELS = 5
"""Pyramid levels above the grid: the search starts from blocks of 2^5 cells
(3.2 m at 0.1 m: a window of ±3 m is 2 × 2 blocks a heading)."""


class InlierGrid(NamedTuple):
    """Cells within reach of a target point, with their max pyramid."""

    pyramid: NDArray[np.uint8]
    """``(LEVELS + 1, ny, nx)``: level 0 the cells, level ``h`` their block maxima."""
    x0: float
    y0: float
    resolution: float


@kernel
def _pyramid(points: F64, resolution: float, reach: float, levels: int) -> tuple[
    NDArray[np.uint8], float, float
]:  # fmt: skip
    """Level 0: a cell is 1 if its centre lies within ``reach`` of a point;
    level ``h``: the maximum of level ``h - 1`` over the cell and its
    neighbours ``2^(h-1)`` cells on in x, y and both."""
    x0 = points[:, 0].min() - reach
    y0 = points[:, 1].min() - reach
    nx = int((points[:, 0].max() + reach - x0) / resolution) + 1
    ny = int((points[:, 1].max() + reach - y0) / resolution) + 1
    out = np.zeros((levels + 1, ny, nx), dtype=np.uint8)
    k = math.ceil(reach / resolution)
    r2 = reach * reach
    for i in range(points.shape[0]):
        fx, fy = (points[i, 0] - x0) / resolution, (points[i, 1] - y0) / resolution
        cx, cy = int(fx), int(fy)
        for yy in range(max(cy - k, 0), min(cy + k + 1, ny)):
            for xx in range(max(cx - k, 0), min(cx + k + 1, nx)):
                dx, dy = (xx + 0.5 - fx) * resolution, (yy + 0.5 - fy) * resolution
                if dx * dx + dy * dy <= r2:
                    out[0, yy, xx] = 1
    for h in range(1, levels + 1):
        half = 1 << (h - 1)
        for yy in range(ny):
            for xx in range(nx):
                m = out[h - 1, yy, xx]
                if xx + half < nx and out[h - 1, yy, xx + half] > m:
                    m = out[h - 1, yy, xx + half]
                if yy + half < ny:
                    if out[h - 1, yy + half, xx] > m:
                        m = out[h - 1, yy + half, xx]
                    if xx + half < nx and out[h - 1, yy + half, xx + half] > m:
                        m = out[h - 1, yy + half, xx + half]
                out[h, yy, xx] = m
    return out, x0, y0


MAX_CELLS = 1 << 21
"""A grid of more cells a level (a scan spanning more than some 145 m at 0.1 m)
is not built: the matcher falls back to its guesses rather than allocate
hundreds of megabytes for one keyframe."""


def inlier_grid(points: F64, resolution: float, reach: float) -> InlierGrid | None:
    """The grid of a target's points ``(m, 2)`` (``m ≥ 1``): cells whose centre
    is within ``reach`` metres of one; None beyond :data:`MAX_CELLS`."""
    span = points.max(axis=0) - points.min(axis=0) + 2.0 * reach
    if (
        not np.all(np.isfinite(span))
        or (span[0] / resolution + 2) * (span[1] / resolution + 2) > MAX_CELLS
    ):
        return None
    pyramid, x0, y0 = _pyramid(points, resolution, reach, LEVELS)
    return InlierGrid(pyramid, float(x0), float(y0), resolution)


@kernel
def _score(pyramid: NDArray[np.uint8], h: int, cx: NDArray[np.int64], cy: NDArray[np.int64],
           a: int, i: int, j: int) -> int:  # fmt: skip
    """Points of rotation ``a`` (cells ``cx[a]``, ``cy[a]``) on level ``h`` at translation
    cell ``(i, j)``. A block that starts left of (or below) the grid but
    reaches into it is bounded by the grid's first block: still from above."""
    ny, nx = pyramid.shape[1], pyramid.shape[2]
    size = 1 << h
    s = 0
    for k in range(cx.shape[1]):
        x, y = cx[a, k] + i, cy[a, k] + j
        if x < 0 < x + size:
            x = 0
        if y < 0 < y + size:
            y = 0
        if 0 <= x < nx and 0 <= y < ny:
            s += pyramid[h, y, x]
    return s


@kernel
def _children(
    pyramid: NDArray[np.uint8], h: int, cx: NDArray[np.int64], cy: NDArray[np.int64],
    a: int, i: int, j: int, n: int, best: int, ci: NDArray[np.int64], cj: NDArray[np.int64],
    cb: NDArray[np.int64],
) -> int:  # fmt: skip
    """The blocks of level ``h - 1`` that make block ``(i, j)`` of level ``h``
    (those within the window ``n``), scored into ``ci``, ``cj``, ``cb`` in
    :func:`_score`'s way, in one pass over the points: how many. None once it
    is clear that none can beat ``best`` (they would be pruned anyway)."""
    half, lv = 1 << (h - 1), h - 1
    ny, nx = pyramid.shape[1], pyramid.shape[2]
    right, up = i + half <= n, j + half <= n
    s00 = s01 = s10 = s11 = 0
    q = cx.shape[1]
    for k in range(q):
        x, y = cx[a, k] + i, cy[a, k] + j
        x1, y1 = x + half, y + half
        if x < 0 < x1:
            x = 0
        if y < 0 < y1:
            y = 0
        if x1 < 0 < x1 + half:
            x1 = 0
        if y1 < 0 < y1 + half:
            y1 = 0
        # written out, not a helper per cell: this loop is the search's time
        in_x, in_y = 0 <= x < nx, 0 <= y < ny
        in_x1, in_y1 = right and 0 <= x1 < nx, up and 0 <= y1 < ny
        if in_x and in_y:
            s00 += pyramid[lv, y, x]
        if in_x and in_y1:
            s01 += pyramid[lv, y1, x]
        if in_x1 and in_y:
            s10 += pyramid[lv, y, x1]
        if in_x1 and in_y1:
            s11 += pyramid[lv, y1, x1]
        if k & 7 == 7 and max(s00, s01, s10, s11) + q - 1 - k <= best:
            return 0
    m = 0
    for di, dj, score, inside in ((0, 0, s00, True), (0, 1, s01, up), (1, 0, s10, right),
                                  (1, 1, s11, right and up)):  # fmt: skip
        if inside:
            ci[m], cj[m], cb[m] = i + di * half, j + dj * half, score
            m += 1
    return m


BUDGET = 1500
"""Blocks opened at most in one search: beyond it the best leaf found so far
is the answer. On the shared logs no search that mattered needed more (1 500
and unlimited give the same answers; 600 lose a few), and it bounds the rare
long one: the mean search cost 13 % less."""
_NEAR = 1 << 20
"""Sort keys: a bound's weight over a block's distance from no motion."""


@kernel
def _distance(a: int, i: int, j: int, na: int, size: int) -> int:
    """How far a block of translations (from cell ``(i, j)``, ``size`` cells
    wide) at heading ``a`` lies from no motion: headings and cells, L1."""
    centre = size // 2
    return abs(a - na // 2) + abs(i + centre) + abs(j + centre)


@kernel
def _search(
    query: F64, pyramid: NDArray[np.uint8], x0: float, y0: float, resolution: float,
    window: float, headings: float, heading_step: float, budget: int,
) -> tuple[int, float, float, float]:  # fmt: skip
    levels = pyramid.shape[0] - 1
    n = math.ceil(window / resolution)
    na = 2 * math.floor(headings / heading_step + 1e-9) + 1
    q = query.shape[0]
    cxs = np.empty((na, q), dtype=np.int64)
    cys = np.empty((na, q), dtype=np.int64)
    for a in range(na):
        th = (a - na // 2) * heading_step
        c, s = math.cos(th), math.sin(th)
        for k in range(q):
            cxs[a, k] = math.floor((c * query[k, 0] - s * query[k, 1] - x0) / resolution)
            cys[a, k] = math.floor((s * query[k, 0] + c * query[k, 1] - y0) / resolution)
    # the roots: blocks of 2^levels translations for every heading, best last
    step = 1 << levels
    per = (2 * n) // step + 1
    roots = na * per * per
    cap = roots + 4 * (levels + 1)
    sa = np.empty(cap, dtype=np.int64)
    si = np.empty(cap, dtype=np.int64)
    sj = np.empty(cap, dtype=np.int64)
    sh = np.empty(cap, dtype=np.int64)
    sb = np.empty(cap, dtype=np.int64)
    r = 0
    for a in range(na):
        for bi in range(per):
            for bj in range(per):
                i, j = -n + bi * step, -n + bj * step
                sa[r], si[r], sj[r], sh[r] = a, i, j, levels
                sb[r] = _score(pyramid, levels, cxs, cys, a, i, j)
                r += 1
    # ascending: the best is popped first, and of equal bounds the one nearest no motion
    keys = np.empty(roots, dtype=np.int64)
    for p in range(roots):
        keys[p] = sb[p] * _NEAR - _distance(sa[p], si[p], sj[p], na, step)
    order = np.argsort(keys, kind="mergesort")
    for stack in (sa, si, sj, sh, sb):
        stack[:roots] = stack[:roots][order]
    top = roots
    best, ba, bi_, bj_ = -1, na // 2, 0, 0
    cb = np.empty(4, dtype=np.int64)
    ci = np.empty(4, dtype=np.int64)
    cj = np.empty(4, dtype=np.int64)
    ck = np.empty(4, dtype=np.int64)
    idx = np.empty(4, dtype=np.int64)
    opened = 0
    while top > 0 and (budget == 0 or opened < budget):
        top -= 1
        a, i, j, h, b = sa[top], si[top], sj[top], sh[top], sb[top]
        if b <= best:
            continue
        if h == 0:
            best, ba, bi_, bj_ = b, a, i, j
            continue
        # the four children, pushed worst first so the best is opened next
        opened += 1
        half = 1 << (h - 1)
        m = _children(pyramid, h, cxs, cys, a, i, j, n, best, ci, cj, cb)
        for x in range(m):  # sorted ascending by insertion (no allocation: it runs often)
            ck[x] = cb[x] * _NEAR - _distance(a, ci[x], cj[x], na, half)
            idx[x] = x
            y = x
            while y > 0 and ck[idx[y - 1]] > ck[idx[y]]:
                idx[y - 1], idx[y] = idx[y], idx[y - 1]
                y -= 1
        for z in range(m):
            x = idx[z]
            if cb[x] > best:
                sa[top], si[top], sj[top], sh[top], sb[top] = a, ci[x], cj[x], h - 1, cb[x]
                top += 1
    return best, bi_ * resolution, bj_ * resolution, (ba - na // 2) * heading_step


def best_pose(
    query: F64, grid: InlierGrid, window: float, headings: float, heading_step: float
) -> tuple[int, float, float, float]:
    """The pose ``(dx, dy, dθ)`` of ``query`` points ``(n, 2)`` in the grid's
    frame with most points on inlier cells, over translations within
    ``window`` (m, each axis) at the grid's resolution and headings within
    ``headings`` (rad) at ``heading_step``: ``(points, dx, dy, dθ)``."""
    return _search(
        query,
        grid.pyramid,
        grid.x0,
        grid.y0,
        grid.resolution,
        window,
        headings,
        heading_step,
        BUDGET,
    )
