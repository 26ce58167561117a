"""Ground truth: where every scan of a log was (its poses, or lap phases without poses)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..logs import SONAR_RATE, Scan
from .convention import CLIP_RANGE, LAP_TOLERANCE, MAX_DISTANCE, MAX_HEADING, MIN_AGE
from .errors import EvaluationError

__all__ = [
    "GroundTruth",
    "find_laps",
    "ground_truth",
    "same_pose",
    "stack_ranges",
]


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.abs((angle + np.pi) % (2 * np.pi) - np.pi)


def same_pose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether poses ``a`` and ``b`` (broadcastable ``(..., 3)``) are at the same place."""
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    close = dx * dx + dy * dy <= MAX_DISTANCE * MAX_DISTANCE
    result: np.ndarray = close & (_wrap(a[..., 2] - b[..., 2]) <= MAX_HEADING)
    return result


def _same_phase(a: np.ndarray, b: np.ndarray, tolerance: float) -> np.ndarray:
    d = np.abs(a - b) % 1.0
    result: np.ndarray = np.minimum(d, 1.0 - d) <= tolerance
    return result


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Where every scan of a log was: poses ``(n, 3)``, or lap phases ``(n,)``.

    Exactly one of ``poses`` and ``phase`` is set. ``t`` (``(n,)``,
    non-decreasing) is the scans' clock; ``lap_starts`` (row indices) is set
    with ``phase``, and ``lap_tolerance`` is the fraction of a lap within which
    two phases are at the same place.
    """

    t: np.ndarray
    poses: np.ndarray | None = None
    phase: np.ndarray | None = None
    lap_starts: np.ndarray | None = None
    lap_tolerance: float = LAP_TOLERANCE

    @property
    def size(self) -> int:
        return int(self.t.shape[0])

    def older_end(self, idx: np.ndarray) -> np.ndarray:
        """For queries ``idx`` ``(q,)``: the scans older than 60 s are ``[0, end)``.

        Returns ``int64`` of shape ``(q,)``.
        """
        ends: np.ndarray = np.searchsorted(self.t, self.t[idx] - MIN_AGE, side="left")
        return ends.astype(np.int64)

    def same_place(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether scans ``i`` and ``j`` (broadcastable index arrays) are at the same place."""
        if self.poses is not None:
            return same_pose(self.poses[i], self.poses[j])
        assert self.phase is not None
        return _same_phase(self.phase[i], self.phase[j], self.lap_tolerance)

    def at_pose(self, i: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Whether scans ``i`` ``(q,)`` are at the same place as ``poses`` ``(q, 3)``."""
        if self.poses is None:
            raise EvaluationError("this log has no poses to compare answers' poses with")
        return same_pose(self.poses[i], poses)

    def is_revisit(self, idx: np.ndarray) -> np.ndarray:
        """Whether each query ``idx`` ``(q,)`` revisits a place; ``bool`` ``(q,)``."""
        idx = np.asarray(idx, dtype=np.int64)
        ends = self.older_end(idx)
        out = np.zeros(idx.shape[0], dtype=bool)
        block = max(1, 4_000_000 // max(self.size, 1))
        for lo in range(0, idx.shape[0], block):
            q = idx[lo : lo + block]
            e = ends[lo : lo + block]
            width = int(e.max(initial=0))
            if width == 0:
                continue
            cols = np.arange(width)
            hit = self.same_place(q[:, None], cols[None, :]) & (cols[None, :] < e[:, None])
            out[lo : lo + block] = hit.any(axis=1)
        return out


def find_laps(ranges: np.ndarray, rate: float) -> tuple[np.ndarray, int]:
    """Lap starts of a robot that drives the same round again and again.

    Parameters
    ----------
    ranges
        ``(n, b)`` readings in time order, ``rate`` rows per second.

    Returns
    -------
    (starts, period)
        ``starts``: ``int64`` ``(k,)`` row indices, ``starts[0] == 0``;
        ``period``: rows per lap. With fewer than three laps' worth of rows
        (or laps under 60 s) there is one lap and the period is ``n``.
        The method is in the package docstring.
    """
    x = np.minimum(np.asarray(ranges, dtype=np.float64), CLIP_RANGE)
    n = x.shape[0]
    lo = math.ceil(MIN_AGE * rate)
    hi = n // 3
    if hi < lo:
        return np.zeros(1, dtype=np.int64), n
    lags = np.arange(lo, hi + 1)
    misfit = np.array([np.abs(x[lag:] - x[:-lag]).mean() for lag in lags])
    period = int(lags[np.argmin(misfit)])
    starts = [0]
    reference = x[:period]
    while True:
        centre = starts[-1] + period
        first = max(starts[-1] + 1, int(centre - 0.2 * period))
        last = min(int(centre + 0.2 * period), n - period)
        if first > last:
            break
        err = [np.abs(x[c : c + period] - reference).mean() for c in range(first, last + 1)]
        starts.append(first + int(np.argmin(err)))
    return np.asarray(starts, dtype=np.int64), period


def _phases(n: int, starts: np.ndarray, period: int) -> np.ndarray:
    rows = np.arange(n)
    lap = np.searchsorted(starts, rows, side="right") - 1
    ends = np.append(starts[1:], starts[-1] + period)
    length = (ends - starts)[lap]
    result: np.ndarray = lap + (rows - starts[lap]) / length
    return result


def ground_truth(
    scans: Sequence[Scan], rate: float = SONAR_RATE, lap_tolerance: float = LAP_TOLERANCE
) -> GroundTruth:
    """The ground truth of a log: its poses, or its lap phases if it has no poses.

    Parameters
    ----------
    scans
        All scans of the log, in time order.
    rate
        Rows per second, used to find laps in a log without poses.
    lap_tolerance
        Fraction of a lap within which two scans of such a log are at the same place.

    Raises
    ------
    EvaluationError
        No scans, or some scans have a pose and others not.
    """
    if not scans:
        raise EvaluationError("no scans to evaluate on")
    t = np.array([s.t for s in scans], dtype=np.float64)
    if np.any(np.diff(t) < 0):
        raise EvaluationError("scan times must not decrease")
    with_pose = sum(s.pose is not None for s in scans)
    if with_pose == len(scans):
        poses = np.array([s.pose for s in scans], dtype=np.float64)
        return GroundTruth(t=t, poses=poses)
    if with_pose:
        raise EvaluationError(f"{with_pose} of {len(scans)} scans have a pose: all or none")
    starts, period = find_laps(stack_ranges(scans), rate)
    return GroundTruth(
        t=t,
        phase=_phases(len(scans), starts, period),
        lap_starts=starts,
        lap_tolerance=lap_tolerance,
    )


def stack_ranges(scans: Sequence[Scan]) -> np.ndarray:
    widths = {s.ranges.shape[0] for s in scans}
    if len(widths) != 1:
        raise EvaluationError(f"scans of different widths {sorted(widths)}: one sensor per log")
    return np.stack([s.ranges for s in scans]).astype(np.float64)
