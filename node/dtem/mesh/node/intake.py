"""What arrives on a node's samples key, counted where it arrives.

The input callback runs on a Zenoh thread and must only enqueue, so it keeps
two counts of its own, in samples (a ``samples`` batch counts its rows):

- ``overload``: dropped because the node's queue was full;
- ``lost_in_transit``: never arrived. A feeder numbers its samples (``seq``,
  the index in its stream; a batch's row ``i`` is ``seq + i``), so a message
  whose ``seq`` is past the next one expected shows the samples between as
  lost on the way (a Zenoh link closed with messages in flight, a sender's
  queue dropping, a route missing for a while). A ``seq`` going back is a new
  stream (a restarted feeder): a fresh start, not a loss. A loss at the very
  end of a stream shows only once a later sample arrives.

Counted here rather than by the learner thread, because a sample dropped as
``overload`` never reaches that thread: it would look lost too.
"""

from __future__ import annotations

import threading

from dtem import wire as w

__all__ = ["Intake"]


class Intake:
    """Arrival bookkeeping of one node's samples key (thread-safe: Zenoh may
    call the callback from several of its threads)."""

    def __init__(self, max_payload: int | None) -> None:
        self._max_payload = max_payload
        self._lock = threading.Lock()
        self._next: int | None = None  # the seq expected next
        self.overload = 0
        self.lost_in_transit = 0

    def arrived(self, payload: bytes, *, dropped: bool) -> None:
        """Note a message that arrived (``dropped``: the queue was full)."""
        peek = w.peek_seq(payload, self._max_payload)
        with self._lock:
            if peek is not None:
                seq, rows = peek
                if self._next is not None and seq > self._next:
                    self.lost_in_transit += seq - self._next
                self._next = seq + rows
            if dropped:
                self.overload += 1 if peek is None else peek[1]

    def counts(self) -> dict[str, int]:
        """The non-zero counts, by reason (for the node's ``rejected``)."""
        with self._lock:
            out = {"overload": self.overload, "lost_in_transit": self.lost_in_transit}
        return {k: v for k, v in out.items() if v}
