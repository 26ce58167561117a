"""A receptor's activity (§3.1 step 2) and the activity list ``ACT``.

``ACT`` lives in ``gs`` from ``pi[PI_OFF_ACT]`` on, ``gs[G_ACT_N]``
receptors sorted by activity (ties in the order they joined), at most
``M`` (``PI_M``) of them.
"""

from __future__ import annotations

import math

from .._jit import inlined
from .edges import _arrival
from .layout import (
    _EXP_ONE,
    _EXP_ZERO,
    EF_LAM,
    EF_OMEGA,
    EI_NEXT_IN,
    EI_SRC,
    G_ACT_N,
    G_N,
    G_NMODS,
    P_ALOW,
    P_CA,
    P_CR,
    P_CXD,
    P_EPS,
    P_KAPPA,
    P_OMEGAMIN,
    P_QSKIP,
    PI_M,
    PI_OFF_ACT,
    RF_ALPHA,
    RF_N,
    RF_T,
    RI_FIRST_IN,
    RI_MOD,
)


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
def _charged_activity(pf, s, rest, m, x, alpha_idle):
    """``_activity`` with the firing energy of ``rest`` (``c_r`` × events since
    the receptor last fired); ``alpha_idle`` when that is full and no input
    arrives."""
    if rest > _EXP_ONE and m == 0.0 and x == 0.0:
        return alpha_idle
    f = 1.0 if rest > _EXP_ONE else 1.0 - math.exp(-rest)
    return _activity(pf, s, f, m, x)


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
    t_r = rf[RF_T, r]  # the target of every input edge of r
    e = ri[RI_FIRST_IN, r]
    while e >= 0:
        mod = ri[RI_MOD, ei[EI_SRC, e]]
        if mod >= 0:
            a = _arrival(rf, ef, ei, e, t_r, _EXP_ZERO)
            if a > xmax[mod]:
                xmax[mod] = a
            if decay and a < pf[P_ALOW]:
                ef[EF_OMEGA, e] -= s * ef[EF_LAM, e] * pf[P_CXD] * ef[EF_OMEGA, e]
                dropped |= ef[EF_OMEGA, e] < pf[P_OMEGAMIN]
        else:
            a = _arrival(rf, ef, ei, e, t_r, q_skip)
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
def _shift_in(a, off, n, cap, i, v):
    """Insert ``v`` at position ``i`` of the list ``a[off : off + n]`` kept
    at ``cap`` entries at most: the ones from ``i`` on move one down, the
    last falling off a full list."""
    j = min(n, cap - 1)
    while j > i:
        a[off + j] = a[off + j - 1]
        j -= 1
    a[off + i] = v


@inlined
def _insert_act(rf, gs, pi, r):
    """Insert receptor ``r`` into ``ACT`` by its activity, after the entries
    at least as active."""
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
    _shift_in(gs, off, n, pi[PI_M], i, r)
    gs[G_ACT_N] = min(n + 1, pi[PI_M])


@inlined
def _in_act(gs, pi, r):
    """Whether receptor ``r`` is in ``ACT``."""
    off = pi[PI_OFF_ACT]
    for i in range(gs[G_ACT_N]):
        if gs[off + i] == r:
            return True
    return False
