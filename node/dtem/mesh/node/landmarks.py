"""Landmark labels on a node's map (ALGORITHM §6, docs/architecture.md).

A landmark node maps each label to an event class (``labels``, kept in the
snapshot header) and knows which of its receptors carry which label
(``receptor_labels``). Every node keeps the labels other modalities' lists
carry (``remote_labels``) and names, for each of its own receptors, the
strongest label reached through cross edges (:func:`landmark_of`).
"""

from __future__ import annotations

from dtem import wire as w
from dtem.core.errors import InputError
from dtem.core.types import Hypothesis, Update

from .config import LearnerLike

__all__ = ["RemoteLabels", "landmark_of", "led_by_label", "note_remote_labels", "receptor_labels"]

RemoteLabels = dict[str, dict[int, str]]
"""Remote modality -> {its receptor id: landmark label}."""


def receptor_labels(lrn: LearnerLike, labels: dict[str, int]) -> dict[int, str]:
    """Own receptor id -> label, from the classes of a restored map."""
    if not labels:
        return {}
    by_cls = {c: lab for lab, c in labels.items()}
    return {
        int(r["id"]): by_cls[int(r["cls"])]
        for r in lrn.to_json()["receptors"]
        if int(r["cls"]) in by_cls
    }


def note_remote_labels(remote_labels: RemoteLabels, msg: w.RemoteList) -> None:
    """Remember the labels another modality's list gives its receptors."""
    for rid, label in msg.labels:
        remote_labels.setdefault(msg.modality, {})[rid] = label


def landmark_of(
    lrn: LearnerLike, remote_labels: RemoteLabels, receptor: int, reach: float
) -> tuple[str, float] | None:
    """The strongest landmark label associated with own receptor ``receptor``
    through cross edges, with the edge weight ω (ALGORITHM §6), or else
    with the nearest in time of the receptors created within ``reach``
    seconds of it; None if none."""
    if not remote_labels:
        return None
    for r in lrn.place_receptors(receptor, reach):
        try:
            inputs = lrn.cross_inputs(r)
        except InputError:
            return None
        for mod, rid, omega in inputs:  # strongest first
            label = remote_labels.get(mod, {}).get(rid)
            if label is not None:
                return label, omega
    return None


def led_by_label(lrn: LearnerLike, u: Update, label: str, rec_label: dict[int, str]) -> Update:
    """The list after a landmark input, led by a receptor of its label.

    A typed-in landmark is certain, but the learner lists only receptors
    that were already active: the first input of a label (the receptor
    it creates) would name nothing, and other nodes could attach that
    label only from its second input on (docs/experiments.md,
    experiment 5). So the receptor it created, or else the newest of its
    label, leads the list with activity 1 unless the list holds one."""
    if any(rec_label.get(h.id) == label for h in u.hypotheses):
        return u
    own = [r for r, lab in rec_label.items() if lab == label]
    if not own:
        return u
    r = u.created if u.created is not None else max(own)
    lead = Hypothesis(r, lrn.seq_of(r), 1.0, None, 1, 1.0)
    others = tuple(h for h in u.hypotheses if h.id != r)
    return u._replace(hypotheses=(lead, *others)[: lrn.params.m_pub])
