"""Receptors as places: what the learner answers about them beyond the event
graph's dynamics.

- the receptors of the classes nearest a sample: the nearby answers of an
  event that left no hypothesis (docs/algorithm.md, nearby answers), and
  the cluster members a verifying modality's
  :class:`~.recognition.Recognizer` checks (change 6);
- an Update whose hypotheses are the Recognizer's verified candidates;
- the receptors that stand for one stretch of path (:func:`place_receptors`)
  and a receptor's cross inputs, its landmark association (ALGORITHM §6).

Receptors are named by local id; ``local_at`` maps an id to its storage
index in the :class:`~.graph.GraphStore` and ``rec_pose`` a storage index to
its creation pose (both kept by the learner).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import graph as g
from .clustering import Clusterer
from .params import Params
from .recognition import Candidate
from .types import Hypothesis, Pose, Update

__all__ = [
    "cluster_members",
    "cross_inputs",
    "nearby_answers",
    "place_receptors",
    "verified_update",
]


def nearby_answers(
    store: g.GraphStore,
    clusterer: Clusterer,
    p: Params,
    y: np.ndarray,
    k: int,
    t: float,
    out_i: np.ndarray,
    out_f: np.ndarray,
) -> None:
    """Nearby answers for an event that left no hypothesis (docs/algorithm.md),
    written into its output rows ``out_i``, ``out_f``."""
    st, radius = store, clusterer.p.radius
    near_k, near_d = clusterer.nearest(
        y, k, p.nearby_radii * radius, st.cls_tab[g.CT_COUNT], p.nearby_clusters
    )
    if near_k.size:
        g.nearby_kernel(
            st.rf, st.ri, st.ef, st.ei, st.cls_tab, st.members, st.pf, st.pi, t,
            near_k, near_d, radius, p.nearby_damping, out_i, out_f,
        )  # fmt: skip


def cluster_members(
    store: g.GraphStore, clusterer: Clusterer, radii: float, y: np.ndarray, k: int, want: int
) -> list[int]:
    """Local ids of up to ``want`` receptors of class ``k`` and then of the
    nearest other classes with receptors (within ``radii`` cluster radii of
    ``y``), newest first within a class."""
    if want <= 0:
        return []
    counts = store.cls_tab[g.CT_COUNT]
    radius = clusterer.p.radius
    near, _ = clusterer.nearest(y, k, radii * radius, counts, want)
    out: list[int] = []
    for c in [k, *near.tolist()]:
        if c >= counts.shape[0]:
            continue
        start = int(store.cls_tab[g.CT_START, c])
        for j in range(start + int(counts[c]) - 1, start - 1, -1):
            out.append(int(store.ri[g.RI_ID, store.members[j]]))
            if len(out) == want:
                return out
    return out


def verified_update(
    u: Update,
    found: Sequence[Candidate],
    store: g.GraphStore,
    local_at: Sequence[int],
    rec_pose: Sequence[Pose | None],
    m_pub: int,
) -> Update:
    """``u`` with its hypotheses replaced by the first ``m_pub`` of the
    Recognizer's candidates ``found`` (best first)."""
    sensors = {h.id: h.sensors for h in u.hypotheses}
    hyps = []
    for c in found[:m_pub]:
        i = local_at[c.receptor]
        hyps.append(
            Hypothesis(
                c.receptor,
                int(store.ri[g.RI_SEQ, i]),
                c.activity,
                rec_pose[i],
                sensors.get(c.receptor, 1),
                c.confidence,
                c.verified,
                c.offset,
            )
        )
    v = u.values()
    return Update.of((*v[:4], tuple(hyps), *v[5:]))


def place_receptors(born: np.ndarray | None, receptor: int, within: float) -> list[int]:
    """``receptor`` and the receptors created within ``within`` seconds of
    it by their creation times ``born`` (float64 by local id, NaN unknown),
    nearest in time first (ties: the earlier); only ``receptor`` where its
    time is unknown or there are none (``born`` None)."""
    if born is None or not 0 <= receptor < born.size or np.isnan(born[receptor]):
        return [receptor]
    t0 = float(born[receptor])
    near: list[tuple[float, int]] = []
    for step in (-1, 1):  # ids are in creation order: walk out both ways
        r = receptor + step
        while 0 <= r < born.size and abs(float(born[r]) - t0) <= within:
            near.append((abs(float(born[r]) - t0), r))
            r += step
    return [receptor, *(r for _, r in sorted(near))]


def cross_inputs(
    store: g.GraphStore, index: int, mods: Sequence[str]
) -> list[tuple[str, int, float]]:
    """Cross edges into the receptor at storage ``index``, as ``(remote
    modality, remote receptor id, weight ω)``, strongest first; ``mods``
    names the remote modalities by index."""
    out: list[tuple[str, int, float]] = []
    e = int(store.ri[g.RI_FIRST_IN, index])
    while e >= 0:
        src = int(store.ei[g.EI_SRC, e])
        mod = int(store.ri[g.RI_MOD, src])
        if mod >= 0:
            out.append((mods[mod], int(store.ri[g.RI_ID, src]), float(store.ef[g.EF_OMEGA, e])))
        e = int(store.ei[g.EI_NEXT_IN, e])
    return sorted(out, key=lambda c: -c[2])
