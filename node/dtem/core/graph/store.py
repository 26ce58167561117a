"""The graph's storage: :class:`GraphStore` owns the arrays, grows them by
doubling, and builds the parameter vectors the kernels take.

- receptors ``rf``/``ri`` (4 floats, 8 ints) and their list tails ``rl``
  (int32, ``2 × cap``, read only to append an edge): local receptors and
  cross-mirror receptors alike (``RI_MOD`` ≥ 0 for a mirror; their lists go
  in through :meth:`GraphStore.feed_mirrors`). Creation poses are kept by
  the Learner, not here. Indices are int32: ``MAX_RECORDS``
  (2**31) receptors or edges at most, 137 GB of records;
- edges ``ef``/``ei`` (5 floats, 6 ints);
- ``cls_tab`` and ``members``, the class blocks (classes.py), and ``cls_s``,
  a float64 view of ``cls_tab``'s row ``CT_S``;
- ``gs``/``gf``: the scalars of the procedure (event counter, continuity, the
  activity lists ``ACT`` and ``D``, the cross-edge bundles) at fixed offsets;
- ``pf``/``pi``: the parameters at the ``P_*``/``PI_*`` indices.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import CorruptSnapshotError
from ..params import Params
from ..types import Hypothesis, RemoteHypothesis
from .classes import rebuild_members
from .layout import (
    CT_CAP,
    CT_FIRST_CAP,
    CT_S,
    EDGE_WORDS,
    EI_FIRST,
    G_FREE,
    G_HWM,
    G_L,
    G_MEMBERS,
    G_NEXT_DST,
    G_NFREE,
    G_NMODS,
    G_NREC,
    GF_LAST_T,
    GF_NEXT_EXPECT,
    GF_NEXT_T,
    MAX_RECORDS,
    NEF,
    NEI,
    NGF,
    NH,
    OF_FIXED,
    OI_FIXED,
    PI_OFF_BUNDLE,
    PI_OFF_BUNDLE_N,
    REC_WORDS,
    RF_ALPHA,
    RF_LATE,
    RF_T,
    RI_CLS,
    RI_FIRST_IN,
    RI_HASPOSE,
    RI_ID,
    RI_MOD,
    RI_SENSORS,
    RI_SEQ,
    SNAPSHOT_RF,
    SNAPSHOT_RI,
)
from .parameters import float_params, int_params
from .readahead import rebuild_late

_A = np.ndarray
_Arrays = tuple[_A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A]


class GraphStore:
    """The graph's arrays, their growth, and the parameter arrays of the kernels."""

    def __init__(self, p: Params, rec_cap: int = 64, edge_cap: int = 128) -> None:
        self.p = p
        self.pf = float_params(p)
        self.pi = int_params(p)
        off_bundle_n = int(self.pi[PI_OFF_BUNDLE_N])
        self.gs = np.zeros(off_bundle_n + p.max_modalities, dtype=np.int64)
        self.gs[[G_L, G_NEXT_DST, G_FREE]] = -1
        self.gf = np.zeros(NGF, dtype=np.float64)
        self.gf[GF_LAST_T] = -math.inf
        self.gf[GF_NEXT_T] = math.nan
        self.gf[GF_NEXT_EXPECT] = math.nan
        self.rf, self.ri = _receptor_records(rec_cap)
        self.rl = _tails(rec_cap)
        self.ef, self.ei = _edge_records(edge_cap)
        self.cls_tab = np.zeros((4, 64), dtype=np.int64, order="F")
        self.cls_s = _similarities(self.cls_tab)
        self.members = np.full(4 * rec_cap, -1, dtype=np.int64)
        # scratch for the kernels: one activity per remote modality
        self.xmax = np.zeros(max(p.max_modalities, 1), dtype=np.float64)

    def arrays(self) -> _Arrays:
        """The state arrays (and scratch) in the order every event kernel takes them."""
        return (
            self.rf,
            self.ri,
            self.rl,
            self.ef,
            self.ei,
            self.cls_tab,
            self.members,
            self.gs,
            self.gf,
            self.pf,
            self.pi,
            self.xmax,
        )

    # sizes ------------------------------------------------------------------
    @property
    def n_receptors(self) -> int:
        return int(self.gs[G_NREC])

    def free_edges(self) -> int:
        return int(self.ef.shape[1] - self.gs[G_HWM] + self.gs[G_NFREE])

    def ensure(self, receptors: int = 0, edges: int = 0, max_cls: int = -1) -> None:
        """Grow (by doubling) so that ``receptors`` more receptors and ``edges``
        more edges fit, and class ``max_cls`` has a table entry. Raises
        OverflowError, the storage unchanged, beyond what int32 indices reach."""
        self._ensure_rows(receptors, edges)
        if edges > self.free_edges():
            cap = _doubled(self.ef.shape[1], int(self.gs[G_HWM]) + edges)
            self.ef, self.ei = _widened(self.ef, cap, _edge_records)
        if max_cls >= self.cls_tab.shape[1]:
            self._widen_classes(max_cls)
        # a class block may move on each new receptor: room for that, twice over
        biggest = int(self.cls_tab[CT_CAP].max(initial=0))
        need = int(self.gs[G_MEMBERS]) + 4 * receptors + 2 * max(2 * biggest, CT_FIRST_CAP)
        if need > self.members.size:
            members = np.full(_doubled(self.members.size, need), -1, dtype=np.int64)
            members[: self.members.size] = self.members
            self.members = members

    def _ensure_rows(self, receptors: int, edges: int = 0) -> None:
        """Room for ``receptors`` more receptor rows (what a mirror takes: it
        joins no class block and brings no edge)."""
        need = self.n_receptors + receptors
        if max(need, int(self.gs[G_HWM]) + edges) > MAX_RECORDS:
            raise OverflowError(f"a map holds at most {MAX_RECORDS} receptors and edges")
        if need > self.rf.shape[1]:
            cap = _doubled(self.rf.shape[1], need)
            self.rf, self.ri = _widened(self.rf, cap, _receptor_records)
            self.rl = _widen(self.rl, cap, -1)

    def grow(self, max_cls: int = -1) -> None:
        """Double what lacks room for one more event. The event kernels stop
        (and say so) when something does: growing then, instead of reserving a
        batch's worst case up front, doubles only when the map is full."""
        epe = self.edges_per_event()
        self.ensure(
            receptors=self.rf.shape[1] if self.n_receptors >= self.rf.shape[1] else 1,
            edges=self.ef.shape[1] if self.free_edges() < epe else epe,
            max_cls=max_cls,
        )

    # the fields apart, in the snapshot's order ---------------------------------
    def receptor_fields(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Float (``SNAPSHOT_RF`` × n) and int64 (``SNAPSHOT_RI`` × n) fields
        of the first n receptors."""
        rf = np.empty((len(SNAPSHOT_RF), n))
        for j, f in enumerate(SNAPSHOT_RF):
            rf[j] = self.rf[f, :n] if isinstance(f, int) else self.stimulations(n)
        ri = np.empty((len(SNAPSHOT_RI), n), dtype=np.int64)
        for j, (view, f) in enumerate(SNAPSHOT_RI):
            ri[j] = getattr(self, view)[f, :n]
        return rf, ri

    def set_receptors(self, rf: np.ndarray, ri: np.ndarray, cap: int) -> None:
        """Room for ``cap`` receptors, the first ones holding the fields
        ``rf`` and ``ri`` (as :meth:`receptor_fields` gives them). Raises
        ValueError for fields of the wrong shape or out of range."""
        n = rf.shape[1]
        if rf.shape[0] != len(SNAPSHOT_RF) or ri.shape != (len(SNAPSHOT_RI), n):
            raise ValueError("receptor fields of the wrong shape")
        self.rf, self.ri = _receptor_records(cap)
        self.rl = _tails(cap)
        self.cls_s[:] = 0.0
        for j, (view, f) in enumerate(SNAPSHOT_RI):
            row = ri[j]
            if view != "rf" and n and (row.min() < -1 or row.max() >= 2**31):
                raise ValueError("receptor fields out of range")
            getattr(self, view)[f, :n] = row
        for j, field in enumerate(SNAPSHOT_RF):
            if isinstance(field, int):
                self.rf[field, :n] = rf[j]
            else:
                self._set_stimulations(rf[j])

    def stimulations(self, n: int) -> np.ndarray:
        """The stimulation ``s`` of the first n receptors: their class's last
        similarity (``cls_s``); 0.0 for mirrors and blank slots."""
        k = self.ri[RI_CLS, :n]
        local = (self.ri[RI_MOD, :n] < 0) & (k >= 0) & (k < self.cls_s.size)
        return np.where(local, self.cls_s[np.where(local, k, 0)], 0.0)

    def _set_stimulations(self, s: np.ndarray) -> None:
        """``cls_s`` from the receptors' stimulations (as this store saves
        them they agree within a class; if not, one of them is kept: no step
        of the procedure reads a receptor's ``s``)."""
        n = s.size
        k = self.ri[RI_CLS, :n]
        local = np.flatnonzero((self.ri[RI_MOD, :n] < 0) & (k >= 0))
        top = int(k[local].max(initial=-1))
        if top >= self.cls_s.size:
            self._widen_classes(top)
        self.cls_s[k[local]] = s[local]

    def _widen_classes(self, max_cls: int) -> None:
        """Room for class ``max_cls`` in ``cls_tab`` (and its view ``cls_s``)."""
        cap = _doubled(self.cls_tab.shape[1], max_cls + 1)
        self.cls_tab = _widen(self.cls_tab, cap, 0)  # bits 0: similarity 0.0
        self.cls_s = _similarities(self.cls_tab)

    def rebuild_late(self) -> None:
        """Every receptor's ``RF_LATE`` from its input edges (after a restore)."""
        rebuild_late(self.rf, self.ri, self.ef, self.ei, self.gs, self.pf)

    def clear_receptor(self, r: int) -> None:
        """Receptor slot ``r`` as a new one: floats 0 (``RF_LATE`` -inf: no
        inputs), links and ints -1."""
        self.rf.T[r] = _RECEPTOR_BLANK
        self.rl[:, r] = -1

    def edge_fields(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Float (NEF × n) and int (NEI × n) fields of the first n edge slots."""
        return self.ef[:NEF, :n], self.ei[EI_FIRST:, :n]

    def set_edges(self, ef: np.ndarray, ei: np.ndarray, cap: int) -> None:
        """Room for ``cap`` edges, the first ones holding ``ef`` and ``ei``.
        Raises ValueError for fields of the wrong shape or out of range."""
        n = ef.shape[1]
        if ef.shape[0] != NEF or ei.shape != (NEI, n):
            raise ValueError("edge fields of the wrong shape")
        if n and (ei.min() < -1 or ei.max() >= 2**31):
            raise ValueError("edge fields out of range")
        self.ef, self.ei = _edge_records(cap)
        self.ef[:NEF, :n] = ef
        self.ei[EI_FIRST:, :n] = ei

    # restoring and mirrors --------------------------------------------------------
    def restore(self, arrays: dict[str, np.ndarray], *, members_counted: bool = True) -> None:
        """The graph of a learner's state (``LearnerState.arrays``, checked by
        the codec): records with room to grow, the class blocks rebuilt from
        the receptors' classes, ``RF_LATE`` recomputed. Raises
        :class:`~..errors.CorruptSnapshotError` where the arrays disagree with
        each other or with the parameters, and ValueError for fields of the
        wrong shape or out of range. ``members_counted`` False: ``gs[G_MEMBERS]``
        was not saved and is set from the rebuilt blocks."""
        nrec = arrays["rf"].shape[1]
        hwm = arrays["ef"].shape[1]
        self.gs = arrays["gs"].astype(np.int64)
        self.gf = arrays["gf"].astype(np.float64)
        self.set_receptors(
            arrays["rf"][: len(SNAPSHOT_RF)], arrays["ri"], _doubled(64, max(nrec, 1))
        )
        self.set_edges(arrays["ef"], arrays["ei"], _doubled(128, max(hwm, 1)))
        # blocks of caps 4, 8, ... take at most 4 slots per receptor
        self.members = np.full(_doubled(256, 4 * nrec + 64), -1, dtype=np.int64)
        self.ensure(max_cls=int(self.ri[RI_CLS, :nrec].max(initial=0)))
        used = rebuild_members(self.ri, nrec, self.cls_tab, self.members)
        if not members_counted:
            self.gs[G_MEMBERS] = used
        elif used != int(self.gs[G_MEMBERS]):
            raise CorruptSnapshotError("snapshot classes do not match its counts")
        if (
            self.gs.size != int(self.pi[PI_OFF_BUNDLE_N]) + self.p.max_modalities
            or self.gf.size != NGF
        ):
            raise CorruptSnapshotError("snapshot state does not match its parameters")
        if int(self.gs[G_NREC]) != nrec or int(self.gs[G_HWM]) != hwm:
            raise CorruptSnapshotError("snapshot counts do not match its arrays")
        self.rebuild_late()  # derived, not saved

    def feed_mirrors(
        self,
        mod: int,
        hypotheses: Sequence[RemoteHypothesis | Hypothesis],
        t: float,
        mirror_of: dict[tuple[int, int], int],
    ) -> int:
        """Remote modality ``mod``'s activity list into its mirror receptors
        (ALGORITHM §5): each entry's mirror (created on its first list, and
        added to ``mirror_of``: ``(mod, remote id) -> storage row``) takes the
        entry's activity, sequence id and time ``t``; the most active one joins
        the modality's bundle, which keeps the last ``bundle`` lists. Returns
        how many mirrors it created (the storage rows after the old ones)."""
        self._ensure_rows(len(hypotheses))
        rf, ri = self.rf, self.ri
        created = 0
        best, best_alpha = -1, -math.inf
        for h in hypotheses:
            idx = mirror_of.get((mod, h.id))
            if idx is None:
                idx = self.n_receptors
                self.gs[G_NREC] += 1
                self.clear_receptor(idx)  # floats 0.0 (its event count too), ints -1
                ri[RI_ID, idx] = h.id
                ri[RI_MOD, idx] = mod
                ri[RI_SENSORS, idx] = 1
                ri[RI_HASPOSE, idx] = 0
                mirror_of[(mod, h.id)] = idx
                created += 1
            rf[RF_ALPHA, idx] = h.activity
            rf[RF_T, idx] = t
            ri[RI_SEQ, idx] = h.seq_id
            if h.activity > best_alpha:
                best, best_alpha = idx, h.activity
        if best >= 0:
            self._push_bundle(mod, best)
        return created

    def _push_bundle(self, mod: int, mirror: int) -> None:
        """``mirror`` into modality ``mod``'s bundle, the oldest out when full."""
        b, off, off_n = self.p.bundle, int(self.pi[PI_OFF_BUNDLE]), int(self.pi[PI_OFF_BUNDLE_N])
        gs = self.gs
        cnt = int(gs[off_n + mod])
        row = off + mod * b
        if cnt == b:  # keep the last B lists: drop the oldest
            gs[row : row + b - 1] = gs[row + 1 : row + b].copy()
            cnt -= 1
        gs[row + cnt] = mirror
        gs[off_n + mod] = cnt + 1

    def edges_per_event(self) -> int:
        return 3 + int(self.gs[G_NMODS]) * self.p.bundle

    def out_layout(self) -> tuple[int, int]:
        """Widths of the per-event int and float output rows."""
        mp, mi = self.p.m_pub, self.p.max_imagined
        return OI_FIXED + NH * mp + 2 * mi, OF_FIXED + mp + 2 * mi


def _similarities(cls_tab: np.ndarray) -> np.ndarray:
    """Row ``CT_S`` of the class table as float64: each class's last similarity."""
    row: np.ndarray = cls_tab.view(np.float64)[CT_S]
    return row


def _blank(words: int, ints: range) -> np.ndarray:
    """A new record: float words 0.0, the int32 slots ``ints`` -1."""
    rec = np.zeros(words)
    rec.view(np.int32)[list(ints)] = -1
    return rec


_RECEPTOR_BLANK = _blank(REC_WORDS, range(RI_FIRST_IN, RI_HASPOSE + 1))
_RECEPTOR_BLANK[RF_LATE] = -math.inf  # no inputs
_EDGE_BLANK = _blank(EDGE_WORDS, range(EI_FIRST, EI_FIRST + NEI))


def _records(cap: int, blank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cap`` copies of ``blank``, each record starting on a cache line (64
    bytes), as Fortran-order views of one memory: float64 (words × cap) and
    int32 (2·words × cap). The fields of a record share its line."""
    words = blank.size
    raw = np.empty(cap * words + 8)
    skip = (-raw.ctypes.data % 64) // 8
    rec = raw[skip : skip + cap * words].reshape(cap, words)
    rec.view(np.int64)[:] = blank.view(np.int64)  # bits, not float values
    return rec.T, rec.view(np.int32).T


def _receptor_records(cap: int) -> tuple[np.ndarray, np.ndarray]:
    return _records(cap, _RECEPTOR_BLANK)


def _tails(cap: int) -> np.ndarray:
    """Receptors' list tails (``RL_*``, int32, 2 × cap), none yet."""
    return np.full((2, cap), -1, dtype=np.int32, order="F")


def _edge_records(cap: int) -> tuple[np.ndarray, np.ndarray]:
    return _records(cap, _EDGE_BLANK)


def _widened(
    floats: np.ndarray, cap: int, records: Callable[[int], tuple[np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray]:
    """New records of ``cap`` slots holding the old ones, copied as bits."""
    f, i = records(cap)
    old = floats.T  # (n, words) C-order: the old records
    f.T[: old.shape[0]].view(np.int64)[:] = old.view(np.int64)
    return f, i


def _doubled(cap: int, need: int) -> int:
    while cap < need:
        cap *= 2
    return cap


def _widen(a: np.ndarray, cap: int, fill: float) -> np.ndarray:
    out = np.full((a.shape[0], cap), fill, dtype=a.dtype, order="F")
    out[:, : a.shape[1]] = a
    return out
