"""One event ``(t, k, s)``: ALGORITHM §3.1, one inlined function a step.

:func:`_event` calls them in order; each is pasted into it by numba, so the
steps cost no call. The removal of the edges that fell below ``ω_min`` runs
after step 6 (it must come before the counts are published), and step 8's
schedule after the output row is written (it reads nothing the row holds).
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import inlined
from .._prefetch import prefetch2
from .activity import _charged_activity, _idle_activity, _insert_act, _stimulate
from .agreement import _contradicted
from .anticipation import _schedule
from .classes import _class_block, _join_class
from .edges import _create_edge, _edge_activity, _remove_decayed
from .layout import (
    CT_S,
    EF_DELTA,
    EF_LAM,
    EF_OMEGA,
    EF_SIGMA,
    EF_TAU,
    EI_DST,
    EI_NEXT_IN,
    EI_NEXT_OUT,
    EI_SRC,
    G_ACT_N,
    G_DREAM_N,
    G_IMAG_ROW,
    G_L,
    G_N,
    G_NEDGES,
    G_NLOCAL,
    G_NMODS,
    G_NREC,
    G_SEQ,
    GF_H,
    GF_LAST_T,
    H_HASPOSE,
    H_ID,
    H_ROW,
    H_SENSORS,
    H_SEQ,
    OF_FIXED,
    OF_H,
    OI_CREATED,
    OI_EDGES,
    OI_FIXED,
    OI_NHYP,
    OI_RECEPTORS,
    P_AGREE,
    P_AHIGH,
    P_ALOW,
    P_CD,
    P_CLAMBDA,
    P_CR,
    P_CT,
    P_LATE,
    P_MAXDELAY,
    P_OMEGA0,
    P_OMEGAMIN,
    P_PMAX,
    P_SIGMAMIN,
    PI_B,
    PI_M,
    PI_MPUB,
    PI_OFF_ACT,
    PI_OFF_BUNDLE,
    PI_OFF_BUNDLE_N,
    RF_ALPHA,
    RF_LATE,
    RF_N,
    RF_T,
    RI_CLS,
    RI_FIRST_IN,
    RI_FIRST_OUT,
    RI_HASPOSE,
    RI_ID,
    RI_MOD,
    RI_SENSORS,
    RI_SEQ,
    RL_IN,
    RL_OUT,
)
from .readahead import _input_late, _keeps_late, _touch


@inlined
def _stimulate_class(rf, ri, ef, ei, cls_tab, members, gs, pf, pi, xmax, t, k, s, start, count):
    """Step 2: stimulate every receptor of class ``k``, time-warp and decay
    their outputs, fill ``ACT``. Returns whether an edge fell below ``ω_min``."""
    n_ev = gs[G_N]
    off_act = pi[PI_OFF_ACT]
    a_high = pf[P_AHIGH]
    a_low = pf[P_ALOW]
    dropped = False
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
    return dropped


@inlined
def _adaptation(rf, ri, ef, ei, gs, pf, s, a0):
    """Step 3: the winner ``A0``'s input edges move towards this event."""
    keep_late = _keeps_late(gs)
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


@inlined
def _continuity(rf, ri, rl, ef, ei, gs, gf, pf, a0, o0):
    """Step 4: ``H`` rises if an edge ``O0→A0`` exists, else halves, and two
    confident hypotheses in a row get one."""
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
        a_high = pf[P_AHIGH]
        if a0 >= 0 and o0 >= 0 and rf[RF_ALPHA, a0] > a_high and rf[RF_ALPHA, o0] > a_high:
            _create_edge(rf, ri, rl, ef, ei, gs, pf, o0, a0, rf[RF_ALPHA, a0])


@inlined
def _acquisition(rf, ri, rl, ef, ei, cls_tab, members, gs, pf, t, k, s, has_pose, a0, o0, vetoed):
    """Step 5: a confident event joins the run to what it recognised, or,
    not recognised, becomes a new receptor; returns it, or -1. A pause longer
    than ``max_delay`` ends the run."""
    a_high = pf[P_AHIGH]
    created = -1
    if gs[G_L] >= 0 and t - rf[RF_T, gs[G_L]] > pf[P_MAXDELAY]:
        gs[G_L] = -1
    if s > a_high:
        if a0 >= 0 and rf[RF_ALPHA, a0] >= a_high and not vetoed:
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
            rf[RF_N, c] = gs[G_N]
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
    return created


@inlined
def _cross_edge_creation(rf, ri, rl, ef, ei, gs, pf, pi, target):
    """Step 6 (§5): cross edges from the remembered mirrors into ``target``,
    the receptor that stands for this event (A0 if recognised, else the new
    one); the bundles are emptied."""
    nb = pi[PI_B]
    for mod in range(gs[G_NMODS]):
        cnt = gs[pi[PI_OFF_BUNDLE_N] + mod]
        for j in range(cnt):
            mirror = gs[pi[PI_OFF_BUNDLE] + mod * nb + j]
            _create_edge(rf, ri, rl, ef, ei, gs, pf, mirror, target, pf[P_OMEGA0])
        gs[pi[PI_OFF_BUNDLE_N] + mod] = 0


@inlined
def _hypothesis_out(ri, out_i, m_pub, j, r):
    """Hypothesis ``j`` of an output row: receptor ``r``'s int fields."""
    base = OI_FIXED + j
    out_i[base + H_ROW * m_pub] = r
    out_i[base + H_SENSORS * m_pub] = ri[RI_SENSORS, r]
    out_i[base + H_ID * m_pub] = ri[RI_ID, r]
    out_i[base + H_SEQ * m_pub] = ri[RI_SEQ, r]
    out_i[base + H_HASPOSE * m_pub] = ri[RI_HASPOSE, r]


@inlined
def _publish(rf, ri, gs, gf, pi, created, out_i, out_f):
    """Step 7: the first ``M_pub`` entries of ``ACT`` and the counts into the
    event's output row."""
    off_act = pi[PI_OFF_ACT]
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
def _anticipation(rf, ri, ef, ei, gs, gf, pf, pi, t):
    """Step 8 (§4): the schedule anew from this event."""
    gf[GF_LAST_T] = t
    _schedule(rf, ri, ef, ei, gs, gf, pf, pi)


@inlined
def _event(
    rf, ri, rl, ef, ei, cls_tab, members, gs, gf, pf, pi, xmax, t, k, s, has_pose, out_i, out_f
):
    """§3.1 for one event ``(t, k, s)``, the event counter incremented first."""
    gs[G_N] += 1
    # 1. OLD := ACT (only its head O0 is read); ACT := []
    off_act = pi[PI_OFF_ACT]
    o0 = gs[off_act] if gs[G_ACT_N] > 0 else -1
    gs[G_ACT_N] = 0
    gs[G_DREAM_N] = 0
    gs[G_IMAG_ROW] = 0
    start, count = _class_block(cls_tab, k)
    dropped = _stimulate_class(
        rf, ri, ef, ei, cls_tab, members, gs, pf, pi, xmax, t, k, s, start, count
    )
    a0 = gs[off_act] if gs[G_ACT_N] > 0 else -1
    if a0 >= 0:
        _adaptation(rf, ri, ef, ei, gs, pf, s, a0)
    _continuity(rf, ri, rl, ef, ei, gs, gf, pf, a0, o0)
    # only a confident event that recognised A0 reads the veto: walk A0's
    # inputs for it then, not on every event
    vetoed = (
        a0 >= 0
        and s > pf[P_AHIGH]
        and rf[RF_ALPHA, a0] >= pf[P_AHIGH]
        and pf[P_AGREE] > 0.0
        and gs[G_NMODS] > 0
        and _contradicted(rf, ri, ef, ei, gs, pf, pi, a0)
    )
    created = _acquisition(
        rf, ri, rl, ef, ei, cls_tab, members, gs, pf, t, k, s, has_pose, a0, o0, vetoed
    )
    target = created if created >= 0 else a0
    if target >= 0:
        _cross_edge_creation(rf, ri, rl, ef, ei, gs, pf, pi, target)
    if dropped:
        _remove_decayed(ri, rl, ef, ei, gs, pf, members, start, count)
    _publish(rf, ri, gs, gf, pi, created, out_i, out_f)
    _anticipation(rf, ri, ef, ei, gs, gf, pf, pi, t)
