"""The temporal event graph (ALGORITHM §3–§5) as numba kernels.

Storage is records of fields, one 64-byte record per receptor or edge, each
on its own cache line and seen through two Fortran-order views of its
memory, float64 and int32: ``rf[RF_T, i]`` is the trigger time of receptor
``i``, ``ri[RI_CLS, i]`` its class; grown by doubling in :class:`GraphStore`.
An event visits a few dozen receptors and edges scattered over a big map and
waits on the memory for each: a visit costs one cache line, the fields it
reads sharing one (docs/performance.md).

- receptors ``rf``/``ri`` (4 floats, 8 ints) and their list tails ``rl``
  (int32, ``2 × cap``, read only to append an edge): local receptors and
  cross-mirror receptors alike (``RI_MOD`` ≥ 0 for a mirror). Creation poses
  are kept by the Learner, not here. Indices are int32: ``MAX_RECORDS``
  (2**31) receptors or edges at most, 137 GB of records;
- edges ``ef``/``ei`` (5 floats, 6 ints), each edge
  on two doubly linked lists, its source's outputs and its target's inputs,
  kept in creation order like the reference's Python lists; freed slots are
  reused through a free list;
- ``cls_tab`` (int64, ``4 × n_classes``): start, count and capacity of each
  class's block in ``members`` (int64), which lists the class's receptors in
  creation order, and the similarity of the class's last event (``cls_s``,
  a float64 view of row ``CT_S``): that is the stimulation ``s`` of every one
  of its receptors (step 2 stimulates all of them), kept once on the line the
  event reads anyway instead of in each record. A full block moves to the
  end of ``members`` with twice its capacity; ``gs[G_MEMBERS]`` is the end
  of the used part. The blocks are rebuilt from ``RI_CLS`` on restore
  (:func:`rebuild_members`);
- ``gs``/``gf``: the scalars of the procedure (event counter, continuity, the
  activity lists ``ACT`` and ``D``, the cross-edge bundles) at fixed offsets.

A receptor's record also holds ``RF_LATE``, a time after which none of its
internal input edges can reach it (see :func:`_late`): step 2 skips walking
the inputs of a receptor past it, which most receptors of a class are. It is
derived: kept up to date wherever an edge's timing or its source's time
changes, rebuilt on restore (:func:`rebuild_late`), never saved; kept and
read on maps below ``TOUCH_FROM`` receptors only.

Kernels take arrays and scalars only; :class:`GraphStore` unpacks the
parameters into ``pf``/``pi``. Every decision mirrors
:mod:`dtem.core.reference`, in the same order, so the floats agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ._jit import borrowing_kernel, inlined, kernel
from ._prefetch import prefetch, prefetch2
from .params import Params

# Receptor records: 8 words (64 bytes, one cache line) seen as float64
# (``rf``, words 0-3) and as int32 (``ri``, slots 8-15): all an event reads of
# a receptor, as a class member, as an edge's source or as a hypothesis. The
# list tails, read only to append an edge, are apart (``rl``, int32, 2 × cap).
# A receptor's stimulation is its class's (``cls_s``); RF_LATE is derived.
REC_WORDS = 8
RF_ALPHA, RF_T, RF_LATE, RF_N = range(4)  # RF_N: event count, exact as a float below 2**53
(
    RI_FIRST_IN,
    RI_FIRST_OUT,
    RI_MOD,
    RI_SENSORS,
    RI_CLS,
    RI_ID,
    RI_SEQ,
    RI_HASPOSE,
) = range(8, 16)
RL_IN, RL_OUT = range(2)
MAX_RECORDS = 2**31  # receptors or edges: their indices are int32
# where the receptor rows of the snapshot format (its version 2) live; its
# stimulation row is no record field (indexing with RF_S fails) but the
# receptor's class's entry of ``cls_s``
RF_S = "s"
SNAPSHOT_RF: tuple[int | str, ...] = (RF_ALPHA, RF_S, RF_T)
SNAPSHOT_RI = (
    ("ri", RI_CLS), ("rf", RF_N), ("ri", RI_ID), ("ri", RI_SEQ), ("ri", RI_MOD),
    ("ri", RI_FIRST_IN), ("rl", RL_IN), ("ri", RI_FIRST_OUT), ("rl", RL_OUT),
    ("ri", RI_SENSORS), ("ri", RI_HASPOSE),
)  # fmt: skip
# Edge records: 8 words (64 bytes, one cache line): float64 words (``ef``),
# and an int32 view (``ei``) whose fields follow the floats
EDGE_WORDS = 8
EF_DELTA, EF_SIGMA, EF_OMEGA, EF_LAM, EF_TAU = range(5)
NEF = 5
EI_SRC, EI_DST, EI_NEXT_IN, EI_PREV_IN, EI_NEXT_OUT, EI_PREV_OUT = range(10, 16)
EI_FIRST = EI_SRC
NEI = 6
# global int state
(
    G_NREC,
    G_NLOCAL,
    G_NEDGES,
    G_NCROSS,
    G_N,
    G_L,
    G_SEQ,
    G_ACT_N,
    G_DREAM_N,
    G_IMAG_ROW,
    G_NEXT_DST,
    G_FREE,
    G_HWM,
    G_NFREE,
    G_NMODS,
    G_MEMBERS,
) = range(16)
G_FIXED = 16
# class table rows
CT_START, CT_COUNT, CT_CAP, CT_S = range(4)  # CT_S: float64 bits
CT_FIRST_CAP = 4
# global float state
GF_H, GF_LAST_T, GF_NEXT_T, GF_NEXT_EXPECT = range(4)
NGF = 4
# float params
(
    P_CA,
    P_EPS,
    P_CR,
    P_AHIGH,
    P_ALOW,
    P_OMEGA0,
    P_LAMBDA0,
    P_SIGMA0,
    P_SIGMAMIN,
    P_PMAX,
    P_CD,
    P_CLAMBDA,
    P_CT,
    P_OMEGAMIN,
    P_KAPPA,
    P_CXD,
    P_DIM,
    P_MARGIN,
    P_MAXDELAY,
    P_QSKIP,
    P_LATE,
) = range(21)
# int params
(
    PI_M,
    PI_MPUB,
    PI_MAXIMAG,
    PI_B,
    PI_MAXMODS,
    PI_ANTIC,
    PI_OFF_ACT,
    PI_OFF_DREAM,
    PI_OFF_BUNDLE,
    PI_OFF_BUNDLE_N,
) = range(10)

# per-event output layout (see GraphStore.out_layout). Int row: the counts,
# then m_pub slots for each hypothesis field H_* (so that Python builds a
# hypothesis from the row alone: on a big map, looking its id up in Python
# lists costs a cache miss per field), then 2 per imagined event. Float row:
# continuity, m_pub activities, then 2 per imagined event.
OI_NHYP, OI_CREATED, OI_RECEPTORS, OI_EDGES, OI_NPRED = range(5)
OI_FIXED = 5
H_ROW, H_SENSORS, H_ID, H_SEQ, H_HASPOSE = range(5)
NH = 5
OF_H = 0
OF_FIXED = 1


# exp(-x) underflows to 0.0 beyond _EXP_ZERO, and 1 - exp(-x) rounds to 1.0
# beyond _EXP_ONE (exp(-x) < 2**-54): shortcuts that give the same floats.
_EXP_ZERO = 746.0
_EXP_ONE = 40.0


LATE_MARGIN = 1e-3
"""Relative room :func:`_late` leaves over the skip exponent's edge, far
beyond the rounding of either side's floats."""


def idle_input_skip(eps: float) -> float:
    """``P_QSKIP``: beyond this exponent an internal input edge's activity
    (at most ``exp(-q)``: source activity and weight are at most 1) is below
    a quarter of an ulp of ``eps``, so ``eps + m`` rounds to ``eps`` whether
    the edge counts or not: step 2 may skip its ``exp`` (one bit to spare)."""
    if eps <= 0.0:
        return _EXP_ZERO
    # from eps = 2**56 on, an activity of at most 1 is below a quarter ulp of
    # eps at any exponent: 0 then (not below, which P_LATE's sqrt refuses)
    return min(_EXP_ZERO, max(0.0, -math.log(eps) + 56.0 * math.log(2.0)))


# ------------------------------------------------------------------ output
@inlined
def _hypothesis_out(ri, out_i, m_pub, j, r):
    """Hypothesis ``j`` of an output row: receptor ``r``'s int fields."""
    base = OI_FIXED + j
    out_i[base + H_ROW * m_pub] = r
    out_i[base + H_SENSORS * m_pub] = ri[RI_SENSORS, r]
    out_i[base + H_ID * m_pub] = ri[RI_ID, r]
    out_i[base + H_SEQ * m_pub] = ri[RI_SEQ, r]
    out_i[base + H_HASPOSE * m_pub] = ri[RI_HASPOSE, r]


# ------------------------------------------------------------------ edges
@inlined
def _edge_activity(rf, ef, ei, e, q_max=_EXP_ZERO):
    """Activity arriving over edge ``e``; 0.0 beyond exponent ``q_max``."""
    src = ei[EI_SRC, e]
    amp = rf[RF_ALPHA, src] * ef[EF_OMEGA, e]
    if amp == 0.0:
        return 0.0  # an inactive source: skip the exp (the product is 0 either way)
    dst = ei[EI_DST, e]
    dt = rf[RF_T, dst] - rf[RF_T, src]
    z = ef[EF_TAU, e] * dt - ef[EF_DELTA, e]
    sig = ef[EF_SIGMA, e]
    zz, ss = z * z, 2.0 * sig * sig
    # q = zz / ss > q_max, without waiting on the division (both bounds have
    # room to spare for the rounding of either form)
    if zz > q_max * ss:
        return 0.0  # exp(-q) is exactly 0.0 in float64 (or, see P_QSKIP, as good as)
    return amp * math.exp(-(zz / ss))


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


@inlined
def _keeps_late(gs):
    """Whether ``RF_LATE`` is kept and read at this map's size (``TOUCH_FROM``)."""
    return gs[G_NREC] < TOUCH_FROM


@borrowing_kernel
def _create_edge(rf, ri, rl, ef, ei, gs, pf, a, b, omega):
    """``create_edge(a, b)`` of §3.1; returns the edge or -1."""
    if a == b or ri[RI_MOD, b] >= 0:
        return -1
    delta = rf[RF_T, b] - rf[RF_T, a]
    if abs(delta) > pf[P_MAXDELAY]:
        return -1  # no edge across a pause
    e = ri[RI_FIRST_OUT, a]
    while e >= 0:
        if ei[EI_DST, e] == b and abs(ef[EF_DELTA, e] - delta) < ef[EF_SIGMA, e]:
            return e
        e = ei[EI_NEXT_OUT, e]
    # allocate a slot
    if gs[G_FREE] >= 0:
        e = gs[G_FREE]
        gs[G_FREE] = ei[EI_NEXT_OUT, e]
        gs[G_NFREE] -= 1
    else:
        e = gs[G_HWM]
        gs[G_HWM] += 1
    ef[EF_DELTA, e] = delta
    ef[EF_SIGMA, e] = max(pf[P_SIGMA0] * abs(delta), pf[P_SIGMAMIN])
    ef[EF_OMEGA, e] = omega
    ef[EF_LAM, e] = pf[P_LAMBDA0]
    ef[EF_TAU, e] = 1.0
    ei[EI_SRC, e] = a
    ei[EI_DST, e] = b
    # append to a's outputs
    ei[EI_NEXT_OUT, e] = -1
    ei[EI_PREV_OUT, e] = rl[RL_OUT, a]
    if rl[RL_OUT, a] >= 0:
        ei[EI_NEXT_OUT, rl[RL_OUT, a]] = e
    else:
        ri[RI_FIRST_OUT, a] = e
    rl[RL_OUT, a] = e
    # append to b's inputs
    ei[EI_NEXT_IN, e] = -1
    ei[EI_PREV_IN, e] = rl[RL_IN, b]
    if rl[RL_IN, b] >= 0:
        ei[EI_NEXT_IN, rl[RL_IN, b]] = e
    else:
        ri[RI_FIRST_IN, b] = e
    rl[RL_IN, b] = e
    if ri[RI_MOD, a] >= 0:
        gs[G_NCROSS] += 1
    else:
        gs[G_NEDGES] += 1
    if _keeps_late(gs):
        rf[RF_LATE, b] = max(rf[RF_LATE, b], _input_late(rf, ri, ef, pf, e, a))
    return e


@borrowing_kernel
def _remove_edge(ri, rl, ei, gs, e):
    a = ei[EI_SRC, e]
    b = ei[EI_DST, e]
    nxt, prv = ei[EI_NEXT_OUT, e], ei[EI_PREV_OUT, e]
    if prv >= 0:
        ei[EI_NEXT_OUT, prv] = nxt
    else:
        ri[RI_FIRST_OUT, a] = nxt
    if nxt >= 0:
        ei[EI_PREV_OUT, nxt] = prv
    else:
        rl[RL_OUT, a] = prv
    nxt, prv = ei[EI_NEXT_IN, e], ei[EI_PREV_IN, e]
    if prv >= 0:
        ei[EI_NEXT_IN, prv] = nxt
    else:
        ri[RI_FIRST_IN, b] = nxt
    if nxt >= 0:
        ei[EI_PREV_IN, nxt] = prv
    else:
        rl[RL_IN, b] = prv
    if ri[RI_MOD, a] >= 0:
        gs[G_NCROSS] -= 1
    else:
        gs[G_NEDGES] -= 1
    ei[EI_SRC, e] = -1
    ei[EI_DST, e] = -1
    ei[EI_NEXT_OUT, e] = gs[G_FREE]
    gs[G_FREE] = e
    gs[G_NFREE] += 1


# --------------------------------------------------------------- activity
@inlined
def _stimulate(rf, ri, ef, ei, gs, pf, r, s, xmax, decay, alpha_idle):
    """Activity of receptor ``r`` under stimulation ``s`` (§3.1 step 2).

    With ``decay``, cross edges into ``r`` that stay below ``alpha_low`` decay
    in the same pass (their activity is already known). Returns ``(alpha,
    e_star, sensors, dropped)``; ``e_star`` is -1 when no internal input edge
    is active, ``dropped`` tells that an edge fell below ``omega_min``.

    Most receptors of a class stand for other places: no input arrives, their
    energy is recharged, and their activity is ``alpha_idle`` (the same
    expression with ``m = x = 0``, ``f = 1``, computed once per event). An
    internal edge whose activity could not change ``eps + m`` is not computed
    (``P_QSKIP``); it could not have been ``e_star`` either: its arrival is
    more than 9σ off, where step 2 leaves τ alone.
    """
    n_mods = gs[G_NMODS]
    for q in range(n_mods):
        xmax[q] = 0.0
    m = 0.0
    e_star = -1
    dropped = False
    q_skip = pf[P_QSKIP]
    e = ri[RI_FIRST_IN, r]
    while e >= 0:
        mod = ri[RI_MOD, ei[EI_SRC, e]]
        if mod >= 0:
            a = _edge_activity(rf, ef, ei, e)
            if a > xmax[mod]:
                xmax[mod] = a
            if decay and a < pf[P_ALOW]:
                ef[EF_OMEGA, e] -= s * ef[EF_LAM, e] * pf[P_CXD] * ef[EF_OMEGA, e]
                dropped |= ef[EF_OMEGA, e] < pf[P_OMEGAMIN]
        else:
            a = _edge_activity(rf, ef, ei, e, q_skip)
            if a > m:
                m = a
                e_star = e
        e = ei[EI_NEXT_IN, e]
    total = 0.0
    sensors = 1
    for q in range(n_mods):
        total += xmax[q]
        if xmax[q] > pf[P_ALOW]:
            sensors += 1
    x = min(pf[P_KAPPA], total)
    rest = pf[P_CR] * (gs[G_N] - rf[RF_N, r])
    return _charged_activity(pf, s, rest, m, x, alpha_idle), e_star, sensors, dropped


@inlined
def _charged_activity(pf, s, rest, m, x, alpha_idle):
    """``_activity`` with the firing energy of ``rest`` (``c_r`` × events since
    the receptor last fired); ``alpha_idle`` when that is full and no input
    arrives."""
    if rest > _EXP_ONE and m == 0.0 and x == 0.0:
        return alpha_idle
    f = 1.0 if rest > _EXP_ONE else 1.0 - math.exp(-rest)
    return _activity(pf, s, f, m, x)


@inlined
def _activity(pf, s, f, m, x):
    """Step 2's activity from stimulation ``s``, firing energy ``f``, internal
    input ``m`` and cross input ``x``."""
    return 1.0 - math.exp(-s * f * (1.0 + pf[P_CA]) * (pf[P_EPS] + m + x))


@inlined
def _idle_activity(pf, s):
    """``_stimulate``'s activity with no input and full energy."""
    return _activity(pf, s, 1.0, 0.0, 0.0)


@inlined
def _insert_act(rf, gs, pi, r):
    off = pi[PI_OFF_ACT]
    n = gs[G_ACT_N]
    alpha = rf[RF_ALPHA, r]
    if n == pi[PI_M] and rf[RF_ALPHA, gs[off + n - 1]] >= alpha:
        return  # full, and sorted: it would go after the last
    i = 0
    while i < n and rf[RF_ALPHA, gs[off + i]] >= alpha:
        i += 1
    if i >= pi[PI_M]:
        return
    last = min(n, pi[PI_M] - 1)
    j = last
    while j > i:
        gs[off + j] = gs[off + j - 1]
        j -= 1
    gs[off + i] = r
    gs[G_ACT_N] = min(n + 1, pi[PI_M])


@inlined
def _in_act(gs, pi, r):
    off = pi[PI_OFF_ACT]
    for i in range(gs[G_ACT_N]):
        if gs[off + i] == r:
            return True
    return False


@borrowing_kernel
def _schedule(rf, ri, ef, ei, gs, gf, pf, pi):
    """Earliest anticipated event after the last one (§4)."""
    gs[G_NEXT_DST] = -1
    gf[GF_NEXT_T] = math.nan
    if pi[PI_ANTIC] == 0 or gs[G_IMAG_ROW] >= pi[PI_MAXIMAG]:
        return
    best = math.inf
    n_act = gs[G_ACT_N]
    for k in range(n_act + gs[G_DREAM_N]):
        if k < n_act:
            src = gs[pi[PI_OFF_ACT] + k]
        else:
            src = gs[pi[PI_OFF_DREAM] + k - n_act]
        e = ri[RI_FIRST_OUT, src]
        while e >= 0:
            dst = ei[EI_DST, e]
            if not _in_act(gs, pi, dst):
                expect = rf[RF_T, src] + ef[EF_DELTA, e] / ef[EF_TAU, e]
                trigger = (
                    rf[RF_T, src]
                    + (ef[EF_DELTA, e] + pf[P_MARGIN] * ef[EF_SIGMA, e]) / ef[EF_TAU, e]
                )
                if expect > gf[GF_LAST_T] and trigger < best:
                    best = trigger
                    gs[G_NEXT_DST] = dst
                    gf[GF_NEXT_EXPECT] = expect
            e = ei[EI_NEXT_OUT, e]
    if gs[G_NEXT_DST] >= 0:
        gf[GF_NEXT_T] = best


@borrowing_kernel
def _imagine(rf, ri, ef, ei, gs, gf, pf, pi, xmax):
    """Imagine the scheduled event; returns ``(t, receptor, activity, kept)``."""
    ta = gf[GF_NEXT_EXPECT]
    r = gs[G_NEXT_DST]
    rf[RF_T, r] = ta
    e = ri[RI_FIRST_OUT, r] if _keeps_late(gs) else -1
    while e >= 0:  # r's outputs count again from ta on
        d = ei[EI_DST, e]
        rf[RF_LATE, d] = max(rf[RF_LATE, d], _late(rf, ef, pf, e, r))
        e = ei[EI_NEXT_OUT, e]
    alpha, _e, _s, _d = _stimulate(
        rf, ri, ef, ei, gs, pf, r, 1.0, xmax, False, _idle_activity(pf, 1.0)
    )
    rf[RF_ALPHA, r] = alpha / pf[P_DIM]
    kept = rf[RF_ALPHA, r] > pf[P_ALOW]
    if kept:
        off = pi[PI_OFF_DREAM]
        present = False
        for i in range(gs[G_DREAM_N]):
            if gs[off + i] == r:
                present = True
        if not present:
            gs[off + gs[G_DREAM_N]] = r
            gs[G_DREAM_N] += 1
    gf[GF_LAST_T] = ta
    gs[G_IMAG_ROW] += 1
    _schedule(rf, ri, ef, ei, gs, gf, pf, pi)
    return ta, r, rf[RF_ALPHA, r], kept


# ---------------------------------------------------------------- classes
@borrowing_kernel
def members_needed(cls_tab, k):
    """Room in ``members`` that adding a receptor to class ``k`` may take."""
    cap = cls_tab[CT_CAP, k] if k < cls_tab.shape[1] else 0
    return max(2 * cap, CT_FIRST_CAP)


@borrowing_kernel
def _join_class(cls_tab, members, gs, k, r):
    """Append receptor ``r`` to class ``k``, moving a full block to the end."""
    count = cls_tab[CT_COUNT, k]
    if count == cls_tab[CT_CAP, k]:
        cap = max(2 * count, CT_FIRST_CAP)
        start = gs[G_MEMBERS]
        for j in range(count):
            members[start + j] = members[cls_tab[CT_START, k] + j]
        cls_tab[CT_START, k] = start
        cls_tab[CT_CAP, k] = cap
        gs[G_MEMBERS] = start + cap
    members[cls_tab[CT_START, k] + count] = r
    cls_tab[CT_COUNT, k] = count + 1


@kernel
def rebuild_members(ri, n, cls_tab, members):
    """Class blocks as the event stream built them: local receptors joined
    their class in storage (= creation) order. Returns the used length."""
    used = 0
    gs = np.zeros(G_FIXED, dtype=np.int64)
    for r in range(n):
        k = ri[RI_CLS, r]
        if ri[RI_MOD, r] < 0 and k >= 0:
            if used + members_needed(cls_tab, k) > members.shape[0]:
                return -1
            _join_class(cls_tab, members, gs, k, r)
            used = gs[G_MEMBERS]
    return used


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


TOUCH_FROM = 16_384
"""Receptors from which an event first reads ahead (``_touch``): a smaller
map (with its edges, under 2 MB) stays in a core's cache, where reading
twice costs more than it saves, and there step 2 skips the receptors past
their ``RF_LATE`` instead. On a bigger map keeping ``RF_LATE`` costs a miss
on each output's target, more than the skip saves (docs/performance.md):
from this size on it is neither kept nor read. Maps only grow, so a value
not kept is never read again."""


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


# ------------------------------------------------------------------ §3.1
@inlined
def _event(
    rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, t, k, s, has_pose, out_i, out_f
):
    gs[G_N] += 1
    n_ev = gs[G_N]
    off_act = pi[PI_OFF_ACT]
    o0 = gs[off_act] if gs[G_ACT_N] > 0 else -1
    gs[G_ACT_N] = 0
    gs[G_DREAM_N] = 0
    gs[G_IMAG_ROW] = 0
    a_high = pf[P_AHIGH]
    a_low = pf[P_ALOW]
    # 2. stimulate every receptor of class k
    dropped = False
    start = cls_tab[CT_START, k] if k < cls_tab.shape[1] else 0
    count = cls_tab[CT_COUNT, k] if k < cls_tab.shape[1] else 0
    keep_late = _keeps_late(gs)
    if not keep_late:
        # the sum goes to scratch that _stimulate resets: it only keeps the loads
        xmax[0] = _touch(rf, ri, ef, ei, members, start, count)
    alpha_idle = _idle_activity(pf, s)
    late_c = pf[P_LATE]
    if k < cls_tab.shape[1]:
        cls_tab.view(np.float64)[CT_S, k] = s  # every receptor of class k: its stimulation
    # loop invariants in locals: stores to gs, rf and ef inside the loop could
    # alias pf or gs for all numba knows, so it would reload them every time
    c_r, c_d, omega_min, m_keep = pf[P_CR], pf[P_CD], pf[P_OMEGAMIN], pi[PI_M]
    late_now = t + 1e-12 * abs(t)
    act_floor = -math.inf  # the last activity of a full ACT: nothing at or below it joins
    for j in range(start, start + count):
        r = members[j]
        if keep_late and j + 2 < start + count:
            # what _touch reads ahead on a big map: here the first output of
            # the receptor after next (its record came with the read-ahead)
            e_ahead = ri[RI_FIRST_OUT, members[j + 2]]
            if e_ahead >= 0:
                prefetch2(ef, 0, e_ahead)
        rf[RF_T, r] = t
        if keep_late and t > rf[RF_LATE, r]:
            # no input can reach r (``_late``): what _stimulate would find
            e_star = -1
            sensors = 1
            alpha = _charged_activity(pf, s, c_r * (n_ev - rf[RF_N, r]), 0.0, 0.0, alpha_idle)
        else:
            alpha, e_star, sensors, dropped_in = _stimulate(
                rf, ri, ef, ei, gs, pf, r, s, xmax, True, alpha_idle
            )
            dropped |= dropped_in
        rf[RF_ALPHA, r] = alpha
        ri[RI_SENSORS, r] = sensors
        if alpha > a_high:
            rf[RF_N, r] = n_ev
        tau_new = 1.0
        if e_star >= 0 and alpha > a_low:
            dt = rf[RF_T, ei[EI_DST, e_star]] - rf[RF_T, ei[EI_SRC, e_star]]
            if abs(ef[EF_TAU, e_star] * dt - ef[EF_DELTA, e_star]) >= 3.0 * ef[EF_SIGMA, e_star]:
                pass  # only an edge hit within 3σ says how fast we go
            elif dt > 0.0:
                tau_new = ef[EF_TAU, e_star] + pf[P_CT] * (
                    ef[EF_DELTA, e_star] / dt - ef[EF_TAU, e_star]
                )
            else:
                tau_new = ef[EF_TAU, e_star]
        tau_out = tau_new if alpha > a_low else 1.0
        # r's outputs count again from t on: their targets' RF_LATE is _late's,
        # with the division by τ, the same for all of them, done once
        if tau_out > 0.0:
            inv_tau, late_t = 1.0 / tau_out, late_now
        else:
            inv_tau, late_t = 0.0, math.inf
        e = ri[RI_FIRST_OUT, r]
        while e >= 0:
            ef[EF_TAU, e] = tau_out
            ef[EF_OMEGA, e] -= s * ef[EF_LAM, e] * c_d * ef[EF_OMEGA, e]
            dropped |= ef[EF_OMEGA, e] < omega_min
            if keep_late:
                d = ei[EI_DST, e]
                late = late_t + (ef[EF_DELTA, e] + late_c * ef[EF_SIGMA, e]) * inv_tau
                rf[RF_LATE, d] = max(rf[RF_LATE, d], late)
            e = ei[EI_NEXT_OUT, e]
        if alpha > a_low and not act_floor >= alpha:
            _insert_act(rf, gs, pi, r)
            if gs[G_ACT_N] == m_keep:  # entries keep their activity through step 2
                act_floor = rf[RF_ALPHA, gs[off_act + m_keep - 1]]
    a0 = gs[off_act] if gs[G_ACT_N] > 0 else -1
    # 3. adaptation of the winner's input edges
    if a0 >= 0:
        late = -math.inf  # A0's inputs move: its RF_LATE anew
        e = ri[RI_FIRST_IN, a0]
        while e >= 0:
            a = _edge_activity(rf, ef, ei, e)
            g = ef[EF_LAM, e] * s * a
            dt = rf[RF_T, a0] - rf[RF_T, ei[EI_SRC, e]]
            delta = ef[EF_DELTA, e]
            sigma = ef[EF_SIGMA, e]
            sigma += g * (abs(dt - delta) + abs(delta) * pf[P_PMAX] - sigma)
            ef[EF_SIGMA, e] = max(sigma, pf[P_SIGMAMIN])
            ef[EF_DELTA, e] = delta + g * (ef[EF_TAU, e] * dt - delta)
            ef[EF_OMEGA, e] += g * (1.0 - ef[EF_OMEGA, e])
            ef[EF_LAM, e] -= s * a * pf[P_CLAMBDA] * ef[EF_LAM, e]
            if keep_late:
                late = max(late, _input_late(rf, ri, ef, pf, e, ei[EI_SRC, e]))
            e = ei[EI_NEXT_IN, e]
        if keep_late:
            rf[RF_LATE, a0] = late
    # 4. continuity
    linked = False
    if a0 >= 0 and o0 >= 0:
        e = ri[RI_FIRST_OUT, o0]
        while e >= 0:
            if ei[EI_DST, e] == a0:
                linked = True
                break
            e = ei[EI_NEXT_OUT, e]
    if linked:
        gf[GF_H] = (1.0 + gf[GF_H]) / 2.0
    else:
        gf[GF_H] = gf[GF_H] / 2.0
        if a0 >= 0 and o0 >= 0 and rf[RF_ALPHA, a0] > a_high and rf[RF_ALPHA, o0] > a_high:
            _create_edge(rf, ri, rl, ef, ei, gs, pf, o0, a0, rf[RF_ALPHA, a0])
    # 5. acquisition; a pause longer than max_delay ends the run
    created = -1
    if gs[G_L] >= 0 and t - rf[RF_T, gs[G_L]] > pf[P_MAXDELAY]:
        gs[G_L] = -1
    if s > a_high:
        if a0 >= 0 and rf[RF_ALPHA, a0] >= a_high:
            if gs[G_L] >= 0:
                _create_edge(rf, ri, rl, ef, ei, gs, pf, gs[G_L], a0, pf[P_OMEGA0])
            gs[G_L] = -1
        else:
            if gs[G_L] < 0:
                gs[G_SEQ] += 1
            created = gs[G_NREC]
            gs[G_NREC] += 1
            c = created
            rf[RF_ALPHA, c] = 0.0
            rf[RF_T, c] = t
            rf[RF_LATE, c] = -math.inf  # no inputs yet
            ri[RI_CLS, c] = k
            rf[RF_N, c] = n_ev
            ri[RI_ID, c] = gs[G_NLOCAL]
            ri[RI_SEQ, c] = gs[G_SEQ]
            ri[RI_MOD, c] = -1
            ri[RI_FIRST_IN, c] = -1
            rl[RL_IN, c] = -1
            ri[RI_FIRST_OUT, c] = -1
            rl[RL_OUT, c] = -1
            ri[RI_SENSORS, c] = 1
            ri[RI_HASPOSE, c] = has_pose  # the pose itself is the Learner's
            _join_class(cls_tab, members, gs, k, c)
            gs[G_NLOCAL] += 1
            if gs[G_L] >= 0:
                _create_edge(rf, ri, rl, ef, ei, gs, pf, gs[G_L], c, pf[P_OMEGA0])
            if o0 >= 0 and rf[RF_ALPHA, o0] >= a_high:
                _create_edge(rf, ri, rl, ef, ei, gs, pf, o0, c, pf[P_OMEGA0])
            gs[G_L] = c
    # 6. cross edges from the remembered mirrors (§5) into the receptor that
    # stands for this event: A0 if recognised, else the new one
    target = created if created >= 0 else a0
    if target >= 0:
        nb = pi[PI_B]
        for mod in range(gs[G_NMODS]):
            cnt = gs[pi[PI_OFF_BUNDLE_N] + mod]
            for j in range(cnt):
                mirror = gs[pi[PI_OFF_BUNDLE] + mod * nb + j]
                _create_edge(rf, ri, rl, ef, ei, gs, pf, mirror, target, pf[P_OMEGA0])
            gs[pi[PI_OFF_BUNDLE_N] + mod] = 0
    # remove decayed edges below omega_min: outputs and cross inputs of class k
    for j in range(start, start + count if dropped else start):
        r = members[j]
        e = ri[RI_FIRST_OUT, r]
        while e >= 0:
            nxt = ei[EI_NEXT_OUT, e]
            if ef[EF_OMEGA, e] < pf[P_OMEGAMIN]:
                _remove_edge(ri, rl, ei, gs, e)
            e = nxt
        e = ri[RI_FIRST_IN, r]
        while e >= 0:
            nxt = ei[EI_NEXT_IN, e]
            if ri[RI_MOD, ei[EI_SRC, e]] >= 0 and ef[EF_OMEGA, e] < pf[P_OMEGAMIN]:
                _remove_edge(ri, rl, ei, gs, e)
            e = nxt
    gf[GF_LAST_T] = t
    _schedule(rf, ri, ef, ei, gs, gf, pf, pi)
    # outputs
    m_pub = pi[PI_MPUB]
    nh = min(gs[G_ACT_N], m_pub)
    out_i[OI_NHYP] = nh
    out_i[OI_CREATED] = created
    out_i[OI_RECEPTORS] = gs[G_NLOCAL]
    out_i[OI_EDGES] = gs[G_NEDGES]
    out_f[OF_H] = gf[GF_H]
    for j in range(nh):
        rr = gs[off_act + j]
        _hypothesis_out(ri, out_i, m_pub, j, rr)
        out_f[OF_FIXED + j] = rf[RF_ALPHA, rr]


@inlined
def _feed(
    rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, t, k, s, has_pose, out_i, out_f
):
    """One event, after imagining the anticipated events due strictly before
    its time (§4, written to its output row); False, untouched, when the
    storage lacks room for it."""
    need_edges = 3 + gs[G_NMODS] * pi[PI_B]
    if (
        k >= cls_tab.shape[1]
        or gs[G_NREC] + 1 > rf.shape[1]
        or ef.shape[1] - gs[G_HWM] + gs[G_NFREE] < need_edges
        or gs[G_MEMBERS] + members_needed(cls_tab, k) > members.shape[0]
    ):
        return False
    m_pub = pi[PI_MPUB]
    pred_i = OI_FIXED + NH * m_pub
    pred_f = OF_FIXED + m_pub
    npred = 0
    while gs[G_NEXT_DST] >= 0 and gf[GF_NEXT_T] < t:
        ta, rr, act, kept = _imagine(rf, ri, ef, ei, gs, gf, pf, pi, xmax)
        out_f[pred_f + 2 * npred] = ta
        out_f[pred_f + 2 * npred + 1] = act
        out_i[pred_i + 2 * npred] = rr
        out_i[pred_i + 2 * npred + 1] = 1 if kept else 0
        npred += 1
    out_i[OI_NPRED] = npred
    _event(
        rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, t, k, s, has_pose, out_i, out_f
    )
    return True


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


@borrowing_kernel
def feed_events_kernel(
    rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, ts, ks, ss, has_pose, out_i, out_f
):
    """Process events in order until done or out of room; returns how many.
    ``xmax`` is scratch of ``max_modalities`` floats."""
    for i in range(ts.shape[0]):
        _read_ahead(rf, cls_tab, members, ks, i)
        if not _feed(
            rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, ts[i], ks[i], ss[i],
            has_pose[i], out_i[i], out_f[i],
        ):  # fmt: skip
            return i
    return ts.shape[0]


@borrowing_kernel
def feed_one_kernel(
    rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, t, k, s, has_pose, out_i, out_f
):
    """One event from scalars (the per-call path: no input arrays to fill)."""
    return _feed(
        rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, t, k, s, has_pose, out_i, out_f
    )


@borrowing_kernel
def nearby_kernel(
    rf, ri, ef, ei, cls_tab, members, pf, pi, t, near_k, near_d, radius, damp, out_i, out_f
):
    """Nearby answers into an event's output row (see ``_Graph.nearby`` of the
    reference): receptors of the clusters ``near_k`` at distances ``near_d``,
    scored as if their class had fired at ``t``; the graph is only read."""
    m_pub = pi[PI_MPUB]
    nh = 0
    for q in range(near_k.shape[0]):
        k = near_k[q]
        z = near_d[q] / radius
        s = math.exp(-(z * z))
        for j in range(cls_tab[CT_START, k], cls_tab[CT_START, k] + cls_tab[CT_COUNT, k]):
            r = members[j]
            m = 0.0
            e = ri[RI_FIRST_IN, r]
            while e >= 0:
                src = ei[EI_SRC, e]
                if ri[RI_MOD, src] < 0 and rf[RF_ALPHA, src] > 0.0:
                    dz = ef[EF_TAU, e] * (t - rf[RF_T, src]) - ef[EF_DELTA, e]
                    sig = ef[EF_SIGMA, e]
                    x = (dz * dz) / (2.0 * sig * sig)
                    if x <= _EXP_ZERO:
                        a = rf[RF_ALPHA, src] * ef[EF_OMEGA, e] * math.exp(-x)
                        if a > m:
                            m = a
                e = ei[EI_NEXT_IN, e]
            alpha = (1.0 - math.exp(-s * (1.0 + pf[P_CA]) * (pf[P_EPS] + m))) / damp
            # keep the best m_pub, by activity, then creation order
            i = 0
            while i < nh and (
                out_f[OF_FIXED + i] > alpha
                or (out_f[OF_FIXED + i] == alpha and out_i[OI_FIXED + i] < r)
            ):
                i += 1
            if i >= m_pub:
                continue
            last = min(nh, m_pub - 1)
            while last > i:
                out_f[OF_FIXED + last] = out_f[OF_FIXED + last - 1]
                out_i[OI_FIXED + last] = out_i[OI_FIXED + last - 1]
                last -= 1
            out_f[OF_FIXED + i] = alpha
            out_i[OI_FIXED + i] = r
            nh = min(nh + 1, m_pub)
    for j in range(nh):
        _hypothesis_out(ri, out_i, m_pub, j, out_i[OI_FIXED + j])
    out_i[OI_NHYP] = nh


@borrowing_kernel
def anticipate_kernel(rf, ri, ef, ei, gs, gf, pf, pi, xmax, now):
    """Imagine the scheduled event if it is due before ``now``."""
    if gs[G_NEXT_DST] < 0 or not gf[GF_NEXT_T] < now:
        return False, 0.0, -1, 0.0, False
    ta, r, act, kept = _imagine(rf, ri, ef, ei, gs, gf, pf, pi, xmax)
    return True, ta, r, act, kept


# --------------------------------------------------------------- storage
_A = np.ndarray
_Arrays = tuple[_A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A]


class GraphStore:
    """The graph's arrays, their growth, and the parameter arrays of the kernels."""

    def __init__(self, p: Params, rec_cap: int = 64, edge_cap: int = 128) -> None:
        self.p = p
        self.pf = np.array(
            [
                p.c_a,
                p.eps,
                p.c_r,
                p.alpha_high,
                p.alpha_low,
                p.omega_0,
                p.lambda_0,
                p.sigma_0,
                p.sigma_min,
                p.p_max,
                p.c_d,
                p.c_lambda,
                p.c_t,
                p.omega_min,
                p.kappa_x,
                p.c_xd,
                p.d_im,
                p.anticipation_margin,
                p.max_delay,
                idle_input_skip(p.eps),
                math.sqrt(2.0 * idle_input_skip(p.eps)) * (1.0 + LATE_MARGIN),
            ],
            dtype=np.float64,
        )
        off_act = G_FIXED
        off_dream = off_act + p.m_keep
        off_bundle = off_dream + p.max_imagined + 1
        off_bundle_n = off_bundle + p.max_modalities * p.bundle
        self.pi = np.array(
            [
                p.m_keep,
                p.m_pub,
                p.max_imagined,
                p.bundle,
                p.max_modalities,
                int(p.anticipation),
                off_act,
                off_dream,
                off_bundle,
                off_bundle_n,
            ],
            dtype=np.int64,
        )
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
        need = self.n_receptors + receptors
        if max(need, int(self.gs[G_HWM]) + edges) > MAX_RECORDS:
            raise OverflowError(f"a map holds at most {MAX_RECORDS} receptors and edges")
        if need > self.rf.shape[1]:
            cap = _doubled(self.rf.shape[1], need)
            self.rf, self.ri = _widened(self.rf, cap, _receptor_records)
            self.rl = _widen(self.rl, cap, -1)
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
