"""A 2D scan matcher: point-to-line ICP from a correlative search, or from guesses.

Geometric verification of a place hypothesis (docs/algorithm.md, change 6):
the current scan (the *query*) is aligned to the keyframe of a candidate
receptor (the *target*), and the match is scored by the number of query
points that lie on the target's structure after alignment. The query is
thinned to about one point per ``spacing`` metres first, so the score is
roughly *metres of matched structure*: a share of inliers would let a scan
taken a metre from a wall fit anywhere (ALGORITHM §9).

Nearest target points are found through a uniform grid over the target
(cells of the gate's size, built per call in O(points)); each iteration
solves the linearised point-to-line least squares (3×3) with the target's
normals from neighbouring beams, and rejects pairs beyond a gate that
shrinks from ``gate`` to ``inlier`` metres. ICP starts from the pose
with most inliers within ``window`` metres and ``window_heading`` radians
(:mod:`.search`, docs/algorithm.md change 15); with ``window`` 0 from the
best of several guesses instead (headings × shifts, each run a few
iterations), as the cascade's quick first stage does. The match also says how
evenly its inliers fix the position (:attr:`Match.isotropy`): a corridor's
two walls align a scan anywhere along it. Pure and deterministic.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._jit import kernel
from .search import InlierGrid, best_pose, inlier_grid

__all__ = [
    "Match",
    "MatcherSettings",
    "Query",
    "Target",
    "match_prepared",
    "match_scans",
    "prepare_query",
    "prepare_target",
    "scan_points",
    "thin_points",
]

F64 = NDArray[np.float64]


class MatcherSettings(NamedTuple):
    """How hard the matcher tries, and what counts as matched structure."""

    window: float = 3.0
    """ICP starts from the pose with most inliers with the query moved up to
    this far (m, along each axis) and turned up to ``window_heading``; 0: from
    the guesses below instead. These defaults are the recognizer's
    (``RecognitionParams``, docs/algorithm.md changes 13 and 15)."""
    window_heading: float = 0.8
    heading_step: float = 0.05
    """The search's headings (rad); its translations step by ``spacing``."""
    headings: tuple[float, ...] = (0.0, -0.35, 0.35, -0.7, 0.7)
    """Initial heading guesses (radians), where ``window`` is 0."""
    shifts: tuple[float, ...] = (0.0, -1.5, 1.5)
    """Initial forward shifts (m), each with every heading: a place revisited a
    few metres further along a corridor is beyond the gate from zero."""
    sideways: tuple[float, ...] = (-1.5, 1.5)
    """Initial sideways shifts (m, left positive), each with every heading: a
    route driven again a metre or two aside."""
    gate: float = 1.0
    """Largest point-to-point distance (m) a pair may have in the first iteration."""
    cell: float = 0.5
    """Cell (m) of the grid that finds a target's nearest point: most queries
    reach a few decimetres, and a cell of the gate's size would scan 9 m²."""
    inlier: float = 0.1
    """A query point within this distance (m) of the target after alignment is an inlier."""
    spacing: float = 0.1
    """The target is thinned to this spacing (m) to count its side of the overlap."""
    coarse_spacing: float = 0.5
    """The search, or the guesses' coarse iterations, run on the query thinned
    to this (m): they are where the time goes. For the guesses (30 of them,
    docs/algorithm.md change 13) 0.5 m cost about a quarter less than 0.3 m
    and scored the same; the search at 0.5 m half what it costs at 0.2 m,
    within 0.002 AUC-PR (change 15)."""
    coarse_iterations: int = 4
    iterations: int = 12
    refine_from: float = 0.0
    """The best guess is refined only if at least this share of the sparse
    query are inliers after the coarse stage."""


class Match(NamedTuple):
    """One verification: the score and the query's pose in the target's frame."""

    inliers: int
    """Query points (thinned) within ``inlier`` of the target after alignment."""
    points: int
    """Query points (thinned) tried."""
    overlap: int
    """Target points (thinned the same way) within ``inlier`` of the aligned
    query: the match seen from the other side."""
    dx: float
    dy: float
    dtheta: float
    isotropy: float = 1.0
    """How evenly the matched structure fixes the position: the smaller over
    the larger eigenvalue of ``Σ n nᵀ`` over the inliers' normals ``n`` (of
    the thinned query, where beam noise has averaged out). Near 0 along a
    bare corridor (its walls fix nothing along it), 1 where structure faces
    every way."""


def scan_points(ranges: F64, angle_min: float, angle_max: float, max_range: float) -> F64:
    """Beam endpoints ``(k, 2)`` (x forward, y left) of the valid ranges
    (``0 < r < max_range``; a range at the maximum is no return)."""
    n = ranges.shape[0]
    angles = np.linspace(angle_min, angle_max, n) if n > 1 else np.array([angle_min])
    ok = (ranges > 0.0) & (ranges < max_range) & np.isfinite(ranges)
    r, a = ranges[ok], angles[ok]
    return np.ascontiguousarray(np.stack((r * np.cos(a), r * np.sin(a)), axis=1))


@kernel
def thin_points(points: F64, spacing: float) -> F64:
    """Keep a point when it is at least ``spacing`` from the last kept one
    (points in beam order): about one point per ``spacing`` metres of structure."""
    n = points.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    lx, ly = math.inf, math.inf
    s2 = spacing * spacing
    for i in range(n):
        dx, dy = points[i, 0] - lx, points[i, 1] - ly
        if dx * dx + dy * dy >= s2:
            keep[i] = True
            lx, ly = points[i, 0], points[i, 1]
    return points[keep].copy()


@kernel
def _normals(points: F64, link: float) -> F64:
    """Unit normals ``(m, 2)`` from each point's beam neighbours within
    ``link`` metres; (0, 0) for an isolated point (it then pairs point-to-point)."""
    m = points.shape[0]
    out = np.zeros((m, 2))
    l2 = link * link
    for i in range(m):
        a = i - 1 if i > 0 else i
        b = i + 1 if i + 1 < m else i
        ax, ay = points[a, 0], points[a, 1]
        bx, by = points[b, 0], points[b, 1]
        if (points[i, 0] - ax) ** 2 + (points[i, 1] - ay) ** 2 > l2:
            ax, ay = points[i, 0], points[i, 1]
        if (points[i, 0] - bx) ** 2 + (points[i, 1] - by) ** 2 > l2:
            bx, by = points[i, 0], points[i, 1]
        tx, ty = bx - ax, by - ay
        norm = math.sqrt(tx * tx + ty * ty)
        if norm > 1e-9:
            out[i, 0], out[i, 1] = -ty / norm, tx / norm
    return out


@kernel
def _grid(points: F64, cell: float) -> tuple[F64, NDArray[np.int64], NDArray[np.int64], int, int]:
    """A uniform grid over ``points``: origin, the cell of each sorted point,
    and the start of each cell's run in the sorted order."""
    m = points.shape[0]
    x0, y0 = points[:, 0].min() - cell, points[:, 1].min() - cell
    nx = int((points[:, 0].max() - x0) / cell) + 2
    ny = int((points[:, 1].max() - y0) / cell) + 2
    ids = np.empty(m, dtype=np.int64)
    for i in range(m):
        ids[i] = int((points[i, 1] - y0) / cell) * nx + int((points[i, 0] - x0) / cell)
    order = np.argsort(ids, kind="mergesort")
    start = np.full(nx * ny + 1, m, dtype=np.int64)
    for j in range(m - 1, -1, -1):
        start[ids[order[j]]] = j
    for c in range(nx * ny - 1, -1, -1):  # empty cells start where the next one does
        if start[c] > start[c + 1]:
            start[c] = start[c + 1]
    origin = np.array([x0, y0])
    return origin, order, start, nx, ny


@kernel
def _nearest(
    px: float, py: float, points: F64, origin: F64, order: NDArray[np.int64],
    start: NDArray[np.int64], nx: int, ny: int, cell: float, reach: float,
) -> tuple[int, float]:  # fmt: skip
    """The target point nearest to ``(px, py)`` within ``reach``:
    ``(index, squared distance)``, index -1 if none."""
    cx = math.floor((px - origin[0]) / cell)
    cy = math.floor((py - origin[1]) / cell)
    best, best_d = -1, reach * reach
    k = math.ceil(reach / cell)  # rings of cells that reach covers
    for gy in range(max(cy - k, 0), min(cy + k + 1, ny)):
        for gx in range(max(cx - k, 0), min(cx + k + 1, nx)):
            c = gy * nx + gx
            for j in range(start[c], start[c + 1]):
                q = order[j]
                dx, dy = points[q, 0] - px, points[q, 1] - py
                d = dx * dx + dy * dy
                if d < best_d:
                    best, best_d = q, d
    return best, best_d


@kernel
def _icp(
    query: F64, target: F64, normals: F64, origin: F64, order: NDArray[np.int64],
    start: NDArray[np.int64], nx: int, ny: int, cell: float,
    x: float, y: float, th: float, gate: float, inlier: float, iterations: int,
) -> tuple[float, float, float]:  # fmt: skip
    """Point-to-line ICP from ``(x, y, th)``; returns the pose (:func:`_inliers` counts it)."""
    for it in range(iterations):
        # the gate shrinks geometrically from `gate` to twice `inlier`
        frac = it / max(iterations - 1, 1)
        reach = gate * (2.0 * inlier / gate) ** min(1.0, 2.0 * frac)
        c, s = math.cos(th), math.sin(th)
        h00 = h01 = h02 = h11 = h12 = h22 = 0.0
        g0 = g1 = g2 = 0.0
        pairs = 0
        for i in range(query.shape[0]):
            qx = c * query[i, 0] - s * query[i, 1] + x
            qy = s * query[i, 0] + c * query[i, 1] + y
            j, d2 = _nearest(qx, qy, target, origin, order, start, nx, ny, cell, reach)
            if j < 0:
                continue
            nxn, nyn = normals[j, 0], normals[j, 1]
            ex, ey = qx - target[j, 0], qy - target[j, 1]
            # Jacobian of a small rotation (about the target's origin) of the point
            jx2, jy2 = -qy, qx
            if nxn == 0.0 and nyn == 0.0:  # isolated target point: point-to-point
                h00 += 1.0
                h11 += 1.0
                h02 += jx2
                h12 += jy2
                h22 += jx2 * jx2 + jy2 * jy2
                g0 += ex
                g1 += ey
                g2 += jx2 * ex + jy2 * ey
            else:
                e = ex * nxn + ey * nyn
                a0, a1, a2 = nxn, nyn, jx2 * nxn + jy2 * nyn
                h00 += a0 * a0
                h01 += a0 * a1
                h02 += a0 * a2
                h11 += a1 * a1
                h12 += a1 * a2
                h22 += a2 * a2
                g0 += a0 * e
                g1 += a1 * e
                g2 += a2 * e
            pairs += 1
        if pairs < 3:
            break
        # solve H d = -g (3×3, symmetric) by Cramer's rule, damped a little
        h00 += 1e-6
        h11 += 1e-6
        h22 += 1e-6
        det = (
            h00 * (h11 * h22 - h12 * h12)
            - h01 * (h01 * h22 - h12 * h02)
            + h02 * (h01 * h12 - h11 * h02)
        )
        if abs(det) < 1e-12:
            break
        b0, b1, b2 = -g0, -g1, -g2
        d0 = (
            b0 * (h11 * h22 - h12 * h12) - h01 * (b1 * h22 - h12 * b2) + h02 * (b1 * h12 - h11 * b2)
        ) / det
        d1 = (
            h00 * (b1 * h22 - h12 * b2) - b0 * (h01 * h22 - h12 * h02) + h02 * (h01 * b2 - b1 * h02)
        ) / det
        d2 = (
            h00 * (h11 * b2 - b1 * h12) - h01 * (h01 * b2 - b1 * h02) + b0 * (h01 * h12 - h11 * h02)
        ) / det
        # the update rotates about the origin of the target frame: compose it
        cd, sd = math.cos(d2), math.sin(d2)
        x, y = cd * x - sd * y + d0, sd * x + cd * y + d1
        th = th + d2
        if abs(d0) + abs(d1) < 1e-4 and abs(d2) < 1e-4 and frac >= 0.5:
            break
    return x, y, (th + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def _reverse_hits(
    query: F64, origin: F64, order: NDArray[np.int64], start: NDArray[np.int64], nx: int,
    ny: int, sparse_target: F64, x: float, y: float, th: float, inlier: float,
) -> int:  # fmt: skip
    """Points of ``sparse_target`` within ``inlier`` of the query moved by
    ``(x, y, th)``: each target point moved back into the query's frame and
    looked up in the query's own grid (cells of ``inlier``), made once a scan."""
    c, s = math.cos(th), math.sin(th)
    hits = 0
    for i in range(sparse_target.shape[0]):
        dx, dy = sparse_target[i, 0] - x, sparse_target[i, 1] - y
        j, _ = _nearest(
            c * dx + s * dy, -s * dx + c * dy, query, origin, order, start, nx, ny, inlier, inlier,
        )  # fmt: skip
        if j >= 0:
            hits += 1
    return hits


@kernel
def _inliers(
    query: F64, query_normals: F64, target: F64, origin: F64, order: NDArray[np.int64],
    start: NDArray[np.int64], nx: int, ny: int, cell: float, x: float, y: float, th: float,
    inlier: float,
) -> tuple[int, float]:  # fmt: skip
    """The query's inliers at ``(x, y, th)`` and their :attr:`Match.isotropy`
    (0 where ``query_normals`` is empty: the guesses' coarse stage needs only
    the count)."""
    c, s = math.cos(th), math.sin(th)
    hits = 0
    sxx = sxy = syy = 0.0
    for i in range(query.shape[0]):
        qx = c * query[i, 0] - s * query[i, 1] + x
        qy = s * query[i, 0] + c * query[i, 1] + y
        j, _ = _nearest(qx, qy, target, origin, order, start, nx, ny, cell, inlier)
        if j < 0:
            continue
        hits += 1
        if query_normals.shape[0] == 0:
            continue
        nxn, nyn = query_normals[i, 0], query_normals[i, 1]
        if nxn == 0.0 and nyn == 0.0:  # an isolated point holds every direction
            sxx += 0.5
            syy += 0.5
        else:  # a rotation leaves the eigenvalues as they are: the query's frame will do
            sxx += nxn * nxn
            sxy += nxn * nyn
            syy += nyn * nyn
    # the eigenvalues of [[sxx, sxy], [sxy, syy]]: smaller over larger
    mean, half = 0.5 * (sxx + syy), math.sqrt(0.25 * (sxx - syy) ** 2 + sxy * sxy)
    return hits, (mean - half) / (mean + half) if mean > 0.0 else 0.0


@kernel
def _match(
    query: F64, sparse: F64, target: F64, normals: F64, origin: F64, order: NDArray[np.int64],
    start: NDArray[np.int64], nx: int, ny: int, cell: float, headings: F64, shifts: F64,
    sideways: F64, gate: float, inlier: float, coarse: int, iterations: int, refine_from: float,
) -> tuple[float, float, float]:  # fmt: skip
    """The guesses run ``coarse`` iterations on the ``sparse`` query; the one
    with most inliers there is refined on the whole query if they are at
    least ``refine_from`` of its points (most candidates are wrong: this is
    where the time goes). Returns the refined pose."""
    none = np.zeros((0, 2))
    best_h, best_x, best_y, best_t = -1, 0.0, 0.0, 0.0
    qcx, qcy = sparse[:, 0].mean(), sparse[:, 1].mean()
    tcx, tcy = target[:, 0].mean(), target[:, 1].mean()
    nf, ns = shifts.shape[0], sideways.shape[0]
    for f in range(nf + ns + 1):
        for g in range(headings.shape[0]):
            th0 = headings[g]
            c, s = math.cos(th0), math.sin(th0)
            if f < nf:  # a forward shift
                x0, y0 = shifts[f] * c, shifts[f] * s
            elif f < nf + ns:  # a sideways shift
                x0, y0 = -sideways[f - nf] * s, sideways[f - nf] * c
            else:  # the centroids on each other: the scans' structure overlaid
                x0, y0 = tcx - (c * qcx - s * qcy), tcy - (s * qcx + c * qcy)
            x, y, th = _icp(
                sparse, target, normals, origin, order, start, nx, ny, cell,
                x0, y0, th0, gate, inlier, coarse,
            )  # fmt: skip
            hits, _ = _inliers(
                sparse, none, target, origin, order, start, nx, ny, cell, x, y, th, inlier
            )  # fmt: skip
            if hits > best_h:
                best_h, best_x, best_y, best_t = hits, x, y, th

    if best_h < refine_from * sparse.shape[0]:
        iterations = 0  # no guess came close: counted where it ended, not refined
    return _icp(
        query, target, normals, origin, order, start, nx, ny, cell,
        best_x, best_y, best_t, 0.5 * gate, inlier, iterations,
    )  # fmt: skip


DEFAULT_SETTINGS = MatcherSettings()


class Query(NamedTuple):
    """A scan to align, thinned once for every candidate it is matched with."""

    points: F64
    """Thinned to ``spacing``: what is aligned and counted."""
    sparse: F64
    """Thinned to ``coarse_spacing``: what the guesses' coarse stage aligns."""
    normals: F64
    """Of ``points``: which way the matched structure faces."""
    origin: F64
    """The grid over ``points`` (cells of ``inlier``) that counts the match
    from the target's side: ``origin``, ``order``, ``start``, ``nx``, ``ny``
    as :class:`Target`'s."""
    order: NDArray[np.int64]
    start: NDArray[np.int64]
    nx: int
    ny: int


class Target(NamedTuple):
    """A keyframe made ready to be matched against: its points, their normals,
    the grid that finds the nearest of them and the search's grid of inlier
    cells (all derived, cacheable)."""

    points: F64
    thinned: F64
    """Thinned to ``spacing``: its side of the overlap."""
    normals: F64
    origin: F64
    order: NDArray[np.int64]
    start: NDArray[np.int64]
    nx: int
    ny: int
    inliers: InlierGrid | None
    """For the correlative search (None where ``window`` is 0): the cells
    within ``inlier`` of the thinned points, plus half a cell."""


def _points(a: F64) -> F64:
    p = np.ascontiguousarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError("query and target must be point arrays of shape (n, 2)")
    return p


def _link(settings: MatcherSettings) -> float:
    """Beam neighbours further apart than this (m) are not one surface."""
    return 4.0 * settings.inlier + 0.2


def prepare_query(points: F64, settings: MatcherSettings = DEFAULT_SETTINGS) -> Query:
    """``points`` ``(n, 2)``, already thinned to ``settings.spacing``."""
    q = _points(points)
    sparse, normals = thin_points(q, settings.coarse_spacing), _normals(q, _link(settings))
    if q.shape[0] == 0:  # no grid over nothing: never matched (match_prepared)
        none = np.zeros(1, dtype=np.int64)
        return Query(q, sparse, normals, np.zeros(2), none, none, 0, 0)
    return Query(q, sparse, normals, *_grid(q, settings.inlier))


def prepare_target(points: F64, settings: MatcherSettings = DEFAULT_SETTINGS) -> Target | None:
    """``points`` ``(m, 2)`` of a keyframe (all beams); None with fewer than 3."""
    t = _points(points)
    if t.shape[0] < 3:
        return None
    normals = _normals(t, _link(settings))
    origin, order, start, nx, ny = _grid(t, settings.cell)
    thinned = thin_points(t, settings.spacing)
    cells = None
    if settings.window > 0.0:
        cells = inlier_grid(thinned, settings.spacing, settings.inlier + 0.5 * settings.spacing)
    return Target(t, thinned, normals, origin, order, start, nx, ny, cells)


def match_prepared(
    query: Query, target: Target | None, settings: MatcherSettings = DEFAULT_SETTINGS
) -> Match:
    """:func:`match_scans` on prepared scans (their grids' cells are
    ``settings.cell`` and ``settings.inlier``: prepare both with the same
    settings, or settings that differ in the search and guesses only)."""
    q = query.points
    if q.shape[0] < 3 or target is None:
        return Match(0, int(q.shape[0]), 0, 0.0, 0.0, 0.0, 0.0)
    s, t = settings, target
    if s.window > 0.0 and t.inliers is not None and query.sparse.shape[0] > 0:
        _, x0, y0, th0 = best_pose(query.sparse, t.inliers, s.window, s.window_heading,
                                   s.heading_step)  # fmt: skip
        x, y, th = _icp(
            q, t.points, t.normals, t.origin, t.order, t.start, t.nx, t.ny, s.cell,
            x0, y0, th0, 0.5 * s.gate, s.inlier, s.iterations,
        )  # fmt: skip
    else:
        headings = np.asarray(s.headings, dtype=np.float64)
        shifts = np.asarray(s.shifts, dtype=np.float64)
        sideways = np.asarray(s.sideways, dtype=np.float64).reshape(-1)
        x, y, th = _match(
            q, query.sparse, t.points, t.normals, t.origin, t.order, t.start, t.nx, t.ny, s.cell,
            headings, shifts, sideways, s.gate, s.inlier, s.coarse_iterations, s.iterations,
            s.refine_from,
        )  # fmt: skip
    back = _reverse_hits(
        q, query.origin, query.order, query.start, query.nx, query.ny, t.thinned, x, y, th,
        s.inlier,
    )  # fmt: skip
    hits, iso = _inliers(
        q, query.normals, t.points, t.origin, t.order, t.start, t.nx, t.ny, s.cell, x, y, th,
        s.inlier,
    )  # fmt: skip
    return Match(int(hits), int(q.shape[0]), int(back), float(x), float(y), float(th), float(iso))


def match_scans(query: F64, target: F64, settings: MatcherSettings = DEFAULT_SETTINGS) -> Match:
    """Align ``query`` points ``(n, 2)`` (thinned) to ``target`` points ``(m, 2)``.

    Returns the inliers and the pose ``(dx, dy, dθ)`` of the query's frame in
    the target's frame: a target point ``p`` is seen by the query at
    ``R(dθ)ᵀ (p - (dx, dy))``. With fewer than 3 points on either side
    nothing is matched (0 inliers, zero offset).
    """
    return match_prepared(
        prepare_query(query, settings), prepare_target(target, settings), settings
    )
