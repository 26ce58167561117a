"""Anticipation (ALGORITHM §4): the schedule of the next expected event and
imagining it when it does not come.

The imagined list ``D`` lives in ``gs`` from ``pi[PI_OFF_DREAM]`` on
(``gs[G_DREAM_N]`` receptors); the schedule is ``gs[G_NEXT_DST]`` due at
``gf[GF_NEXT_T]``, expected at ``gf[GF_NEXT_EXPECT]``.
"""

from __future__ import annotations

import math

from .._jit import borrowing_kernel
from .activity import _idle_activity, _in_act, _stimulate
from .layout import (
    EF_DELTA,
    EF_SIGMA,
    EF_TAU,
    EI_DST,
    EI_NEXT_OUT,
    G_ACT_N,
    G_DREAM_N,
    G_IMAG_ROW,
    G_NEXT_DST,
    GF_LAST_T,
    GF_NEXT_EXPECT,
    GF_NEXT_T,
    P_ALOW,
    P_DIM,
    P_MARGIN,
    PI_ANTIC,
    PI_MAXIMAG,
    PI_OFF_ACT,
    PI_OFF_DREAM,
    RF_ALPHA,
    RF_T,
    RI_FIRST_OUT,
)
from .readahead import _outputs_late


@borrowing_kernel
def _schedule(rf, ri, ef, ei, gs, gf, pf, pi):
    """Earliest anticipated event after the last one (§4): over the outputs
    of ``ACT`` and ``D`` into receptors not in ``ACT``."""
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
    _outputs_late(rf, ri, ef, ei, gs, pf, r)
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


@borrowing_kernel
def anticipate_kernel(rf, ri, ef, ei, gs, gf, pf, pi, xmax, now):
    """Imagine the scheduled event if it is due before ``now``."""
    if gs[G_NEXT_DST] < 0 or not gf[GF_NEXT_T] < now:
        return False, 0.0, -1, 0.0, False
    ta, r, act, kept = _imagine(rf, ri, ef, ei, gs, gf, pf, pi, xmax)
    return True, ta, r, act, kept
