"""The fused semantics of several modalities, in process (ALGORITHM §5).

This is what a mesh of nodes computes when a lock-step feeder drives them with
the source clock (docs/architecture.md, "Determinism"): for each time ``t`` of
the stream, in order,

1. every modality with a sample at ``t`` first receives every activity list of
   the other modalities with time ``< t`` that it has not received yet, in the
   order of ``(list time, modality name)``, with the list's own time (the
   source clock); a modality without a sample at ``t`` receives nothing;
2. then it is fed its own sample at ``t``;
3. the activity lists produced at ``t`` are delivered only afterwards (step 1
   of the next time).

Anticipation is left to the events themselves (``Update.imagined``): no
``anticipate`` calls, so the result is a function of the stream only.
Pure: no I/O, no clock.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

from .types import Hypothesis, Pose, RemoteHypothesis, Update

__all__ = ["FusedLearner", "remote_list", "run_fused"]


class FusedLearner(Protocol):
    """What :func:`run_fused` needs of a learner (both learners have it)."""

    def feed_sample(self, t: float, x: Any, pose: Pose | None = None) -> Update | None: ...
    def feed_remote(
        self,
        modality: str,
        hypotheses: Sequence[RemoteHypothesis | Hypothesis],
        t: float | None = None,
    ) -> None: ...


def remote_list(update: Update) -> tuple[RemoteHypothesis, ...]:
    """The activity list another modality receives for ``update``."""
    return tuple(RemoteHypothesis(h.id, h.seq_id, h.activity, h.sensors) for h in update.hypotheses)


def run_fused(
    learners: Mapping[str, FusedLearner],
    stream: Iterable[tuple[float, Mapping[str, Any], Pose | None]],
) -> dict[str, list[Update]]:
    """Feed ``stream`` — ``(t, {modality: raw sample}, pose)`` in time order — to
    ``learners`` with the fused semantics above; return each modality's updates.

    A modality missing from a step's mapping has no sample at that time. Input
    errors propagate (the caller's stream is expected to be clean).
    """
    names = sorted(learners)
    updates: dict[str, list[Update]] = {m: [] for m in names}
    # lists not yet delivered, per receiving modality: (t, sender, entries)
    pending: dict[str, list[tuple[float, str, tuple[RemoteHypothesis, ...]]]] = {
        m: [] for m in names
    }
    for t, samples, pose in stream:
        produced: list[tuple[float, str, tuple[RemoteHypothesis, ...]]] = []
        for m in names:
            x = samples.get(m)
            if x is None:  # lists wait for the modality's next sample, as on a node
                continue
            lrn = learners[m]
            todo = pending[m]
            if todo:
                todo.sort(key=lambda e: (e[0], e[1]))
                for lt, sender, entries in todo:
                    lrn.feed_remote(sender, entries, lt)
                todo.clear()
            u = lrn.feed_sample(t, x, pose)
            if u is not None:
                updates[m].append(u)
                produced.append((u.t, m, remote_list(u)))
        for lt, sender, entries in produced:
            for m in names:
                if m != sender:
                    pending[m].append((lt, sender, entries))
    return updates
