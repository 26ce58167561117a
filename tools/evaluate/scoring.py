"""Scoring dtem's events against their log, and the whole evaluation beside the baselines."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..logs import Scan, load_scans
from .baselines import baseline_scores
from .convention import MIN_AGE, VERIFY_K
from .curve import Scores, precision_recall
from .errors import EvaluationError
from .events import Event, event_scan_indices, read_events, receptor_creation
from .truth import GroundTruth, ground_truth

__all__ = [
    "Answers",
    "Report",
    "evaluate",
    "event_answers",
    "score_events",
]


@dataclass(frozen=True)
class Answers:
    """dtem's answer to each query, as :func:`score_events` scores them."""

    score: np.ndarray
    """``float64`` ``(q,)``: the top hypothesis' score (its ``confidence``); NaN
    where the query has no answer or only one 60 s old or younger."""
    correct: np.ndarray
    """``bool`` ``(q,)``: the answer lies at the query's place."""
    revisit: np.ndarray
    """``bool`` ``(q,)``: the query revisits a place."""
    too_recent: int
    """Answers dropped because their receptor was 60 s old or younger."""


def event_answers(
    scans: Sequence[Scan],
    events: Sequence[Event],
    *,
    truth: GroundTruth | None = None,
    every_scan: bool = False,
) -> Answers:
    """The answers of one modality's events to the log's queries (see
    :func:`score_events`, which scores them, for the parameters and errors)."""
    modalities = {e.modality for e in events}
    if len(modalities) > 1:
        raise EvaluationError(f"events of several modalities {sorted(modalities)}: score each")
    truth = truth or ground_truth(scans)
    q = event_scan_indices(truth.t, events)
    created = receptor_creation(events)
    # each event's answer: score, the scan of its receptor's creating event, its pose
    e_score = np.full(len(events), np.nan)
    e_scan = np.zeros(len(events), dtype=np.int64)
    e_pose = np.zeros((len(events), 3))
    e_born = np.full(len(events), np.inf)  # time of the answer's creating event
    for k, event in enumerate(events):
        if not event.hypotheses:
            continue
        top = event.hypotheses[0]
        if top.id >= created.shape[0]:
            raise EvaluationError(
                f"event at t={event.t} (line {event.line}): hypothesis {top.id} names a "
                f"receptor no event created (at most {created.shape[0]} receptors)"
            )
        c = int(created[top.id])
        e_score[k], e_scan[k], e_born[k] = top.score, q[c], events[c].t
        if truth.poses is not None:
            e_pose[k] = top.pose if top.pose is not None else truth.poses[q[c]]
    if every_scan:
        query = np.arange(truth.size, dtype=np.int64)
        # the newest event at or before each scan (by scan index: an event's scan)
        which = np.searchsorted(q, query, side="right") - 1
    else:
        query, which = q, np.arange(len(events))
    has = which >= 0
    w = np.maximum(which, 0)
    recent = has & ~np.isnan(e_score[w]) & ~(truth.t[query] - e_born[w] > MIN_AGE)
    score = np.where(has & ~recent, e_score[w], np.nan)
    if truth.poses is not None:
        correct = truth.at_pose(query, e_pose[w])
    else:
        correct = truth.same_place(query, e_scan[w])
    return Answers(score, correct, truth.is_revisit(query), int(recent.sum()))


def score_events(
    scans: Sequence[Scan],
    events: Sequence[Event],
    *,
    truth: GroundTruth | None = None,
    name: str = "dtem",
    every_scan: bool = False,
) -> Scores:
    """Score one modality's events against the log they were computed from.

    Parameters
    ----------
    scans
        All scans of the log, in time order.
    events
        The events of one modality, in time order.
    truth
        The log's ground truth, if already computed (:func:`ground_truth`).
    every_scan
        Query every scan of the log, each answered by the newest event at or
        before it (scans before the first event stay unanswered), instead of
        one query per event.

    Raises
    ------
    EvaluationError
        Several modalities, events that match no scan, or a hypothesis id that
        no event created.
    """
    a = event_answers(scans, events, truth=truth, every_scan=every_scan)
    return precision_recall(name, a.score, a.correct, a.revisit, a.too_recent)


@dataclass(frozen=True, eq=False)
class Report:
    """What ``dtem eval`` prints: dtem per modality, then the baselines."""

    log: str
    scans: int
    events: int
    queries: str
    all_scans: bool
    results: tuple[Scores, ...]
    lap_starts: tuple[int, ...] | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "scans": self.scans,
            "events": self.events,
            "queries": self.queries,
            "all_scans": self.all_scans,
            "lap_starts": list(self.lap_starts) if self.lap_starts is not None else None,
            "results": [_summary(r) for r in self.results],
        }


def _summary(r: Scores) -> dict[str, Any]:
    """``r``'s summary; dtem's with its precision and recall at each confidence."""
    out = r.summary()
    if r.name.startswith("dtem"):
        out["at_confidence"] = [
            {"confidence": c, "precision": None if math.isnan(p) else p, "recall": rec}
            for c, p, rec in r.at_levels()
        ]
    return out


def evaluate(
    log: str | os.PathLike[str],
    events_path: str | os.PathLike[str],
    *,
    queries: Literal["scans", "events"] = "scans",
    all_scans: bool = False,
    verify_k: int = VERIFY_K,
) -> Report:
    """Score the events file against the log and run the baselines.

    ``queries="scans"`` (the default): every scan of the log is a query, for
    dtem answered by the newest event at or before it, for the baselines by
    themselves. ``"events"``: one query per event; the baselines' queries are
    then the scans at the events' times (the union over modalities), or every
    scan of the log with ``all_scans``. ``verify_k`` candidates of the nearest
    neighbour are verified for the third baseline (0: none).
    """
    every = queries == "scans"
    all_scans = all_scans or every
    events = read_events(events_path)
    scans = load_scans(log)
    truth = ground_truth(scans)
    results: list[Scores] = []
    by_modality: dict[str, list[Event]] = {}
    for e in events:
        by_modality.setdefault(e.modality, []).append(e)
    for modality, group in sorted(by_modality.items()):
        results.append(
            score_events(scans, group, truth=truth, name=f"dtem[{modality}]", every_scan=every)
        )
    query = None if all_scans else np.unique(event_scan_indices(truth.t, events))
    results.extend(baseline_scores(scans, query, truth=truth, verify_k=verify_k).values())
    starts = None if truth.lap_starts is None else tuple(int(s) for s in truth.lap_starts)
    return Report(
        log=str(log),
        scans=len(scans),
        events=len(events),
        queries=queries,
        all_scans=all_scans,
        results=tuple(results),
        lap_starts=starts,
    )
