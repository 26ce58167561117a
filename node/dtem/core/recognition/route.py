"""Following a route driven before, by time alone (docs/algorithm.md, change 12).

After a place is confirmed, the robot often drives on along the route of that
earlier visit, but a metre or two aside, where one 180° scan shares too
little with the old one for the matcher to confirm anything. The old visit's
receptors were made in the order it drove, each with its creation time, so
the place the robot should be at now is the old receptor made as long after
the confirmed one as the robot has driven since: the thesis' temporal
prediction, without the match. How sure that is fades with the time since the
last confirmation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["Anchor", "follow_route"]

FLOOR = 1e-3
"""A route answer less sure than this is left out: it would say nothing."""


class Anchor(NamedTuple):
    """The place confirmed last: local receptor id, the event's time, its confidence."""

    receptor: int
    t: float
    confidence: float


def follow_route(
    born: NDArray[np.float64], anchor: Anchor, t: float, min_age: float, weight: float,
    decay: float,
) -> tuple[int, float] | None:  # fmt: skip
    """Where the route followed from ``anchor`` leads at time ``t``.

    ``born`` holds each local receptor's creation time (NaN: unknown). Returns
    the receptor created nearest ``born[anchor] + (t - anchor.t)`` among those
    older than ``min_age`` at ``t`` (ties: the lower id) and its confidence
    ``anchor.confidence · weight · exp(−(t − anchor.t) / decay)``; None when
    there is none, the anchor's time is unknown, or that is below
    :data:`FLOOR`.
    """
    r, ta, ca = anchor
    if not 0 <= r < born.size or math.isnan(born[r]) or t < ta:
        return None
    confidence = ca * weight * math.exp(-(t - ta) / decay)
    if confidence < FLOOR:
        return None
    old = np.flatnonzero(born <= t - min_age)  # NaN compares false: unknown ages are skipped
    if old.size == 0:
        return None
    target = born[r] + (t - ta)
    best = int(old[np.argmin(np.abs(born[old] - target))])  # argmin: the first of ties
    return best, confidence
