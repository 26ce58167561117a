"""Class blocks: the receptors of each event class, in creation order.

``cls_tab`` (int64, ``4 × n_classes``) holds each class's block in
``members`` (int64): start, count and capacity, and the similarity of the
class's last event (``CT_S``, float64 bits): that is the stimulation ``s`` of
every one of its receptors (step 2 stimulates all of them), kept once on the
line the event reads anyway instead of in each record. A full block moves to
the end of ``members`` with twice its capacity; ``gs[G_MEMBERS]`` is the end
of the used part. The blocks are rebuilt from ``RI_CLS`` on restore
(:func:`rebuild_members`).
"""

from __future__ import annotations

import numpy as np

from .._jit import borrowing_kernel, inlined, kernel
from .layout import CT_CAP, CT_COUNT, CT_FIRST_CAP, CT_START, G_FIXED, G_MEMBERS, RI_CLS, RI_MOD


@inlined
def _class_block(cls_tab, k):
    """Start and count of class ``k``'s block; empty for a class not yet seen."""
    if k < cls_tab.shape[1]:
        return cls_tab[CT_START, k], cls_tab[CT_COUNT, k]
    return 0, 0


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
