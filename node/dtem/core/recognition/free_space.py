"""Free-space consistency: structure one scan holds where the other saw through.

A scan says two things: where its beams ended (structure) and that the space
before each end is empty. Inliers only use the first. A wrong alignment can
lay many points on some wall of another place and still put structure of
one scan where the other's beams passed freely: a wall across an open
corridor, a room where the other saw a doorway. Counted from both sides, over
the thinned points (decimetres of structure, like the evidence), these
*conflicts* are subtracted from a match's evidence (docs/algorithm.md,
change 9). A right alignment has few: a person walking by, a door moved.

A beam's *horizon* is how far it saw free: its range, the modality's
``max_range`` for no return, nothing for an invalid reading. It is the
smallest of the beam and its two neighbours, so a point just beside a depth
edge is not taken for seen through.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .._jit import kernel

__all__ = ["conflicts", "horizon", "seen_through"]

F64 = NDArray[np.float64]


def horizon(ranges: F64, max_range: float) -> F64:
    """How far each beam of ``ranges`` ``(n,)`` saw free (see the module docstring)."""
    r = np.asarray(ranges, dtype=np.float64)
    free = np.where(np.isfinite(r) & (r > 0.0), np.minimum(r, max_range), 0.0)
    if free.size >= 3:
        free[1:-1] = np.minimum(np.minimum(free[:-2], free[1:-1]), free[2:])
    return np.ascontiguousarray(free)


@kernel
def seen_through(
    points: F64, horizon: F64, angle_min: float, angle_max: float,
    x: float, y: float, th: float, margin: float,
) -> int:  # fmt: skip
    """Of ``points`` ``(k, 2)`` in frame A, how many a scan at pose ``(x, y,
    th)`` in A's frame, with beam ``horizon`` ``(n,)`` from ``angle_min`` to
    ``angle_max``, saw through by more than ``margin`` metres (points outside
    its field of view, or on its first or last beam, are not counted)."""
    n = horizon.shape[0]
    if n < 3:
        return 0
    step = (angle_max - angle_min) / (n - 1)
    c, s = math.cos(th), math.sin(th)
    count = 0
    for i in range(points.shape[0]):
        ex, ey = points[i, 0] - x, points[i, 1] - y
        px, py = c * ex + s * ey, -s * ex + c * ey  # into the other scan's frame
        b = math.floor((math.atan2(py, px) - angle_min) / step + 0.5)
        if b < 1 or b >= n - 1:
            continue
        if math.sqrt(px * px + py * py) < horizon[b] - margin:
            count += 1
    return count


def conflicts(
    query: F64, query_horizon: F64, target: F64, target_horizon: F64,
    pose: tuple[float, float, float], angle_min: float, angle_max: float, margin: float,
) -> int:  # fmt: skip
    """Conflicts of a match from both sides: ``target`` points (its frame)
    the query, at ``pose`` ``(dx, dy, dθ)`` in the target's frame, saw
    through, plus ``query`` points (its frame) the target saw through. Both
    scans share the beam geometry ``angle_min`` … ``angle_max``."""
    dx, dy, th = pose
    c, s = math.cos(th), math.sin(th)
    back = (-(c * dx + s * dy), s * dx - c * dy, -th)  # the target's pose in the query's frame
    return int(
        seen_through(target, query_horizon, angle_min, angle_max, dx, dy, th, margin)
        + seen_through(query, target_horizon, angle_min, angle_max, *back, margin)
    )
