"""Per-modality preprocessing: raw sample → the vector that is clustered.

Shared by the numba learner and the reference, so both cluster the very same
vectors. Pure numpy and one numba kernel; the only state is the smoothing
window.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel
from .errors import InvalidSampleError, TimeOrderError
from .params import PreprocessParams

__all__ = ["Preprocessor", "check_sample", "check_samples"]

F64 = NDArray[np.float64]

MAX_VALUE = 1e150
"""Largest magnitude of a clustered value: the clustering squares
differences and sums them over the dimensions, and beyond this (1e300 a
square, times thousands of dimensions) the sum overflows to inf, no centre
is nearest and the kernel has no winner."""


@kernel
def _quantiles(x: F64, max_range: float, levels: F64, out: F64) -> None:
    """``np.quantile(np.clip(x, 0, max_range), levels) / max_range``, the same
    floats as numpy's default ("linear") method, without its Python overhead."""
    v = np.sort(np.minimum(np.maximum(x, 0.0), max_range))
    n = v.size
    for i in range(levels.size):
        q = levels[i]
        virtual = (n - 1) * q  # numpy's "linear" method
        lo = math.floor(virtual)
        gamma = virtual - lo
        a = v[min(max(int(lo), 0), n - 1)]
        b = v[min(max(int(lo) + 1, 0), n - 1)]
        diff = b - a
        res = a + diff * gamma
        if gamma >= 0.5:
            res = b - diff * (1.0 - gamma)
        out[i] = res / max_range


@kernel
def _within(x: F64, bound: float) -> bool:
    """Every value of ``x`` in ``[-bound, bound]`` (so none NaN or inf)."""
    for v in x:  # noqa: SIM110 (a loop numba compiles to a tight scan)
        if not abs(v) <= bound:
            return False
    return True


@kernel
def _all_finite(x: F64) -> bool:
    for v in x:  # noqa: SIM110 (a loop numba compiles to a tight scan)
        if not math.isfinite(v):
            return False
    return True


@kernel
def _window_mean(rows: F64, oldest: int, n: int, out: F64) -> None:
    """Mean of the ``n`` rows of the ring buffer ``rows`` from ``oldest`` on,
    added oldest first and then divided: the floats of ``np.mean(window, 0)``
    computed that way, without numpy's per-call overhead."""
    cap = rows.shape[0]
    for j in range(out.size):
        acc = rows[oldest, j]
        for q in range(1, n):
            acc += rows[(oldest + q) % cap, j]
        out[j] = acc / n


def check_sample(x: object, dim: int | None) -> F64:
    """Return ``x`` as a finite 1-D float64 array of length ``dim`` (if set).

    Raises
    ------
    InvalidSampleError
        If ``x`` is not numeric, not 1-D, has NaN/inf, or the wrong length.
    """
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidSampleError(f"sample is not numeric: {exc}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise InvalidSampleError(f"sample must be a non-empty 1-D array, got shape {arr.shape}")
    if dim is not None and arr.size != dim:
        raise InvalidSampleError(f"sample has {arr.size} values, this modality takes {dim}")
    if not _all_finite(arr):  # np.all(np.isfinite(arr)) in a tenth of the time
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InvalidSampleError(f"sample has {bad} non-finite value(s) (NaN or inf)")
    return arr


def check_samples(
    t: object, x: object, pose: object, dim: int | None, last: float | None
) -> tuple[list[float], F64, list[tuple[float, float, float] | None]]:
    """A batch of samples, checked whole as :func:`check_sample` and the time
    order check each row: ``t`` of shape ``(n,)``, finite and not going
    backwards (from ``last`` on); ``x`` of shape ``(n, d)``, finite, ``d`` =
    ``dim`` if set; ``pose`` None or finite ``(n, 3)``. Returns the times and
    poses as Python values and ``x`` as C-ordered float64 (its rows are what
    :func:`check_sample` would return for each)."""
    try:
        ts = np.asarray(t, dtype=np.float64)
        arr = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidSampleError(f"samples are not numeric: {exc}") from exc
    if ts.ndim != 1 or arr.ndim != 2 or arr.shape[0] != ts.size or arr.shape[1] == 0:
        raise InvalidSampleError(
            f"a batch is t (n,) and x (n, d) with d > 0, got {ts.shape} and {arr.shape}"
        )
    if dim is not None and arr.shape[1] != dim:
        raise InvalidSampleError(f"samples have {arr.shape[1]} values, this modality takes {dim}")
    if not (_all_finite(ts) and _all_finite(arr.reshape(-1))):
        raise InvalidSampleError("a batch holds a non-finite time or value (NaN or inf)")
    if ts.size and ((last is not None and ts[0] < last) or np.any(ts[1:] < ts[:-1])):
        raise TimeOrderError(f"time went backwards in a batch from {ts[0]!r} (after {last!r})")
    n = ts.size
    if pose is None:
        return ts.tolist(), arr, [None] * n
    try:
        pa = np.asarray(pose, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidSampleError(f"poses are not numeric: {exc}") from exc
    if pa.shape != (n, 3) or not _all_finite(pa.reshape(-1)):
        raise InvalidSampleError(f"poses must be finite with shape ({n}, 3), got {pa.shape}")
    return ts.tolist(), arr, [(a, b, c) for a, b, c in pa.tolist()]


class Preprocessor:
    """Turns raw samples into clustering vectors; see :class:`PreprocessParams`."""

    def __init__(self, params: PreprocessParams) -> None:
        self.params = params
        # the smoothing window: a ring buffer of the last `smooth` vectors
        self._rows = np.zeros((0, 0))
        self._oldest = 0
        self._n = 0
        self._levels = np.linspace(0.0, 1.0, params.bins)

    def out_dim(self, in_dim: int) -> int:
        return in_dim if self.params.kind == "none" else self.params.bins

    def transform(self, x: F64) -> F64:
        """The vector of one checked sample, without touching the window."""
        p = self.params
        if p.kind in ("none", "sectors"):
            # a finite sample over a tiny scale (or sums over a huge range)
            # can overflow: inf would break the clustering's distances
            with np.errstate(over="ignore", invalid="ignore"):
                v = self._scaled(x)
            if not _within(v, MAX_VALUE):
                raise InvalidSampleError(
                    f"sample overflows its preprocessing ({p.kind}): "
                    f"a value beyond {MAX_VALUE:g} after scaling"
                )
            return v
        out = np.empty(p.bins, dtype=np.float64)
        _quantiles(x, p.max_range, self._levels, out)
        return out

    def _scaled(self, x: F64) -> F64:
        p = self.params
        if p.kind == "none":
            return np.asarray(x / p.scale, dtype=np.float64)
        r = np.clip(x, 0.0, p.max_range)
        edges = (np.arange(p.bins + 1) * r.size) // p.bins
        sums = np.add.reduceat(r, edges[:-1]) if r.size >= p.bins else None
        if sums is None:
            raise InvalidSampleError(f"sample has {r.size} values, fewer than {p.bins} sectors")
        return np.asarray(sums / np.diff(edges) / p.max_range, dtype=np.float64)

    def push(self, v: F64) -> F64:
        """Add ``v`` to the smoothing window and return the smoothed vector."""
        cap = self.params.smooth
        if cap <= 1:
            return v
        if self._rows.shape != (cap, v.size):
            self._rows, self._oldest, self._n = np.zeros((cap, v.size)), 0, 0
        if self._n < cap:
            self._rows[(self._oldest + self._n) % cap] = v
            self._n += 1
        else:  # full: the newest takes the oldest's row
            self._rows[self._oldest] = v
            self._oldest = (self._oldest + 1) % cap
        out = np.empty_like(v)
        _window_mean(self._rows, self._oldest, self._n, out)
        return out

    # snapshot support
    def state(self) -> list[F64]:
        """The window's vectors, oldest first."""
        cap = self._rows.shape[0]
        return [self._rows[(self._oldest + q) % cap].copy() for q in range(self._n)]

    def restore(self, window: list[F64]) -> None:
        self._rows, self._oldest, self._n = np.zeros((0, 0)), 0, 0
        for w in window:
            self.push(np.asarray(w, dtype=np.float64))
