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
from .errors import InvalidSampleError
from .params import PreprocessParams

__all__ = ["Preprocessor", "check_sample"]

F64 = NDArray[np.float64]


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
def _all_finite(x: F64) -> bool:
    for v in x:  # noqa: SIM110 (a loop numba compiles to a tight scan)
        if not math.isfinite(v):
            return False
    return True


@kernel
def _mean3(a: F64, b: F64, c: F64, out: F64) -> None:
    """``(a + b + c) / 3`` elementwise, added in that order: numpy's floats."""
    for j in range(out.size):
        out[j] = ((a[j] + b[j]) + c[j]) / 3.0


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


class Preprocessor:
    """Turns raw samples into clustering vectors; see :class:`PreprocessParams`."""

    def __init__(self, params: PreprocessParams) -> None:
        self.params = params
        self._window: list[F64] = []
        self._levels = np.linspace(0.0, 1.0, params.bins)

    def out_dim(self, in_dim: int) -> int:
        return in_dim if self.params.kind == "none" else self.params.bins

    def transform(self, x: F64) -> F64:
        """The vector of one checked sample, without touching the window."""
        p = self.params
        if p.kind == "none":
            return x / p.scale
        if p.kind == "sectors":
            r = np.clip(x, 0.0, p.max_range)
            edges = (np.arange(p.bins + 1) * r.size) // p.bins
            sums = np.add.reduceat(r, edges[:-1]) if r.size >= p.bins else None
            if sums is None:
                raise InvalidSampleError(f"sample has {r.size} values, fewer than {p.bins} sectors")
            return np.asarray(sums / np.diff(edges) / p.max_range, dtype=np.float64)
        out = np.empty(p.bins, dtype=np.float64)
        _quantiles(x, p.max_range, self._levels, out)
        return out

    def push(self, v: F64) -> F64:
        """Add ``v`` to the smoothing window and return the smoothed vector."""
        if self.params.smooth <= 1:
            return v
        self._window.append(v)
        if len(self._window) > self.params.smooth:
            self._window.pop(0)
        out = np.empty_like(v)
        if len(self._window) == 3:  # the laser default, in one call
            _mean3(self._window[0], self._window[1], self._window[2], out)
            return out
        # np.mean(window, axis=0) without its overhead: rows added in order,
        # then divided, which gives numpy's floats
        acc = self._window[0].copy()
        for w in self._window[1:]:
            acc += w
        return np.divide(acc, len(self._window), out=out)

    # snapshot support
    def state(self) -> list[F64]:
        return [w.copy() for w in self._window]

    def restore(self, window: list[F64]) -> None:
        self._window = [np.asarray(w, dtype=np.float64) for w in window]
