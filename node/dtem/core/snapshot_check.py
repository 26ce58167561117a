"""Validation of a decoded snapshot before any of it reaches a kernel.

The kernels do no bounds checking (numba's default): an index read from a
snapshot that points past an array reads or writes another object's memory,
a list whose links loop never ends, a count larger than the arrays behind it
lets the next event write past their end. A snapshot's checksum only tells
that its bytes are the ones written, not that whoever wrote them wrote a map:
so :func:`check` holds every scalar, index, offset and list link of the
decoded arrays against the arrays it points into, and every count against
what it counts, and raises :class:`~.errors.CorruptSnapshotError` naming the
field (``gs[G_L]``, ``ei[EI_NEXT_IN]``, ``clu_deg``, ...) on the first that
fails. It reads the snapshot's own rows (``graph.SNAPSHOT_RI`` order for
``ri``, ``EI_*`` order for ``ei``), before a :class:`~.graph.GraphStore` is
built from them, and allocates nothing beyond a few arrays of the
snapshot's own sizes.

The rules are those the kernels keep: a map the learner wrote passes, and one
that passes can be fed any stream without reading outside its arrays.
The graph's floats are not held to ranges (but creation poses, finite as
every input pose, and the continuity, in [0, 1]): none indexes anything, the
kernels' arithmetic follows IEEE without raising (numba's numpy error model),
and a map the learner wrote under extreme parameters (an overflow to inf)
must still restore. The clusterer's centres and window must be finite: a
NaN distance leaves no nearest centre (the preprocessing refuses a sample
that would overflow to inf).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import graph as g
from .errors import CorruptSnapshotError
from .inputs import MAX_CLASS
from .params import Params
from .preprocess import MAX_VALUE

__all__ = ["ARRAY_KINDS", "check"]

ARRAY_KINDS: dict[str, str] = {
    "rf": "f",
    "ri": "i",
    "ef": "f",
    "ei": "i",
    "gs": "i",
    "gf": "f",
    "clu_centres": "f",
    "clu_nbr_id": "i",
    "clu_nbr_w": "f",
    "clu_deg": "i",
    "clu_state": "i",
    "pre_window": "f",
}
"""Every array of a snapshot body and its dtype kind (``f`` float, ``i`` int)."""

_I32 = 2**31
_G_NAMES = (
    "G_NREC", "G_NLOCAL", "G_NEDGES", "G_NCROSS", "G_N", "G_L", "G_SEQ", "G_ACT_N",
    "G_DREAM_N", "G_IMAG_ROW", "G_NEXT_DST", "G_FREE", "G_HWM", "G_NFREE", "G_NMODS",
    "G_MEMBERS",
)  # fmt: skip
_RI_NAMES = (
    "RI_CLS", "RF_N", "RI_ID", "RI_SEQ", "RI_MOD", "RI_FIRST_IN", "RL_IN", "RI_FIRST_OUT",
    "RL_OUT", "RI_SENSORS", "RI_HASPOSE",
)  # fmt: skip
_EI_NAMES = ("EI_SRC", "EI_DST", "EI_NEXT_IN", "EI_PREV_IN", "EI_NEXT_OUT", "EI_PREV_OUT")
# rows of the snapshot's ri (SNAPSHOT_RI order) and ei (EI_* order from EI_FIRST)
_R = {name: j for j, name in enumerate(_RI_NAMES)}
_E = {name: j for j, name in enumerate(_EI_NAMES)}
_RF_ALPHA, _RF_S, _RF_T = 0, 1, 2  # rows of the snapshot's rf (SNAPSHOT_RF, then the pose)
_EF_NAMES = ("EF_DELTA", "EF_SIGMA", "EF_OMEGA", "EF_LAM", "EF_TAU")


def _fail(field: str, what: str) -> CorruptSnapshotError:
    return CorruptSnapshotError(f"snapshot field {field} {what}")


def _int(value: object, field: str, lo: int, hi: int, *, none: bool = False) -> int | None:
    """``value`` as an int in ``[lo, hi]`` (or None if ``none``)."""
    if value is None and none:
        return None
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise _fail(field, f"must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def _in(a: np.ndarray, field: str, lo: int, hi: int) -> None:
    """Every value of ``a`` in ``[lo, hi)`` (the arrays it indexes), else the error."""
    if a.size and (int(a.min()) < lo or int(a.max()) >= hi):
        bad = a[(a < lo) | (a >= hi)][0]
        raise _fail(field, f"links point outside its arrays: {int(bad)} not in [{lo}, {hi})")


def _shape(a: np.ndarray, field: str, shape: tuple[int, ...]) -> None:
    if a.shape != shape:
        raise _fail(field, f"has the wrong shape {a.shape}, expected {shape}")


def check(
    arrays: Mapping[str, np.ndarray],
    state: Mapping[str, Any],
    params: Params,
    modality: str,
    version: int,
) -> None:
    """Raise :class:`CorruptSnapshotError` unless the decoded snapshot is a map
    the kernels can run on.

    Parameters
    ----------
    arrays
        The body's arrays by name (:data:`ARRAY_KINDS`), as decoded; ``ri``
        without version 1's class-list row.
    state
        The body's other fields (``remote_index``, ``sample_dim``,
        ``clusterer_dim``, ``last_time``, ``samples``).
    params, modality
        The header's parameters and modality: they size ``gs`` and the window.
    version
        The snapshot's format version (1 had no ``G_MEMBERS``).
    """
    for name, kind in ARRAY_KINDS.items():
        if name not in arrays:
            raise _fail(name, "is missing")
        if arrays[name].dtype.kind not in (kind, "u" if kind == "i" else kind):
            raise _fail(name, f"has dtype {arrays[name].dtype}, expected kind {kind!r}")
    rf, ri, ef, ei = arrays["rf"], arrays["ri"], arrays["ef"], arrays["ei"]
    if rf.ndim != 2 or ef.ndim != 2:
        raise _fail("rf" if rf.ndim != 2 else "ef", "has the wrong shape")
    nrec, hwm = rf.shape[1], ef.shape[1]
    _shape(rf, "rf", (len(g.SNAPSHOT_RF) + 3, nrec))
    _shape(ri, "ri", (len(g.SNAPSHOT_RI), nrec))
    _shape(ef, "ef", (g.NEF, hwm))
    _shape(ei, "ei", (g.NEI, hwm))
    # RF_N, an event count kept as a float, is no index: it may pass 2**31
    ints = np.delete(ri, _R["RF_N"], axis=0)
    for name, a in (("ri", ints), ("ei", ei)):
        if a.size and (int(a.min()) < -1 or int(a.max()) >= _I32):
            raise _fail(name, "holds values out of range (int32 indices, -1 for none)")
    if nrec + 1 > g.MAX_RECORDS or hwm + 1 > g.MAX_RECORDS:
        raise _fail("rf" if nrec + 1 > g.MAX_RECORDS else "ef", "holds too many records")
    gs = _check_gs(arrays["gs"], params, nrec, hwm)
    _check_gf(arrays["gf"])
    mods = _check_remote_index(state.get("remote_index"), params, gs)
    local = _check_receptors(rf, ri, gs, mods)
    _check_edges(ef, ei, ri, gs, local, nrec, hwm)
    _check_lists(ri, ei, local, nrec, hwm)
    _check_free_list(ei, gs, hwm)
    _check_activity(gs, params, local, ri, nrec)
    # class blocks of caps 4, 8, ... take at most 4 slots a receptor: beyond
    # that the count is corrupt, and restoring would size the blocks by it
    if version >= 2 and not 0 <= gs[g.G_MEMBERS] <= 4 * nrec:
        raise _fail("gs[G_MEMBERS]", "is negative or more than its receptors' class blocks take")
    dim = _check_dims(state, params, modality)
    _check_clusterer(arrays, dim)
    _check_window(arrays["pre_window"], dim, params, modality)
    last = state.get("last_time")
    if last is not None and not (isinstance(last, float | int) and math.isfinite(last)):
        raise _fail("last_time", f"must be a finite number or None, got {last!r}")
    _int(state.get("samples"), "samples", 0, 2**62)  # room to count on, in an int64


def _check_gs(gs: np.ndarray, params: Params, nrec: int, hwm: int) -> np.ndarray:
    size = g.G_FIXED + params.m_keep + params.max_imagined + 1
    size += params.max_modalities * params.bundle + params.max_modalities
    _shape(gs, "gs", (size,))
    gs = gs.astype(np.int64)
    if gs[g.G_NREC] != nrec or gs[g.G_HWM] != hwm:
        raise CorruptSnapshotError("snapshot counts do not match its arrays (G_NREC, G_HWM)")
    ranges = {
        g.G_N: (0, 2**53),  # receptors hold it as a float (RF_N): exact up to here
        g.G_L: (-1, nrec - 1),
        g.G_SEQ: (0, _I32 - 1),
        g.G_ACT_N: (0, params.m_keep),
        g.G_IMAG_ROW: (0, params.max_imagined),
        g.G_NEXT_DST: (-1, nrec - 1),
        g.G_FREE: (-1, hwm - 1),
        g.G_NFREE: (0, hwm),
        g.G_NMODS: (0, params.max_modalities),
        g.G_NLOCAL: (0, nrec),
        g.G_NEDGES: (0, hwm),
        g.G_NCROSS: (0, hwm),
    }
    for f, (lo, hi) in ranges.items():
        _int(int(gs[f]), f"gs[{_G_NAMES[f]}]", lo, hi)
    # imagined events since the last real one each add one entry at most
    _int(int(gs[g.G_DREAM_N]), "gs[G_DREAM_N]", 0, int(gs[g.G_IMAG_ROW]))
    return gs


def _check_gf(gf: np.ndarray) -> None:
    _shape(gf, "gf", (g.NGF,))
    h = float(gf[g.GF_H])
    if not 0.0 <= h <= 1.0:  # (1 + H) / 2 or H / 2 from 0: never outside
        raise _fail("gf[GF_H]", f"(continuity) must be in [0, 1], got {h}")


def _check_remote_index(ri: object, params: Params, gs: np.ndarray) -> int:
    if not isinstance(ri, dict):
        raise _fail("remote_index", f"must be a map, got {type(ri).__name__}")
    if not all(isinstance(k, str) and k for k in ri):
        raise _fail("remote_index", "names a modality that is not a non-empty string")
    values = sorted(_int(v, "remote_index", 0, params.max_modalities - 1) or 0 for v in ri.values())
    if values != list(range(len(ri))):
        raise _fail("remote_index", "must number its modalities 0, 1, ... once each")
    if len(ri) != gs[g.G_NMODS]:
        raise _fail("gs[G_NMODS]", f"is {int(gs[g.G_NMODS])}, remote_index has {len(ri)}")
    return len(ri)


def _check_receptors(rf: np.ndarray, ri: np.ndarray, gs: np.ndarray, mods: int) -> np.ndarray:
    """Checks the receptor rows; returns the mask of local receptors."""
    if not np.all(np.isfinite(rf[len(g.SNAPSHOT_RF) :])):
        raise _fail("rf", "holds a creation pose that is not finite")
    mod = ri[_R["RI_MOD"]]
    _in(mod, "ri[RI_MOD]", -1, mods)
    local: np.ndarray = mod < 0
    nlocal = int(local.sum())
    if nlocal != gs[g.G_NLOCAL]:
        raise _fail("gs[G_NLOCAL]", f"is {int(gs[g.G_NLOCAL])}, the map has {nlocal} local")
    cls = ri[_R["RI_CLS"]]
    if np.any(local & ((cls < 0) | (cls > MAX_CLASS))):
        raise _fail("ri[RI_CLS]", f"of a local receptor must be in [0, {MAX_CLASS}]")
    if np.any(~local & (cls != -1)):
        raise _fail("ri[RI_CLS]", "of a mirror must be -1")
    ids = ri[_R["RI_ID"]]
    if not np.array_equal(ids[local], np.arange(nlocal)):
        raise _fail("ri[RI_ID]", "of the local receptors must be 0, 1, ... in order")
    pairs = mod[~local] * _I32 + ids[~local]
    if np.any(ids[~local] < 0) or np.unique(pairs).size != pairs.size:
        raise _fail("ri[RI_ID]", "of the mirrors must be distinct remote ids per modality")
    n_ev = ri[_R["RF_N"]]
    if n_ev.size and (int(n_ev.min()) < 0 or int(n_ev.max()) > gs[g.G_N]):
        raise _fail("ri[RF_N]", "must count events in [0, gs[G_N]]")
    seq = ri[_R["RI_SEQ"]]
    if np.any(seq[local] < 0) or np.any(seq[local] > gs[g.G_SEQ]):
        raise _fail("ri[RI_SEQ]", "of a local receptor must be in [0, gs[G_SEQ]]")
    # a sequence begins with the receptor made for it: never more sequences than
    # local receptors, so the ids stay in int32 however long the map learns on
    if gs[g.G_SEQ] > nlocal:
        raise _fail("gs[G_SEQ]", f"is more than the {nlocal} local receptors (one begins each)")
    _in(ri[_R["RI_SENSORS"]], "ri[RI_SENSORS]", 1, mods + 2)
    pose = ri[_R["RI_HASPOSE"]]
    if np.any((pose != 0) & (pose != 1)) or np.any(pose[~local] != 0):
        raise _fail("ri[RI_HASPOSE]", "must be 0 or 1 (0 for a mirror)")
    return local


def _check_edges(
    ef: np.ndarray,
    ei: np.ndarray,
    ri: np.ndarray,
    gs: np.ndarray,
    local: np.ndarray,
    nrec: int,
    hwm: int,
) -> None:
    for j, name in enumerate(_EI_NAMES):
        _in(ei[j], f"ei[{name}]", -1, nrec if j < 2 else hwm)
    for name in ("RI_FIRST_IN", "RL_IN", "RI_FIRST_OUT", "RL_OUT"):
        _in(ri[_R[name]], f"ri[{name}]", -1, hwm)
    src, dst = ei[_E["EI_SRC"]], ei[_E["EI_DST"]]
    live = src >= 0
    if np.any(live != (dst >= 0)):
        raise _fail("ei[EI_DST]", "must be -1 exactly on free slots (EI_SRC -1)")
    s, d = src[live], dst[live]
    if np.any(s == d) or np.any(~local[d]):
        raise _fail("ei[EI_DST]", "must be a local receptor other than the edge's source")
    internal = int(local[s].sum())
    if internal != gs[g.G_NEDGES] or s.size - internal != gs[g.G_NCROSS]:
        raise _fail("gs[G_NEDGES]", "and gs[G_NCROSS] do not match the live edges")


def _check_lists(ri: np.ndarray, ei: np.ndarray, local: np.ndarray, nrec: int, hwm: int) -> None:
    """Each receptor's input and output lists: doubly linked, in step with
    their heads and tails, and holding every live edge exactly once."""
    live = ei[_E["EI_SRC"]] >= 0
    for owner_row, first, tail, nxt_row, prv_row in (
        ("EI_DST", "RI_FIRST_IN", "RL_IN", "EI_NEXT_IN", "EI_PREV_IN"),
        ("EI_SRC", "RI_FIRST_OUT", "RL_OUT", "EI_NEXT_OUT", "EI_PREV_OUT"),
    ):
        owner, nxt, prv = ei[_E[owner_row]], ei[_E[nxt_row]], ei[_E[prv_row]]
        head, last = ri[_R[first]], ri[_R[tail]]
        if np.any((head >= 0) != (last >= 0)):
            raise _fail(f"ri[{tail}]", f"must be -1 exactly where ri[{first}] is")
        has = np.flatnonzero(head >= 0)
        for ends, field, end_link in ((head, first, prv), (last, tail, nxt)):
            e = ends[has]
            if not np.all(live[e]) or np.any(owner[e] != has) or np.any(end_link[e] != -1):
                raise _fail(f"ri[{field}]", f"must be an end of the receptor's own list ({field})")
        e = np.flatnonzero(live)
        for link, back, name in ((nxt, prv, nxt_row), (prv, nxt, prv_row)):
            to = link[e]
            on = to >= 0
            a, b = e[on], to[on]
            if not np.all(live[b]) or np.any(owner[b] != owner[a]) or np.any(back[b] != a):
                raise _fail(f"ei[{name}]", "links an edge of another list, or one way only")
        o = owner[e]
        if np.any(head[o[prv[e] == -1]] != e[prv[e] == -1]) or np.any(
            last[o[nxt[e] == -1]] != e[nxt[e] == -1]
        ):
            raise _fail(f"ei[{prv_row}]", f"ends a list that ri[{first}] does not start")
        if not _all_reach(prv, live, prv == -1):
            raise _fail(f"ei[{nxt_row}]", "links a loop that no receptor's list holds")


def _all_reach(link: np.ndarray, members: np.ndarray, ends: np.ndarray) -> bool:
    """Whether every slot in ``members``, following ``link``, reaches one of
    ``ends`` (members whose link is -1) in fewer steps than there are slots:
    no loop. Pointer doubling: log2(n) passes over the arrays."""
    n = link.size
    idx = np.arange(n)
    anc = np.where(members & ~ends, link, idx)
    anc[anc < 0] = idx[anc < 0]
    for _ in range(max(1, n.bit_length() + 1)):
        nxt = anc[anc]
        if np.array_equal(nxt, anc):
            break
        anc = nxt
    return bool(np.all(ends[anc[members]]))


def _check_free_list(ei: np.ndarray, gs: np.ndarray, hwm: int) -> None:
    """Free slots: one chain from ``gs[G_FREE]`` over ``EI_NEXT_OUT`` holding
    every free slot once and ``gs[G_NFREE]`` of them."""
    free = ei[_E["EI_SRC"]] < 0
    nfree = int(free.sum())
    if nfree != gs[g.G_NFREE]:
        raise _fail("gs[G_NFREE]", f"is {int(gs[g.G_NFREE])}, the map has {nfree} free slots")
    head = int(gs[g.G_FREE])
    if (head < 0) != (nfree == 0) or (head >= 0 and not free[head]):
        raise _fail("gs[G_FREE]", "must start the free list (-1 exactly when none is free)")
    if nfree == 0:
        return
    nxt = ei[_E["EI_NEXT_OUT"]]
    to = nxt[free]
    to = to[to >= 0]
    if not np.all(free[to]) or np.unique(to).size != to.size or np.any(to == head):
        raise _fail("ei[EI_NEXT_OUT]", "of a free slot must link the free list once each")
    if not _all_reach(nxt, free, free & (nxt == -1)):
        raise _fail("ei[EI_NEXT_OUT]", "of the free slots loops")


def _check_activity(
    gs: np.ndarray, params: Params, local: np.ndarray, ri: np.ndarray, nrec: int
) -> None:
    """The activity lists, the bundles and the receptors named in ``gs``."""
    pi_act = g.G_FIXED
    pi_dream = pi_act + params.m_keep
    pi_bundle = pi_dream + params.max_imagined + 1
    pi_bundle_n = pi_bundle + params.max_modalities * params.bundle
    for f, name in ((g.G_L, "gs[G_L]"), (g.G_NEXT_DST, "gs[G_NEXT_DST]")):
        r = int(gs[f])
        if r >= 0 and not local[r]:
            raise _fail(name, f"names receptor {r}, a mirror")
    for off, n, name in (
        (pi_act, int(gs[g.G_ACT_N]), "ACT"),
        (pi_dream, int(gs[g.G_DREAM_N]), "D"),
    ):
        entries = gs[off : off + n]
        _in(entries, f"gs[{name}]", 0, nrec)
        if not np.all(local[entries]):
            raise _fail(f"gs[{name}]", "names a mirror")
    mods = int(gs[g.G_NMODS])
    counts = gs[pi_bundle_n : pi_bundle_n + params.max_modalities]
    _in(counts, "gs[bundle counts]", 0, params.bundle + 1)
    if np.any(counts[mods:] != 0):
        raise _fail("gs[bundle counts]", "counts lists of a modality never heard")
    mod = ri[_R["RI_MOD"]]
    for m in range(mods):
        row = gs[pi_bundle + m * params.bundle : pi_bundle + m * params.bundle + counts[m]]
        _in(row, f"gs[bundle {m}]", 0, nrec)
        if np.any(mod[row] != m):
            raise _fail(f"gs[bundle {m}]", f"names a receptor that is no mirror of modality {m}")


def _check_dims(state: Mapping[str, Any], params: Params, modality: str) -> int | None:
    """``sample_dim`` and ``clusterer_dim``: both None, or both set and in step
    (the clusterer's vectors are the preprocessing's output)."""
    sample = _int(state.get("sample_dim"), "sample_dim", 1, 2**24, none=True)
    dim = _int(state.get("clusterer_dim"), "clusterer_dim", 1, 2**24, none=True)
    if (sample is None) != (dim is None):
        raise _fail("clusterer_dim", "must be set exactly when sample_dim is")
    if sample is not None:
        want = _out_dim(params, modality, sample)
        if dim != want:
            raise _fail("clusterer_dim", f"is {dim}, samples of {sample} values give {want}")
    return dim


def _out_dim(params: Params, modality: str, sample_dim: int) -> int:
    p = params.modality(modality).preprocess
    return sample_dim if p.kind == "none" else p.bins


def _check_clusterer(arrays: Mapping[str, np.ndarray], dim: int | None) -> None:
    state = arrays["clu_state"]
    _shape(state, "clu_state", (3,))
    n = int(state[0])
    _int(n, "clu_state[n_centres]", 0, _I32)
    _int(int(state[1]), "clu_state[prev_winner]", -1, n - 1)
    # the stamp grows by one a sample: room for 2**62 more before int64 wraps
    _int(int(state[2]), "clu_state[visit stamp]", 0, 2**62)
    if n == 0:
        return
    if dim is None:
        raise _fail("clusterer_dim", "must be set when the clusterer has centres")
    centres, nbr_id, nbr_w, deg = (
        arrays["clu_centres"],
        arrays["clu_nbr_id"],
        arrays["clu_nbr_w"],
        arrays["clu_deg"],
    )
    _shape(centres, "clu_centres", (n, dim))
    if nbr_id.ndim != 2 or nbr_id.shape[0] != n or nbr_id.shape[1] < 1:
        raise _fail("clu_nbr_id", f"has the wrong shape {nbr_id.shape}")
    k = nbr_id.shape[1]
    _shape(nbr_w, "clu_nbr_w", (n, k))
    _shape(deg, "clu_deg", (n,))
    if not (np.all(np.abs(centres) <= MAX_VALUE) and np.all(np.isfinite(nbr_w))):
        # a NaN or inf distance leaves no nearest centre: the kernel would link -1
        raise _fail("clu_centres", f"or clu_nbr_w hold a value beyond {MAX_VALUE:g} or NaN")
    _in(deg, "clu_deg", 0, k + 1)
    _in(nbr_id, "clu_nbr_id", -1, n)
    used = np.arange(k)[None, :] < deg[:, None]
    own = np.broadcast_to(np.arange(n)[:, None], nbr_id.shape)
    if np.any(nbr_id[used] < 0) or np.any(nbr_id[used] == own[used]):
        raise _fail("clu_nbr_id", "must name another centre in each of a centre's clu_deg slots")
    # links are kept both ways with one weight (the kernel sets and drops both)
    a, b, wt = own[used], nbr_id[used], nbr_w[used]
    fwd, back = np.lexsort((b, a)), np.lexsort((a, b))
    pairs = np.stack((a[fwd], b[fwd]))
    if np.any(np.all(pairs[:, 1:] == pairs[:, :-1], axis=0)):
        raise _fail("clu_nbr_id", "links two centres twice")
    if not (
        np.array_equal(pairs, np.stack((b[back], a[back]))) and np.array_equal(wt[fwd], wt[back])
    ):
        raise _fail("clu_nbr_id", "holds a link that its other centre does not hold back")


def _check_window(window: np.ndarray, dim: int | None, params: Params, modality: str) -> None:
    if window.size == 0:
        return
    smooth = params.modality(modality).preprocess.smooth
    if window.ndim != 2 or window.shape[0] > smooth or window.shape[1] != dim:
        raise _fail("pre_window", f"has the wrong shape {window.shape}")
    if not np.all(np.abs(window) <= MAX_VALUE):  # its mean is the clustering's next input
        raise _fail("pre_window", f"holds a value beyond {MAX_VALUE:g} or NaN")
