"""What an event reads before it needs it, and what it may skip reading.

Two regimes, by map size (``TOUCH_FROM``):

- a small map stays in a core's cache; there each receptor keeps
  ``RF_LATE``, a time after which none of its internal input edges can reach
  it (:func:`_late`), and step 2 skips walking the inputs of a receptor past
  it, which most receptors of a class are. It is derived: kept up to date
  wherever an edge's timing or its source's time changes, rebuilt on restore
  (:func:`rebuild_late`), never saved;
- on a big map every link of an event's chains is a miss: :func:`_read_ahead`
  asks for the next events' first links while one runs, and :func:`_touch`
  reads a class's chains a link at a time for all its receptors at once.
"""

from __future__ import annotations

import math

from .._jit import inlined, kernel
from .._prefetch import prefetch, prefetch2
from .layout import (
    CT_COUNT,
    CT_START,
    EF_DELTA,
    EF_SIGMA,
    EF_TAU,
    EI_DST,
    EI_NEXT_IN,
    EI_NEXT_OUT,
    EI_SRC,
    G_HWM,
    G_NREC,
    P_LATE,
    RF_ALPHA,
    RF_LATE,
    RF_T,
    RI_FIRST_IN,
    RI_FIRST_OUT,
    RI_MOD,
)

TOUCH_FROM = 16_384
"""Receptors from which an event first reads ahead (``_touch``): a smaller
map (with its edges, under 2 MB) stays in a core's cache, where reading
twice costs more than it saves, and there step 2 skips the receptors past
their ``RF_LATE`` instead. On a bigger map keeping ``RF_LATE`` costs a miss
on each output's target, more than the skip saves (docs/performance.md):
from this size on it is neither kept nor read. Maps only grow, so a value
not kept is never read again."""

LATE_MARGIN = 1e-3
"""Relative room :func:`_late` leaves over the skip exponent's edge, far
beyond the rounding of either side's floats."""


# ----------------------------------------------------------------- RF_LATE
@inlined
def _keeps_late(gs):
    """Whether ``RF_LATE`` is kept and read at this map's size (``TOUCH_FROM``)."""
    return gs[G_NREC] < TOUCH_FROM


@inlined
def _late(rf, ef, pf, e, src):
    """When edge ``e`` from ``src`` stops counting for its target.

    Step 2 skips an internal input edge whose exponent is past ``P_QSKIP``,
    i.e. once ``τ·(t − t_src) − δ > √(2·P_QSKIP)·σ`` (``P_LATE`` is that
    factor with ``LATE_MARGIN`` to spare); for τ > 0 that holds for every
    ``t`` after ``t_src + (δ + P_LATE·σ)/τ``, plus an absolute term for the
    rounding of ``t − t_src`` on large clocks. Infinite when τ is not
    positive: no time is safe then.
    """
    tau = ef[EF_TAU, e]
    if not tau > 0.0:
        return math.inf
    t0 = rf[RF_T, src]
    return t0 + (ef[EF_DELTA, e] + pf[P_LATE] * ef[EF_SIGMA, e]) / tau + 1e-12 * abs(t0)


@inlined
def _input_late(rf, ri, ef, pf, e, src):
    """``_late`` of input edge ``e``, infinite from a mirror: a receptor with
    cross inputs is always walked (they decay on every visit)."""
    return math.inf if ri[RI_MOD, src] >= 0 else _late(rf, ef, pf, e, src)


@kernel
def rebuild_late(rf, ri, ef, ei, gs, pf):
    """``RF_LATE`` of every receptor from its input edges (``_late``; a
    receptor with cross inputs is always walked)."""
    for r in range(gs[G_NREC]):
        rf[RF_LATE, r] = -math.inf
    for e in range(gs[G_HWM]):
        a = ei[EI_SRC, e]
        if a < 0:
            continue  # a free slot
        b = ei[EI_DST, e]
        rf[RF_LATE, b] = max(rf[RF_LATE, b], _input_late(rf, ri, ef, pf, e, a))


# -------------------------------------------------------------- read-ahead
@inlined
def _touch(rf, ri, ef, ei, members, start, count):
    """Read what step 2 will read, for all receptors of the class at once.

    The receptors lie scattered over the map; step 2 visits them one after
    the other and each visit waits on a chain of misses (receptor → its input
    edge → the edge's source). Here the chains are read a link at a time for
    all receptors (their records, then their first edges, then the rest), so
    that the loads of one stage do not depend on each other and the memory
    system serves them together; step 2 then runs from cache. The sum only
    keeps the loads alive.
    """
    acc = 0.0
    for j in range(start, start + count):
        acc += rf[RF_T, members[j]]  # what step 2 reads of a receptor is one line
    for j in range(start, start + count):
        r = members[j]
        e = ri[RI_FIRST_IN, r]
        if e >= 0:
            acc += ef[EF_DELTA, e]  # an edge is one line
        e = ri[RI_FIRST_OUT, r]
        if e >= 0:
            acc += ef[EF_DELTA, e]
    for j in range(start, start + count):
        r = members[j]
        e = ri[RI_FIRST_IN, r]
        while e >= 0:
            acc += rf[RF_ALPHA, ei[EI_SRC, e]]
            e = ei[EI_NEXT_IN, e]
        e = ri[RI_FIRST_OUT, r]
        while e >= 0:  # walking the list is enough to bring its edges in
            e = ei[EI_NEXT_OUT, e]
    return acc


@inlined
def _read_ahead(rf, cls_tab, members, ks, i):
    """Ask, while event ``i`` runs, for the first links of the next events'
    chains (class entry → class block → receptor records), one link an event
    further ahead each: on a map bigger than the caches every link is a miss
    the event would otherwise wait on (docs/performance.md). Only reads."""
    n_ev, n_cls = ks.shape[0], cls_tab.shape[1]
    if i + 3 < n_ev and ks[i + 3] < n_cls:
        prefetch2(cls_tab, 0, ks[i + 3])
    if i + 2 < n_ev and ks[i + 2] < n_cls:
        k = ks[i + 2]
        count = cls_tab[CT_COUNT, k]
        if count > 0:
            prefetch(members, cls_tab[CT_START, k])
            prefetch(members, cls_tab[CT_START, k] + count - 1)
    if i + 1 < n_ev and ks[i + 1] < n_cls:
        k = ks[i + 1]
        start = cls_tab[CT_START, k]
        for j in range(start, start + cls_tab[CT_COUNT, k]):
            prefetch2(rf, 0, members[j])


@inlined
def _outputs_late(rf, ri, ef, ei, gs, pf, r):
    """``r`` fired anew: its outputs count again from its time on, so their
    targets' ``RF_LATE`` may move later (kept on small maps only)."""
    e = ri[RI_FIRST_OUT, r] if _keeps_late(gs) else -1
    while e >= 0:
        d = ei[EI_DST, e]
        rf[RF_LATE, d] = max(rf[RF_LATE, d], _late(rf, ef, pf, e, r))
        e = ei[EI_NEXT_OUT, e]
