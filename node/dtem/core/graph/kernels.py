"""The kernels the Learner calls per batch, per event and per nearby query.

Kernels take arrays and scalars only (:meth:`GraphStore.arrays` gives them in
this order); every decision mirrors :mod:`dtem.core.reference`, in the same
order, so the floats agree.
"""

from __future__ import annotations

import math

from .._jit import borrowing_kernel, inlined
from .activity import _activity, _shift_in
from .anticipation import _imagine
from .classes import members_needed
from .edges import _arrival
from .event import _event, _hypothesis_out
from .layout import (
    _EXP_ZERO,
    CT_COUNT,
    CT_START,
    EI_NEXT_IN,
    EI_SRC,
    G_HWM,
    G_MEMBERS,
    G_NEXT_DST,
    G_NFREE,
    G_NMODS,
    G_NREC,
    GF_NEXT_T,
    NH,
    OF_FIXED,
    OI_FIXED,
    OI_NHYP,
    OI_NPRED,
    PI_B,
    PI_MPUB,
    RI_FIRST_IN,
    RI_MOD,
)
from .readahead import _read_ahead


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
    scored as if their class had fired at ``t`` with full energy and no
    cross input; the graph is only read."""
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
                if ri[RI_MOD, ei[EI_SRC, e]] < 0:
                    a = _arrival(rf, ef, ei, e, t, _EXP_ZERO)
                    if a > m:
                        m = a
                e = ei[EI_NEXT_IN, e]
            alpha = _activity(pf, s, 1.0, m, 0.0) / damp
            # keep the best m_pub, by activity, then creation order
            i = 0
            while i < nh and (
                out_f[OF_FIXED + i] > alpha
                or (out_f[OF_FIXED + i] == alpha and out_i[OI_FIXED + i] < r)
            ):
                i += 1
            if i >= m_pub:
                continue
            _shift_in(out_f, OF_FIXED, nh, m_pub, i, alpha)
            _shift_in(out_i, OI_FIXED, nh, m_pub, i, r)
            nh = min(nh + 1, m_pub)
    for j in range(nh):
        _hypothesis_out(ri, out_i, m_pub, j, out_i[OI_FIXED + j])
    out_i[OI_NHYP] = nh
