"""A node's snapshots: the message it puts, restoring one, and knowing that a
storage holds it (docs/architecture.md, "Snapshots")."""

from __future__ import annotations

import time
from collections.abc import Callable

import msgpack

from dtem import wire as w
from dtem.core.errors import InputError

from ..transport import Transport
from .config import LearnerLike
from .landmarks import RemoteLabels

__all__ = ["confirms", "load", "older_versions", "snapshot_message"]


def snapshot_message(
    mesh: str,
    modality: str,
    lrn: LearnerLike,
    *,
    t: float | None,
    samples: int,
    labels: dict[str, int],
    remote_labels: RemoteLabels,
) -> w.Snapshot:
    """The snapshot of ``lrn`` with the node's landmark maps in its header."""
    header = w.SnapshotHeader(
        mesh=mesh,
        modality=modality,
        t=t,
        created=time.time(),
        params=lrn.params.model_dump(mode="json"),
        counts=dict(lrn.stats()),
        samples=samples,
        labels=dict(labels),
        remote_labels={
            mod: {str(i): lab for i, lab in sorted(ids.items())}
            for mod, ids in sorted(remote_labels.items())
        },
    )
    return w.Snapshot(header=header, learner=lrn.to_bytes())


def load(
    payload: bytes, modality: str, loader: Callable[[bytes], LearnerLike]
) -> tuple[w.Snapshot, LearnerLike]:
    """The snapshot in ``payload`` and its learner; raises an
    :class:`~dtem.core.errors.InputError` or a
    :class:`~dtem.core.errors.SnapshotError` (or, from a loader's bug, any
    exception) when it does not load or is of another modality."""
    snap = w.decode(payload, (w.Snapshot,), max_size=None)
    if snap.header.modality != modality:
        raise w.MessageError(f"snapshot of modality {snap.header.modality!r}")
    return snap, loader(snap.learner)


def older_versions(tp: Transport, key: str, timeout: float) -> list[int]:
    """Versions a storage keeps of ``key`` but the newest, newest first
    (``dtem store``'s ``?versions``; none from a storage without it)."""
    for r in tp.get(f"{key}?versions", timeout=timeout):
        if not r.ok:
            continue
        try:
            listing = msgpack.unpackb(r.payload)[:64]  # a storage keeps a few
            found = sorted({int(v["version"]) for v in listing}, reverse=True)
        except Exception:  # zenohd's storage answers with the snapshot itself
            continue
        return found[1:]
    return []


def confirms(payload: bytes, created: float) -> bool:
    """Whether a storage's reply holds the snapshot made at ``created``:
    ``dtem store`` answers ``?meta`` with a small map; zenohd's storage
    manager ignores the parameter and returns the snapshot itself."""
    try:
        meta = msgpack.unpackb(payload)
    except Exception:
        return False
    if isinstance(meta, dict) and "created" in meta and "header" not in meta:
        return bool(meta.get("created") == created)
    try:
        return w.decode(payload, (w.Snapshot,), max_size=None).header.created == created
    except InputError:
        return False
