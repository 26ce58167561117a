"""What a node publishes, as the plain maps :func:`dtem.wire.pack` packs.

The node's own events, activity lists and predictions are built here as plain
maps, not as validated pydantic models: per event that was ~25 µs of the
learner thread's time, on the path to the activity list. Their values come
from the node's own learner; tests/test_schemas.py checks that the packed
bytes are those :func:`dtem.wire.encode` gives for the models.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from dtem.core.types import Pose, Prediction, Update

__all__ = ["event_fields", "list_fields", "pose_tuple", "prediction_fields"]

Landmark = Callable[[int], tuple[str, float] | None]


def pose_tuple(p: Pose | None) -> tuple[float, float, float] | None:
    """A pose as three Python floats (what the wire's ``pose`` fields hold)."""
    return None if p is None else (float(p[0]), float(p[1]), float(p[2]))


def list_fields(
    u: Update,
    modality: str,
    zid: str,
    seq: int,
    labels: dict[int, str],
    landmark_of: Landmark,
) -> dict[str, Any]:
    """The ``activity`` list after update ``u``: list ``seq`` of node ``zid``,
    each entry with its own ``label`` (``labels``) and the ``landmark`` its
    cross edges reach (``landmark_of``)."""
    entries = []
    for h in u.hypotheses:
        lm = landmark_of(h.id)
        entries.append(
            {
                "id": int(h.id),
                "seq_id": int(h.seq_id),
                "activity": float(h.activity),
                "confidence": float(h.confidence),
                "verified": bool(h.verified),
                "offset": pose_tuple(h.offset),
                "sensors": int(h.sensors),
                "pose": pose_tuple(h.pose),
                "label": labels.get(h.id),
                "landmark": None if lm is None else lm[0],
                "landmark_weight": None if lm is None else float(lm[1]),
            }
        )
    return {
        "modality": modality,
        "zid": zid,
        "seq": seq,
        "t": float(u.t),
        "receptors": int(u.receptors),
        "continuity": float(u.continuity),
        "hypotheses": entries,
    }


def event_fields(u: Update, modality: str, n: int) -> dict[str, Any]:
    """The ``event`` message of update ``u``, the node's ``n``-th event."""
    return {
        "t": float(u.t),
        "cls": int(u.cls),
        "similarity": float(u.similarity),
        "pose": pose_tuple(u.pose),
        "sync": None,
        "modality": modality,
        "n": n,
        "created": None if u.created is None else int(u.created),
        "continuity": float(u.continuity),
    }


def prediction_fields(p: Prediction, modality: str) -> dict[str, Any]:
    """The ``prediction`` message of an imagined event."""
    return {
        "modality": modality,
        "t": float(p.t),
        "id": int(p.id),
        "seq_id": int(p.seq_id),
        "cls": int(p.cls),
        "activity": float(p.activity),
        "kept": bool(p.kept),
    }
