"""Edges (ALGORITHM §3): the activity one carries, creation and removal.

Each edge is on two doubly linked lists, its source's outputs and its
target's inputs, kept in creation order like the reference's Python lists;
freed slots are reused through a free list (``G_FREE``).
"""

from __future__ import annotations

import math

from .._jit import borrowing_kernel, inlined
from .layout import (
    _EXP_ZERO,
    EF_DELTA,
    EF_LAM,
    EF_OMEGA,
    EF_SIGMA,
    EF_TAU,
    EI_DST,
    EI_NEXT_IN,
    EI_NEXT_OUT,
    EI_PREV_IN,
    EI_PREV_OUT,
    EI_SRC,
    G_FREE,
    G_HWM,
    G_NCROSS,
    G_NEDGES,
    G_NFREE,
    P_LAMBDA0,
    P_MAXDELAY,
    P_OMEGAMIN,
    P_SIGMA0,
    P_SIGMAMIN,
    RF_ALPHA,
    RF_LATE,
    RF_T,
    RI_FIRST_IN,
    RI_FIRST_OUT,
    RI_MOD,
    RL_IN,
    RL_OUT,
)
from .readahead import _input_late, _keeps_late


@inlined
def _arrival(rf, ef, ei, e, t_dst, q_max):
    """Activity arriving over edge ``e`` at time ``t_dst`` (§3's bell);
    0.0 beyond exponent ``q_max``."""
    src = ei[EI_SRC, e]
    amp = rf[RF_ALPHA, src] * ef[EF_OMEGA, e]
    if amp == 0.0:
        return 0.0  # an inactive source: skip the exp (the product is 0 either way)
    dt = t_dst - rf[RF_T, src]
    z = ef[EF_TAU, e] * dt - ef[EF_DELTA, e]
    sig = ef[EF_SIGMA, e]
    zz, ss = z * z, 2.0 * sig * sig
    # q = zz / ss > q_max, without waiting on the division (both bounds have
    # room to spare for the rounding of either form)
    if zz > q_max * ss:
        return 0.0  # exp(-q) is exactly 0.0 in float64 (or, see P_QSKIP, as good as)
    return amp * math.exp(-(zz / ss))


@inlined
def _edge_activity(rf, ef, ei, e):
    """Activity arriving over edge ``e`` at its target's time."""
    return _arrival(rf, ef, ei, e, rf[RF_T, ei[EI_DST, e]], _EXP_ZERO)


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
    """Unlink edge ``e`` from both its lists and free its slot."""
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


@inlined
def _remove_decayed(ri, rl, ef, ei, gs, pf, members, start, count):
    """Remove the edges below ``ω_min`` that class block ``start``/``count``'s
    event decayed: its receptors' outputs and cross inputs."""
    for j in range(start, start + count):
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
