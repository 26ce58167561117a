"""Lock-step fusion as pure functions (docs/architecture.md, "Determinism
across the network"): which buffered activity lists an input waits for and
which it applies, in which order. No transport, no clock: the node calls
these with its buffers, and tests/test_lockstep.py calls them directly.

A lock-step sample carries ``sync``: for each other modality, how many lists
it had published when the feeder's previous step ended. The sample may be
learned once that many lists of each named modality have arrived (lists are
numbered per sender), and exactly those are applied before it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from dtem import wire as w

__all__ = ["Received", "Remote", "count_list", "ready", "take_lists"]

Received = dict[str, tuple[str, int]]
"""Modality -> (the sender's zid, lists received from it since it started)."""


@dataclass
class Remote:
    """A buffered activity list, with the node's stream time at its receipt."""

    msg: w.RemoteList
    t_receipt: float | None
    after: float = -math.inf
    """A monotonic time before which the list had not arrived (the node last
    saw its inbox empty then): see ``arrived`` in :func:`take_lists`."""


def count_list(received: Received, modality: str, zid: str, seq: int) -> int:
    """Record list ``seq`` of ``modality``'s node ``zid``; return the number the
    node expected (``seq`` when none was lost). A new ``zid`` is a restarted
    sender, whose numbering starts again at 0."""
    known, n = received.get(modality, (zid, 0))
    if known != zid:
        n = 0
    received[modality] = (zid, seq + 1)
    return n


def ready(sync: Mapping[str, int] | None, own: str, received: Received) -> bool:
    """Whether an input carrying ``sync`` may be learned: every modality it names
    (but the node's own, ``own``) has sent at least the named number of lists."""
    if not sync:
        return True
    for mod, need in sync.items():
        if mod == own:
            continue
        _, got = received.get(mod, ("", 0))
        if got < need:
            return False
    return True


def take_lists(
    buffers: Mapping[str, deque[Remote]],
    sync: Mapping[str, int] | None,
    synced: set[str],
    *,
    idle: bool = False,
    arrived: float | None = None,
) -> tuple[list[Remote], set[str]]:
    """The lists to apply now, in ``(t, modality)`` order, taken off ``buffers``,
    and the modalities the last lock-step input named (``synced`` updated).

    For modalities ``sync`` names: those numbered below its count; for the
    others: all, or with ``arrived`` (the monotonic time the input arrived)
    those that may have arrived before it (``after`` earlier), so that a node
    behind on its inputs fuses its peers' lists in the order they came, not
    ahead of the inputs queued before them. When ``idle`` (no input is
    waiting), lists of the modalities in ``synced`` stay for their next
    lock-step input."""
    batch: list[Remote] = []
    for mod, buf in buffers.items():
        if idle and mod in synced:
            continue
        if sync is not None and mod in sync:
            need = sync[mod]
            while buf and buf[0].msg.seq < need:
                batch.append(buf.popleft())
        elif arrived is not None:
            while buf and buf[0].after < arrived:
                batch.append(buf.popleft())
        else:
            batch.extend(buf)
            buf.clear()
    if sync is not None:
        synced = set(sync)
    batch.sort(key=lambda r: (r.msg.t, r.msg.modality))
    return batch, synced
