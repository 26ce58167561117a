"""Online growing clustering (ALGORITHM §2) as a numba kernel.

Storage is struct-of-arrays that grows by doubling: centres ``(cap, d)``,
and a symmetric neighbour table (``nbr_id``, ``nbr_w`` of shape ``(cap, K)``,
``deg``) whose width ``K`` doubles when a centre runs out of slots.
Same decisions as :class:`dtem.core.reference.ReferenceClusterer`.

Searching the nearest centres, most are ruled out without reading them:
``bsum`` holds each centre's sums over ``NB`` blocks of dimensions, and
``Σ_b (Σ_b y − Σ_b c)² / n_b ≤ |y − c|²`` (Cauchy–Schwarz per block) is a
lower bound that costs ``NB`` operations instead of ``d``. The sums are
derived state, rebuilt on restore; a centre is skipped only when the bound
clears the one to beat by a margin far above rounding, so the answers are
those of the full search.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel
from .params import ClusteringParams

__all__ = ["Clusterer"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

NB = 4
"""Blocks of dimensions whose sums bound a centre's distance from below
(``_lower_bound`` is written out for 4)."""
_SAFE = 1.0 + 1e-9
"""A centre is ruled out by its bound only beyond this factor: the sums carry
rounding errors of order 1e-15, the margin is far above them."""

NO_EVENT = 0
EVENT = 1
GROW_CENTRES = -1
GROW_LINKS = -2


@kernel
def _set_link(nbr_id, nbr_w, deg, a, b, w):
    for j in range(deg[a]):
        if nbr_id[a, j] == b:
            nbr_w[a, j] = w
            break
    else:
        nbr_id[a, deg[a]] = b
        nbr_w[a, deg[a]] = w
        deg[a] += 1


@kernel
def _drop_link(nbr_id, nbr_w, deg, a, b):
    for j in range(deg[a]):
        if nbr_id[a, j] == b:
            last = deg[a] - 1
            nbr_id[a, j] = nbr_id[a, last]
            nbr_w[a, j] = nbr_w[a, last]
            deg[a] = last
            return


@kernel
def _block_sums(x, out):
    """Sums of ``x`` over the ``NB`` blocks (block ``b``: dims ``b·d//NB`` on),
    each divided by the square root of its size (0 for an empty block)."""
    d = x.shape[0]
    for b in range(NB):
        lo, hi = b * d // NB, (b + 1) * d // NB
        acc = 0.0
        for j in range(lo, hi):
            acc += x[j]
        out[b] = acc / math.sqrt(hi - lo) if hi > lo else 0.0


@kernel
def _lower_bound(bsum, i, ysum):
    """A lower bound of the squared distance of centre ``i`` to ``y``."""
    g0 = ysum[0] - bsum[i, 0]
    g1 = ysum[1] - bsum[i, 1]
    g2 = ysum[2] - bsum[i, 2]
    g3 = ysum[3] - bsum[i, 3]
    return (g0 * g0 + g1 * g1) + (g2 * g2 + g3 * g3)


@kernel
def rebuild_block_sums(centres, n, bsum):
    for i in range(n):
        _block_sums(centres[i], bsum[i])


@kernel
def _sq_dist(centres, i, y, bound):
    """Squared distance of centre ``i`` to ``y``, or a partial sum above ``bound``.

    Four accumulators break the chain of dependent additions (4x faster than
    one); the result is deterministic, and within rounding of numpy's sum.
    """
    d = y.shape[0]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    j = 0
    while j + 4 <= d:
        e0 = centres[i, j] - y[j]
        e1 = centres[i, j + 1] - y[j + 1]
        e2 = centres[i, j + 2] - y[j + 2]
        e3 = centres[i, j + 3] - y[j + 3]
        a0 += e0 * e0
        a1 += e1 * e1
        a2 += e2 * e2
        a3 += e3 * e3
        j += 4
        if (j & 15) == 0 and (a0 + a1) + (a2 + a3) > bound:
            return (a0 + a1) + (a2 + a3)
    while j < d:
        e0 = centres[i, j] - y[j]
        a0 += e0 * e0
        j += 1
    return (a0 + a1) + (a2 + a3)


@kernel
def _nearest(centres, bsum, n, y, exclude, bound, counts, out_k, out_d):
    """The nearest centres within ``bound`` of ``y`` that have receptors
    (``counts[i] > 0``), ``exclude`` left out: up to ``out_k.size`` of them,
    nearest first, ties to the lower index. Returns how many."""
    want = out_k.shape[0]
    got = 0
    worst = bound * bound  # squared distance a centre must not exceed
    ysum = np.empty(NB)
    _block_sums(y, ysum)
    for i in range(n):
        if i == exclude or i >= counts.shape[0] or counts[i] <= 0:
            continue
        if _lower_bound(bsum, i, ysum) > worst * _SAFE:
            continue
        d2 = _sq_dist(centres, i, y, worst)
        if d2 > worst:
            continue  # a partial sum already beyond: farther than every kept one
        d = math.sqrt(d2)
        j = got
        while j > 0 and out_d[j - 1] > d:  # equal distances keep index order
            j -= 1
        if j >= want:
            continue
        last = min(got, want - 1)
        while last > j:
            out_k[last] = out_k[last - 1]
            out_d[last] = out_d[last - 1]
            last -= 1
        out_k[j] = i
        out_d[j] = d
        got = min(got + 1, want)
        if got == want:
            worst = min(worst, out_d[want - 1] * out_d[want - 1])
    return got


@kernel
def _cluster_step(
    centres, bsum, nbr_id, nbr_w, deg, mark, state, y, radius, eta_w, eta_n, link_decay,
    link_min, hyst,
):  # fmt: skip
    """One sample. ``state = [n_centres, prev_winner, visit stamp]``; ``mark``
    holds each centre's last visit stamp (scratch, not part of the state).

    Returns ``(code, cls, similarity)``: code EVENT, NO_EVENT, or a GROW_* code
    (nothing was changed; grow the named storage and call again).
    """
    n = state[0]
    prev = state[1]
    d = y.shape[0]
    if n == centres.shape[0]:
        return GROW_CENTRES, -1, 0.0
    if n == 0:
        centres[0, :] = y
        _block_sums(y, bsum[0])
        state[0] = 1
        state[1] = 0
        return EVENT, 0, 1.0
    # Nearest and second-nearest centre. The previous winner and its linked
    # neighbours go first: they are usually nearest, so the bound `second`
    # is tight early and most other centres stop after a few dimensions.
    # Ties go to the lower index, whatever the visiting order.
    best = math.inf
    second = math.inf
    w = -1
    v = -1
    stamp = state[2] + 1
    state[2] = stamp
    n_first = 0
    if prev >= 0:
        n_first = 1 + deg[prev]
    ysum = np.empty(NB)
    _block_sums(y, ysum)
    for q in range(n_first + n):
        if q < n_first:
            i = prev if q == 0 else nbr_id[prev, q - 1]
            if mark[i] == stamp:
                continue
            mark[i] = stamp
        else:
            i = q - n_first
            if mark[i] == stamp:
                continue
            if _lower_bound(bsum, i, ysum) > second * _SAFE:
                continue  # farther than the runner-up, whatever the rest says
        acc = _sq_dist(centres, i, y, second)
        if acc < best or (acc == best and i < w):
            second = best
            v = w
            best = acc
            w = i
        elif acc < second or (acc == second and (v < 0 or i < v)):
            second = acc
            v = i
    dw = math.sqrt(best)
    k_cap = nbr_id.shape[1]
    if dw > radius:
        if deg[w] + 1 > k_cap:
            return GROW_LINKS, -1, 0.0
        new = n
        centres[new, :] = y
        bsum[new, :] = ysum
        _set_link(nbr_id, nbr_w, deg, w, new, 1.0)
        _set_link(nbr_id, nbr_w, deg, new, w, 1.0)
        state[0] = n + 1
        state[1] = new
        return EVENT, new, 1.0
    if v >= 0 and (deg[w] + 1 > k_cap or deg[v] + 1 > k_cap):
        return GROW_LINKS, -1, 0.0
    d_prev = math.inf
    if prev >= 0:
        d_prev = math.sqrt(_sq_dist(centres, prev, y, math.inf))
    for j in range(d):
        centres[w, j] = centres[w, j] + eta_w * (y[j] - centres[w, j])
    _block_sums(centres[w], bsum[w])
    for q in range(deg[w]):
        nb = nbr_id[w, q]
        for j in range(d):
            centres[nb, j] = centres[nb, j] + eta_n * (y[j] - centres[nb, j])
        _block_sums(centres[nb], bsum[nb])
    q = 0
    while q < deg[w]:
        nb = nbr_id[w, q]
        if nb != v:
            s = nbr_w[w, q] * (1.0 - link_decay)
            if s < link_min:
                _drop_link(nbr_id, nbr_w, deg, w, nb)
                _drop_link(nbr_id, nbr_w, deg, nb, w)
                continue  # slot q now holds another link
            nbr_w[w, q] = s
            _set_link(nbr_id, nbr_w, deg, nb, w, s)
        q += 1
    if v >= 0:
        _set_link(nbr_id, nbr_w, deg, w, v, 1.0)
        _set_link(nbr_id, nbr_w, deg, v, w, 1.0)
    if prev >= 0 and w != prev and dw > (1.0 - hyst) * d_prev:
        return NO_EVENT, -1, 0.0
    if w == prev:
        return NO_EVENT, -1, 0.0
    state[1] = w
    r = dw / radius
    return EVENT, w, math.exp(-(r * r))


class Clusterer:
    """Growing clustering of one modality's vectors (dimension fixed on first use)."""

    def __init__(self, p: ClusteringParams, dim: int | None = None) -> None:
        self.p = p
        self.dim = dim
        self.centres = np.zeros((16, dim or 1), dtype=np.float64)
        self.bsum = np.zeros((16, NB), dtype=np.float64)  # derived: rebuilt on restore
        self.nbr_id = np.full((16, 4), -1, dtype=np.int64)
        self.nbr_w = np.zeros((16, 4), dtype=np.float64)
        self.deg = np.zeros(16, dtype=np.int64)
        self.state = np.array([0, -1, 0], dtype=np.int64)
        self.mark = np.zeros(16, dtype=np.int64)

    @property
    def n_centres(self) -> int:
        return int(self.state[0])

    @property
    def current(self) -> int:
        """The class of the last event (-1 before the first)."""
        return int(self.state[1])

    def step(self, y: F64) -> tuple[int, float] | None:
        """Cluster one vector; ``(cls, similarity)`` on an event, else None."""
        if self.dim is None:
            self.dim = y.size
            self.centres = np.zeros((16, self.dim), dtype=np.float64)
        p = self.p
        while True:
            code, cls, sim = _cluster_step(
                self.centres,
                self.bsum,
                self.nbr_id,
                self.nbr_w,
                self.deg,
                self.mark,
                self.state,
                y,
                p.radius,
                p.eta_w,
                p.eta_n,
                p.link_decay,
                p.link_min,
                p.hysteresis,
            )
            if code == EVENT:
                return int(cls), float(sim)
            if code == NO_EVENT:
                return None
            if code == GROW_CENTRES:
                self._grow_centres()
            else:
                self._grow_links()

    def nearest(
        self, y: F64, exclude: int, bound: float, counts: np.ndarray, want: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``want`` centres within ``bound`` of ``y`` whose class has
        receptors (``counts``, per class), ``exclude`` left out, nearest
        first: ``(centres, distances)``."""
        out_k = np.empty(want, dtype=np.int64)
        out_d = np.empty(want, dtype=np.float64)
        if self.dim is None:
            return out_k[:0], out_d[:0]
        n = _nearest(
            self.centres, self.bsum, self.n_centres, y, exclude, bound, counts, out_k, out_d
        )
        return out_k[:n], out_d[:n]

    def _grow_centres(self) -> None:
        cap = self.centres.shape[0] * 2
        self.centres = _grown(self.centres, cap, 0.0)
        self.bsum = _grown(self.bsum, cap, 0.0)
        self.nbr_id = _grown(self.nbr_id, cap, -1)
        self.nbr_w = _grown(self.nbr_w, cap, 0.0)
        self.deg = _grown(self.deg, cap, 0)
        self.mark = _grown(self.mark, cap, 0)

    def _grow_links(self) -> None:
        k = self.nbr_id.shape[1] * 2
        nid = np.full((self.nbr_id.shape[0], k), -1, dtype=np.int64)
        nw = np.zeros((self.nbr_id.shape[0], k), dtype=np.float64)
        nid[:, : self.nbr_id.shape[1]] = self.nbr_id
        nw[:, : self.nbr_w.shape[1]] = self.nbr_w
        self.nbr_id, self.nbr_w = nid, nw

    # snapshot support: only the live part
    def arrays(self) -> dict[str, np.ndarray]:
        n = self.n_centres
        return {
            "centres": self.centres[:n].copy(),
            "nbr_id": self.nbr_id[:n].copy(),
            "nbr_w": self.nbr_w[:n].copy(),
            "deg": self.deg[:n].copy(),
            "state": self.state.copy(),
        }

    @classmethod
    def from_arrays(
        cls, p: ClusteringParams, dim: int | None, a: dict[str, np.ndarray]
    ) -> Clusterer:
        c = cls(p, dim)
        n = int(a["state"][0])
        if n == 0:
            return c
        cap = max(16, 1 << max(n, 1).bit_length())
        c.centres = _grown(np.asarray(a["centres"], dtype=np.float64).reshape(n, -1), cap, 0.0)
        c.bsum = np.zeros((cap, NB), dtype=np.float64)
        rebuild_block_sums(c.centres, n, c.bsum)
        c.nbr_id = _grown(np.asarray(a["nbr_id"], dtype=np.int64).reshape(n, -1), cap, -1)
        c.nbr_w = _grown(np.asarray(a["nbr_w"], dtype=np.float64).reshape(n, -1), cap, 0.0)
        c.deg = _grown(np.asarray(a["deg"], dtype=np.int64), cap, 0)
        c.state = np.asarray(a["state"], dtype=np.int64).copy()
        c.mark = np.zeros(cap, dtype=np.int64)
        return c


def _grown(a: np.ndarray, cap: int, fill: float) -> np.ndarray:
    """``a`` with its first axis grown to ``cap`` rows, new rows set to ``fill``."""
    out = np.full((cap, *a.shape[1:]), fill, dtype=a.dtype)
    out[: a.shape[0]] = a
    return out
