"""What a node reports about itself: its :class:`dtem.wire.Status` (the
``status`` queryable, on request) and its :class:`dtem.wire.Progress` (the
``progress`` key, after inputs and on the heartbeat).

Both read the node's public counters; what only the node's loop keeps (the
rate window, the inputs dropped under overload, its clocks, the queue) is
handed in. Built on the learner thread, like everything the node sends.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from dtem import wire as w

if TYPE_CHECKING:
    from .mapper import MapperNode

__all__ = ["progress", "rates", "status"]


def rates(window: Sequence[tuple[float, int, int]]) -> tuple[float, float]:
    """Samples and events per second over ``window``, the heartbeat's
    ``(monotonic time, samples, events)`` readings, oldest first (0 with
    fewer than two)."""
    rate_s = rate_e = 0.0
    if len(window) >= 2:
        (t0, s0, e0), (t1, s1, e1) = window[0], window[-1]
        if t1 > t0:
            rate_s, rate_e = (s1 - s0) / (t1 - t0), (e1 - e0) / (t1 - t0)
    return rate_s, rate_e


def status(
    node: MapperNode,
    *,
    rate: Sequence[tuple[float, int, int]],
    intake: dict[str, int],
    uptime: float,
    snapshot_age: float | None,
    queued: int,
) -> w.Status:
    """``node``'s status: its counters, rates (:func:`rates` of ``rate``), the
    samples the input callback dropped or saw lost on the way (``intake``:
    ``overload``, ``lost_in_transit``) among ``rejected``, and its last
    activity list."""
    rate_s, rate_e = rates(rate)
    rejected = dict(node.rejected) | intake
    last = node.last_list
    return w.Status(
        mesh=node.cfg.mesh,
        modality=node.cfg.modality,
        zid=node.zid,
        clock=node.cfg.clock,
        uptime=uptime,
        samples=node.samples,
        events=node.events,
        lists_out=node.lists_out,
        lists_in=node.lists_in,
        predictions=node.predictions,
        sample_rate=rate_s,
        event_rate=rate_e,
        rejected=rejected,
        peers={m: sorted(z) for m, z in sorted(node.peers.items())},
        peers_seen=sorted(node.peers_seen),
        last_event_t=node.last_event_t,
        last_sample_t=node.last_t,
        snapshot_age=snapshot_age,
        snapshots=node.snapshots,
        restored=node.restored,
        queued=queued,
        stats=dict(node.learner.stats()),
        t=None if last is None else last.t,
        continuity=None if last is None else last.continuity,
        top=[] if last is None else list(last.hypotheses),
        labels=dict(node.labels),
        max_delay=float(node.learner.params.max_delay),
    )


def progress(
    node: MapperNode,
    *,
    seq: int | None,
    intake: dict[str, int],
    queued: int,
    storage: bool,
    final: bool,
) -> w.Progress:
    """``node``'s progress: inputs taken (``seq``, the highest lock-step
    number done), lists out, rejections (the ``intake``'s among them), the
    ``queued`` inputs, its peers,
    whether a ``storage`` matches its maps key, and whether it is ``final``."""
    return w.Progress(
        modality=node.cfg.modality,
        zid=node.zid,
        samples=node.samples,
        seq=seq,
        t=node.last_t,
        lists=node.lists_out,
        rejected=sum(node.rejected.values()) + sum(intake.values()),
        queued=queued,
        peers=sorted(node.peers),
        storage=storage,
        final=final,
    )
