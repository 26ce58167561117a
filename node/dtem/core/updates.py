"""Updates from the event kernel's output rows.

The kernel writes one int and one float row per event (``GraphStore.out_layout``).
Turning a row into an :class:`~.types.Update` (three hypotheses, the created id,
the imagined events) costs more in Python objects than the event costs in the
kernel: ≈ 3 µs against ≈ 1.5 µs at 100k receptors (docs/performance.md). So
the Updates of a ``feed_events`` batch are built when first read, :data:`CHUNK`
rows at a time and column-wise; until then each holds only its row number.

What a late read finds is what the batch produced: the output rows are the
batch's own arrays (hypotheses' ids and sequences included), and a
receptor's id, class and creation pose never change once it exists (the
learner's list of poses only grows).
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager
from functools import partial
from itertools import repeat

import numpy as np

from . import graph as g
from .types import Hypothesis, Pose, Prediction, Update, UpdateValues

__all__ = ["CHUNK", "Batch", "new_hypothesis", "prediction", "predictions"]

CHUNK = 64
"""Rows built together on the first read of any of them."""

new_hypothesis = partial(tuple.__new__, Hypothesis)
"""A Hypothesis of all its field values in one tuple, without its ``__new__``'s
argument handling (so the defaults must be given too)."""
_NONE_IF_NEG = {-1: None}  # created receptor id, or None (``dict.get(c, c)``)


@contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause the cyclic GC while building many small acyclic objects: its
    generation-2 passes over a big map otherwise cost as much as the kernel."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def prediction(ri: np.ndarray, t: float, r: int, activity: float, kept: bool) -> Prediction:
    """The imagined event of storage row ``r``."""
    return Prediction(
        t, int(ri[g.RI_ID, r]), int(ri[g.RI_SEQ, r]), int(ri[g.RI_CLS, r]), activity, kept
    )


def predictions(
    ri: np.ndarray, m_pub: int, row: list[int], frow: list[float]
) -> tuple[Prediction, ...]:
    """The events imagined before an event, from its output rows."""
    pi_, pf_ = g.OI_FIXED + g.NH * m_pub, g.OF_FIXED + m_pub
    return tuple(
        prediction(
            ri,
            frow[pf_ + 2 * q],
            row[pi_ + 2 * q],
            frow[pf_ + 2 * q + 1],
            bool(row[pi_ + 2 * q + 1]),
        )
        for q in range(row[g.OI_NPRED])
    )


def _hypothesis_poses(
    rec_pose: list[Pose | None], rows: np.ndarray, has_pose: np.ndarray
) -> list[Pose | None]:
    """Creation poses of the receptors at storage ``rows``: looked up only for
    those that have one (on a big map each lookup is a cache miss)."""
    if has_pose.all():
        return list(map(rec_pose.__getitem__, rows.tolist()))
    poses: list[Pose | None] = [None] * rows.size
    if has_pose.any():
        for i in np.flatnonzero(has_pose).tolist():
            poses[i] = rec_pose[int(rows[i])]
    return poses


class Batch:
    """The output rows of one ``feed_events`` call, and the values built so far.

    ``rec_pose`` is the learner's list of creation poses by storage row; the
    arrays must not be written after the batch is made.
    """

    __slots__ = ("_ks", "_m_pub", "_of", "_oi", "_poses", "_rec_pose", "_ss", "_store", "_ts", "_v")

    def __init__(
        self,
        store: g.GraphStore,
        rec_pose: list[Pose | None],
        ts: np.ndarray,
        ks: np.ndarray,
        ss: np.ndarray,
        poses: list[Pose | None],
        out_i: np.ndarray,
        out_f: np.ndarray,
    ) -> None:
        self._store, self._rec_pose, self._m_pub = store, rec_pose, store.p.m_pub
        self._ts, self._ks, self._ss, self._poses = ts, ks, ss, poses
        self._oi, self._of = out_i, out_f
        self._v: list[UpdateValues | None] = [None] * ts.size

    def updates(self) -> list[Update]:
        """One Update per row, each built on first read."""
        n = len(self._v)
        with _gc_paused():
            return list(map(_BatchUpdate, repeat(self, n), range(n)))

    def values(self, i: int) -> UpdateValues:
        v = self._v[i]
        if v is None:
            a = i - i % CHUNK
            b = min(a + CHUNK, len(self._v))
            self._v[a:b] = self._build(a, b)
            v = self._v[i]
            assert v is not None
        return v

    def _build(self, a: int, b: int) -> list[UpdateValues]:
        """Rows ``a:b`` column by column, with numpy and C-level ``map``/``zip``:
        no Python loop per event."""
        mp, ri = self._m_pub, self._store.ri
        out_i, out_f = self._oi[a:b], self._of[a:b]
        n = b - a
        nh = out_i[:, g.OI_NHYP]
        taken = np.arange(mp) < nh[:, None]  # (n, m_pub), row-major = event order

        def field(h: int) -> np.ndarray:
            return out_i[:, g.OI_FIXED + h * mp : g.OI_FIXED + (h + 1) * mp][taken]

        acts = out_f[:, g.OF_FIXED : g.OF_FIXED + mp][taken]
        created = out_i[:, g.OI_CREATED]
        created_id = np.where(created >= 0, ri[g.RI_ID, np.maximum(created, 0)], -1)
        ends = np.cumsum(nh)
        with _gc_paused():
            flat = list(
                map(
                    new_hypothesis,
                    zip(
                        field(g.H_ID).tolist(),
                        field(g.H_SEQ).tolist(),
                        acts.tolist(),
                        _hypothesis_poses(self._rec_pose, field(g.H_ROW), field(g.H_HASPOSE)),
                        field(g.H_SENSORS).tolist(),
                        acts.tolist(),  # confidence: the activity (no verification here)
                        repeat(False, acts.size),
                        repeat(None, acts.size),
                        strict=True,
                    ),
                )
            )
            hyps = map(
                tuple, map(flat.__getitem__, map(slice, (ends - nh).tolist(), ends.tolist()))
            )
            cid = created_id.tolist()
            imagined: list[tuple[Prediction, ...]] = [()] * n
            for i in np.flatnonzero(out_i[:, g.OI_NPRED]).tolist():
                imagined[i] = predictions(ri, mp, out_i[i].tolist(), out_f[i].tolist())
            return list(
                zip(
                    self._ts[a:b].tolist(),
                    self._ks[a:b].tolist(),
                    self._ss[a:b].tolist(),
                    self._poses[a:b],
                    hyps,
                    out_f[:, g.OF_H].tolist(),
                    map(_NONE_IF_NEG.get, cid, cid),
                    out_i[:, g.OI_RECEPTORS].tolist(),
                    out_i[:, g.OI_EDGES].tolist(),
                    imagined,
                    strict=True,
                )
            )


class _BatchUpdate(Update):
    """An Update of a batch: its values are built on first read."""

    __slots__ = ("_batch", "_row")

    def __init__(self, batch: Batch, row: int) -> None:  # _v is set on first read
        self._batch = batch
        self._row = row

    def values(self) -> UpdateValues:
        try:
            return self._v
        except AttributeError:  # not built yet
            self._v = v = self._batch.values(self._row)
            return v
