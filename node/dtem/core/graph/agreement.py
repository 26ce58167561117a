"""Whether the other modalities contradict a recognition (fusion, change 7).

A receptor recognised by its own modality's sequence stands for a place in
the context of every modality that has cross edges into it. When another
modality is sure where it is now (a mirror of its recent lists at
``alpha_high`` or more), the receptor learned a context from it (a cross
edge at half its first weight or more), and none of those edges carries
activity, that modality says "not here": the event is a new place, aliased
in this modality (docs/algorithm.md, change 7). A modality whose contexts
never hold (noise) does not consolidate edges, so it vetoes little.
"""

from __future__ import annotations

from .._jit import inlined
from .edges import _edge_activity
from .layout import (
    EF_OMEGA,
    EI_NEXT_IN,
    EI_SRC,
    G_NMODS,
    P_AGREE,
    P_AHIGH,
    P_OMEGA0,
    PI_B,
    PI_OFF_BUNDLE,
    PI_OFF_BUNDLE_N,
    RF_ALPHA,
    RI_FIRST_IN,
    RI_MOD,
)


@inlined
def _remote_sure(rf, gs, pf, pi, mod):
    """Whether modality ``mod`` was sure where it was in a list it sent
    since this modality's last event (its bundle)."""
    nb = pi[PI_B]
    off = pi[PI_OFF_BUNDLE] + mod * nb
    for j in range(gs[pi[PI_OFF_BUNDLE_N] + mod]):
        if rf[RF_ALPHA, gs[off + j]] >= pf[P_AHIGH]:
            return True
    return False


@inlined
def _contradicted(rf, ri, ef, ei, gs, pf, pi, r):
    """Whether a sure modality has cross edges into ``r`` (at half their
    first weight ``omega_0`` or more: a context ``r`` learned, not one that
    decayed away) and none brings ``cross_agreement`` of activity."""
    for mod in range(gs[G_NMODS]):
        if not _remote_sure(rf, gs, pf, pi, mod):
            continue
        known = False
        agrees = False
        e = ri[RI_FIRST_IN, r]
        while e >= 0:
            # a context it learned: an edge not decayed below half its first weight
            if ri[RI_MOD, ei[EI_SRC, e]] == mod and ef[EF_OMEGA, e] >= 0.5 * pf[P_OMEGA0]:
                known = True
                if _edge_activity(rf, ef, ei, e) > pf[P_AGREE]:
                    agrees = True
                    break
            e = ei[EI_NEXT_IN, e]
        if known and not agrees:
            return True
    return False
