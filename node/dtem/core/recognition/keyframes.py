"""Keyframes: the scan each receptor was created from, kept compact.

A keyframe is the raw ranges of the sample whose event created a receptor,
in float16 (about 1 cm at 10 m, 2 cm at 30 m: below the matcher's inlier
distance), with its creation time and an appearance descriptor. The beam
geometry is the modality's (:class:`~dtem.core.params.RecognitionParams`),
the same for every keyframe. Storage grows by doubling; at most
``max_keyframes`` are kept (later receptors then have none and are simply
not verified).

The appearance descriptor is the histogram of pairwise distances between
the scan's points (thinned to 0.2 m), a shape distribution that a rotation
of the robot does not change and a step of a metre changes little; as an
index over the keyframes it holds a right place more often than the range
quantiles the clustering uses (docs/algorithm.md, change 6).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .._jit import kernel
from .matcher import scan_points, thin_points

__all__ = ["DESCRIPTOR_BINS", "KeyframeStore", "descriptor"]

F64 = NDArray[np.float64]

DESCRIPTOR_BINS = 32
_DESCRIPTOR_RANGE = 16.0  # metres: longer point pairs share the last bin
_DESCRIPTOR_SPACING = 0.2


@kernel
def _pair_histogram(points: F64, bins: int, top: float) -> NDArray[np.float32]:
    out = np.zeros(bins, dtype=np.float64)
    n = points.shape[0]
    scale = bins / top
    for i in range(n):
        for j in range(i + 1, n):
            dx, dy = points[i, 0] - points[j, 0], points[i, 1] - points[j, 1]
            b = int(math.sqrt(dx * dx + dy * dy) * scale)
            out[min(b, bins - 1)] += 1.0
    total = out.sum()
    if total > 0.0:
        out /= total
    return out.astype(np.float32)


def descriptor(points: F64) -> NDArray[np.float32]:
    """The appearance descriptor ``(DESCRIPTOR_BINS,)`` float32 of scan points ``(k, 2)``."""
    thinned = thin_points(np.ascontiguousarray(points, dtype=np.float64), _DESCRIPTOR_SPACING)
    return _pair_histogram(thinned, DESCRIPTOR_BINS, _DESCRIPTOR_RANGE)


@kernel
def _nearest_descriptors(
    desc: NDArray[np.float32], n: int, times: F64, before: float, q: NDArray[np.float32],
    want: int,
) -> NDArray[np.int64]:  # fmt: skip
    """Rows ``< n`` with ``times < before`` at the smallest L1 distance to
    ``q``, nearest first (ties: lower row), at most ``want``."""
    best_d = np.full(want, np.inf)
    best_i = np.full(want, -1, dtype=np.int64)
    for i in range(n):
        if times[i] >= before:
            continue
        d = 0.0
        for j in range(q.shape[0]):
            d += abs(desc[i, j] - q[j])
        if d >= best_d[want - 1]:
            continue
        k = want - 1
        while k > 0 and best_d[k - 1] > d:
            best_d[k], best_i[k] = best_d[k - 1], best_i[k - 1]
            k -= 1
        best_d[k], best_i[k] = d, i
    m = 0
    while m < want and best_i[m] >= 0:
        m += 1
    return best_i[:m].copy()


class KeyframeStore:
    """Keyframes by local receptor id (dense ids; a receptor may have none).

    Parameters
    ----------
    beams
        Ranges per scan (the modality's sample length).
    capacity
        Most keyframes kept.
    """

    def __init__(self, beams: int, capacity: int) -> None:
        self.beams = beams
        self.capacity = capacity
        self.n = 0
        self.receptor = np.zeros(0, dtype=np.int64)  # row -> local receptor id
        self.t = np.zeros(0, dtype=np.float64)  # creation time
        self.ranges = np.zeros((0, beams), dtype=np.float16)
        self.desc = np.zeros((0, DESCRIPTOR_BINS), dtype=np.float32)
        self._row: dict[int, int] = {}  # local receptor id -> row

    def __len__(self) -> int:
        return self.n

    def row_of(self, receptor: int) -> int | None:
        return self._row.get(receptor)

    def add(self, receptor: int, t: float, ranges: F64, desc: NDArray[np.float32]) -> bool:
        """Keep the keyframe of a new receptor; False when the budget is spent."""
        if self.n >= self.capacity or ranges.shape[0] != self.beams:
            return False
        if self.n == self.receptor.shape[0]:
            self._grow(max(64, 2 * self.n))
        i = self.n
        self.receptor[i], self.t[i] = receptor, t
        self.ranges[i] = np.minimum(ranges, 65000.0)  # float16's largest is 65504
        self.desc[i] = desc
        self._row[receptor] = i
        self.n += 1
        return True

    def points(self, row: int, angle_min: float, angle_max: float, max_range: float) -> F64:
        return scan_points(self.ranges[row].astype(np.float64), angle_min, angle_max, max_range)

    def similar(self, desc: NDArray[np.float32], before: float, want: int) -> NDArray[np.int64]:
        """Rows of the ``want`` keyframes created before ``before`` nearest in appearance."""
        if want <= 0 or self.n == 0:
            return np.zeros(0, dtype=np.int64)
        rows: NDArray[np.int64] = _nearest_descriptors(
            self.desc, self.n, self.t, before, desc, want
        )
        return rows

    def _grow(self, cap: int) -> None:
        def grown(a: np.ndarray) -> np.ndarray:
            out = np.zeros((cap, *a.shape[1:]), dtype=a.dtype)
            out[: self.n] = a[: self.n]
            return out

        self.receptor, self.t = grown(self.receptor), grown(self.t)
        self.ranges, self.desc = grown(self.ranges), grown(self.desc)

    # snapshot support: the live rows only
    def arrays(self) -> dict[str, np.ndarray]:
        n = self.n
        return {
            "receptor": self.receptor[:n],
            "t": self.t[:n],
            "ranges": self.ranges[:n],
            "desc": self.desc[:n],
        }

    @classmethod
    def from_arrays(cls, beams: int, capacity: int, arrays: dict[str, np.ndarray]) -> KeyframeStore:
        """Rebuild from :meth:`arrays`; raises ValueError on inconsistent arrays."""
        rec, t = arrays["receptor"], arrays["t"]
        ranges, desc = arrays["ranges"], arrays["desc"]
        n = rec.shape[0]
        if (
            rec.ndim != 1
            or t.shape != (n,)
            or ranges.shape != (n, beams)
            or desc.shape != (n, DESCRIPTOR_BINS)
            or ranges.dtype != np.float16
        ):
            raise ValueError("keyframe arrays do not fit together")
        if n and (rec.min() < 0 or np.unique(rec).size != n):
            raise ValueError("keyframe receptor ids must be distinct and non-negative")
        with np.errstate(over="ignore"):  # as stored: a finite float64 may overflow it
            desc = desc.astype(np.float32)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(desc))):
            raise ValueError("keyframe times and descriptors must be finite")
        store = cls(beams, max(capacity, n))
        store._grow(max(64, n))
        store.n = n
        store.receptor[:n] = rec
        store.t[:n] = t
        store.ranges[:n] = ranges
        store.desc[:n] = desc
        store._row = {int(r): i for i, r in enumerate(rec.tolist())}
        return store
