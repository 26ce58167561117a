"""Scoring revisit recognition on the shared logs, and the two baselines.

This module implements the evaluation convention of ``../shared/data/README.md``
and is the one place where it is written down in code. ``dtem eval`` runs it.

Places and revisits
-------------------
Two scans are at the **same place** if their poses lie within 3 m and their
headings within 45° (both bounds inclusive). A scan ``i`` is a **revisit** if
some scan ``j`` of the log that is *older than 60 s* (``t_i - t_j > 60``) is at
the same place. The ground truth uses every scan of the log, whichever scans
are queried.

Queries, answers and the precision-recall curve
-----------------------------------------------
Every method answers a set of **queries** (scans) with at most one **answer**
each, carrying a **score** (higher = more confident):

- **dtem**: one query per event of the JSONL file (the scan at the event's
  time). Score: the top hypothesis' activity. Answer: that hypothesis' pose
  (the pose at which its receptor was created; where the file has no pose, the
  pose of the scan of the creating event). Creation times are not in the file:
  receptor ids are dense ``0, 1, 2, …`` in creation order and ``receptors`` is
  the count after each event, so receptor ``i`` was created at the first event
  whose (running maximum of) ``receptors`` exceeds ``i``. A receptor that
  already existed at the first event of the file is dated at that event.
  An answer whose receptor was created 60 s or less before the query is **not
  counted**: the query stays, unanswered (neither right nor wrong). An event
  without hypotheses is unanswered too.
- **baselines**: the same queries (the scans at the events' times; all scans
  with ``--all-scans``, while dtem stays scored on its events), each matched
  against every scan of the log older than 60 s.
  Score: minus the matching distance. Answer: the matched scan's pose.

An answer is **correct** if it is at the same place as the query (and the
query is a revisit, which a correct answer from the log implies).
**Positives** are the queries that are revisits, answered or not.

The curve has one point per distinct score ``τ`` (ties form one point), from
the highest down: the answered queries with score ``≥ τ`` are retrieved;
``precision = correct / retrieved``, ``recall = correct / positives``.
**AUC-PR** is the step-wise area (average precision)
``Σ_k (R_k - R_{k-1}) · P_k`` with ``R_0 = 0``; it is not extrapolated beyond
the last point, so methods that answer little lose the missing area.
**R@100P** / **R@99P** are the highest recall of a point whose precision is
1 / at least 0.99 (0 if none). With no positive at all the three are NaN.

Baselines
---------
Range-sector descriptor: ranges clipped at 20 m and averaged over
``min(90, beams)`` equal sectors of consecutive beams. Distance of a query
``a`` to a candidate ``b``: the mean absolute difference of their sectors,
minimised over bearing shifts of ``b`` by up to ±15° in whole sectors
(``floor(15° / sector width)``: ±7 sectors of 2° for a 180° laser); a shifted
laser descriptor repeats its edge sector, a ring (the sonar) wraps around.

- **nearest neighbour**: the single older scan at the smallest distance.
- **sequence (SeqSLAM-style)**: the 10 consecutive log scans ending at the
  query against the 10 consecutive scans ending at each older candidate ``j``
  (a constant-velocity diagonal of the distance matrix, no contrast
  normalisation); score = minus the mean of the 10 distances, answer = ``j``.
  Queries among the first 9 scans of the log have no answer.

The pairwise distances are a numba kernel, not numpy: the full freiburg matrix
is 11 million pairs × 15 shifts × 90 sectors; numpy broadcasting took about
25 s of one core, the kernel takes a few seconds.

Reproduction of the README's table (all scans as queries)
---------------------------------------------------------
Measured with this module, README's figures in brackets:

==============  =================================  ===================================
log             nearest neighbour AUC-PR / R@99P   sequence AUC-PR / R@99P
==============  =================================  ===================================
freiburg-079    0.186 / 0.050  (0.184 / 0.050)     0.190 / 0.028  (0.186 / 0.043)
intel           0.168 / 0.004  (0.170 / 0.004)     0.101 / 0.022  (0.102 / 0.022)
==============  =================================  ===================================

Of the variants tried (shifts of ±7 or ±8 sectors or of raw beams; shifted
edge repeated, wrapped, padded with 20 m, or compared on the overlap only;
sector means or minima; sequences backward, centred or forward, with contrast
normalisation or a shift shared by the whole sequence), this one is closest:
AUC-PR within 0.004 and three of the four R@99P exactly. The remaining gap in
freiburg's sequence R@99P (67 against ~102 correct answers before precision
drops below 99 %) hinges on the order of a handful of top-ranked answers and
would need the README author's exact code.

Sonar (no poses): laps
----------------------
The wall-following robot drives round the same room, so places are positions
along the lap. The lap period ``P`` is the lag between 60 s and a third of the
log that minimises the mean absolute difference between the readings (clipped
at 20 m) and themselves shifted by that lag: 914 rows (102 s) for the shared
file, so about six laps, not the four its source describes. Each next lap
start is the row within ±20 % of ``P`` after the previous start whose
following ``P`` readings best match the first lap's: rows 0, 900, 1824, 2794,
3634, 4542 (variants of this matching agree to about ±2 s). The **phase** of
a scan is its lap number plus its fraction of the way to the next lap start
(the last lap extrapolated with ``P``). Two scans are at the same place if
their phases differ by at most 10 % of a lap (about 10 s of driving), modulo
whole laps; heading needs no test, every lap runs the same way. Ages, queries
and the curve are as above; dtem's answer is the scan of the event that
created the receptor.

This ground truth is coarse, and it leans on the sonar readings for the lap
starts (never for a query). Laps last 840 to 970 rows, so a phase that is
linear within a lap can be several percent off; long straight walls read the
same along their length. Of the nearest neighbour's 1000 most confident
matches, 65 % lie within 5 % of a lap and 91 % within 10 %; its most confident
answers include near-identical readings judged 10 % apart (laps 2 and 3),
hence R@100P ≈ 0 there. Use the sonar figures to compare methods on that file,
not with the laser logs. On all 5456 rows (24 sectors of 15°, shifts of ±1
sector, wrapped) the nearest neighbour scores AUC-PR 0.859 and the sequence
baseline 0.840; with a 5 % tolerance 0.469 and 0.429.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from dtem.core.errors import DtemError

from .logs import SONAR_RATE, Scan, load_scans

__all__ = [
    "CLIP_RANGE",
    "LAP_TOLERANCE",
    "MAX_DISTANCE",
    "MAX_HEADING",
    "MAX_SHIFT_DEG",
    "MIN_AGE",
    "SECTORS",
    "SEQUENCE_LENGTH",
    "EvaluationError",
    "Event",
    "EventHypothesis",
    "EventsFormatError",
    "GroundTruth",
    "Matches",
    "Report",
    "Scores",
    "baseline_matches",
    "baseline_scores",
    "evaluate",
    "event_scan_indices",
    "find_laps",
    "ground_truth",
    "precision_recall",
    "read_events",
    "receptor_creation",
    "register",
    "score_events",
    "sector_descriptors",
]

logger = logging.getLogger(__name__)

Pose = tuple[float, float, float]

MIN_AGE = 60.0
"""Seconds: a match must be older than this to recognise an earlier visit."""
MAX_DISTANCE = 3.0
"""Metres between two poses at the same place."""
MAX_HEADING = math.pi / 4
"""Radians between two headings at the same place."""
SECTORS = 90
CLIP_RANGE = 20.0
MAX_SHIFT_DEG = 15.0
SEQUENCE_LENGTH = 10
VERIFY_K = 5
"""Candidates the two-step baseline verifies (ALGORITHM §9: K = 5 holds most
of what K = 20 gains)."""
LAP_TOLERANCE = 0.1
"""Fraction of a lap within which two sonar readings are at the same place."""

_TIME_TOLERANCE = 1e-3  # seconds between an event's time and its scan's


class EvaluationError(DtemError, ValueError):  # type: ignore[misc, unused-ignore]
    """The evaluation's inputs do not fit together (events and log, ground truth)."""


class EventsFormatError(EvaluationError):
    """The events file is missing or one of its lines is not a valid event."""


# -- values ----------------------------------------------------------------------


class EventHypothesis(NamedTuple):
    """One entry of an event's activity list, as the events file holds it."""

    id: int
    seq_id: int
    activity: float
    pose: Pose | None
    sensors: int
    confidence: float = math.nan
    """What the answer is scored by; NaN in files from before it (then the activity)."""
    verified: bool = False

    @property
    def score(self) -> float:
        return self.activity if math.isnan(self.confidence) else self.confidence


class Event(NamedTuple):
    """One line of an events file (fields the scoring does not need may be absent)."""

    t: float
    modality: str
    hypotheses: tuple[EventHypothesis, ...]
    """Best first."""
    receptors: int
    """Receptors in the map after the event."""
    pose: Pose | None = None
    cls: int = -1
    similarity: float = math.nan
    continuity: float = math.nan
    edges: int = -1
    line: int = 0
    """Line number in the file (1-based; 0 if not read from a file)."""


@dataclass(frozen=True, eq=False)
class Scores:
    """Scores of one method on one set of queries.

    ``precision``, ``recall`` and ``thresholds`` (``float64``, shape ``(k,)``)
    are the curve's points, highest threshold first.
    """

    name: str
    auc_pr: float
    r_at_100p: float
    r_at_99p: float
    queries: int
    answered: int
    correct: int
    revisits: int
    too_recent: int = 0
    """Answers dropped because their receptor was 60 s old or younger (dtem only)."""
    precision: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    recall: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    thresholds: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    def summary(self) -> dict[str, Any]:
        """The scalar fields, JSON-ready (NaN becomes None)."""

        def clean(x: float) -> float | None:
            return None if math.isnan(x) else round(x, 6)

        return {
            "name": self.name,
            "auc_pr": clean(self.auc_pr),
            "r_at_100p": clean(self.r_at_100p),
            "r_at_99p": clean(self.r_at_99p),
            "queries": self.queries,
            "answered": self.answered,
            "correct": self.correct,
            "revisits": self.revisits,
            "too_recent": self.too_recent,
        }


# -- ground truth ------------------------------------------------------------------


def _wrap(angle: np.ndarray) -> np.ndarray:
    return np.abs((angle + np.pi) % (2 * np.pi) - np.pi)


def _same_pose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether poses ``a`` and ``b`` (broadcastable ``(..., 3)``) are at the same place."""
    dx = a[..., 0] - b[..., 0]
    dy = a[..., 1] - b[..., 1]
    close = dx * dx + dy * dy <= MAX_DISTANCE * MAX_DISTANCE
    result: np.ndarray = close & (_wrap(a[..., 2] - b[..., 2]) <= MAX_HEADING)
    return result


def _same_phase(a: np.ndarray, b: np.ndarray, tolerance: float) -> np.ndarray:
    d = np.abs(a - b) % 1.0
    result: np.ndarray = np.minimum(d, 1.0 - d) <= tolerance
    return result


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Where every scan of a log was: poses ``(n, 3)``, or lap phases ``(n,)``.

    Exactly one of ``poses`` and ``phase`` is set. ``t`` (``(n,)``,
    non-decreasing) is the scans' clock; ``lap_starts`` (row indices) is set
    with ``phase``, and ``lap_tolerance`` is the fraction of a lap within which
    two phases are at the same place.
    """

    t: np.ndarray
    poses: np.ndarray | None = None
    phase: np.ndarray | None = None
    lap_starts: np.ndarray | None = None
    lap_tolerance: float = LAP_TOLERANCE

    @property
    def size(self) -> int:
        return int(self.t.shape[0])

    def older_end(self, idx: np.ndarray) -> np.ndarray:
        """For queries ``idx`` ``(q,)``: the scans older than 60 s are ``[0, end)``.

        Returns ``int64`` of shape ``(q,)``.
        """
        ends: np.ndarray = np.searchsorted(self.t, self.t[idx] - MIN_AGE, side="left")
        return ends.astype(np.int64)

    def same_place(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether scans ``i`` and ``j`` (broadcastable index arrays) are at the same place."""
        if self.poses is not None:
            return _same_pose(self.poses[i], self.poses[j])
        assert self.phase is not None
        return _same_phase(self.phase[i], self.phase[j], self.lap_tolerance)

    def at_pose(self, i: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Whether scans ``i`` ``(q,)`` are at the same place as ``poses`` ``(q, 3)``."""
        if self.poses is None:
            raise EvaluationError("this log has no poses to compare answers' poses with")
        return _same_pose(self.poses[i], poses)

    def is_revisit(self, idx: np.ndarray) -> np.ndarray:
        """Whether each query ``idx`` ``(q,)`` revisits a place; ``bool`` ``(q,)``."""
        idx = np.asarray(idx, dtype=np.int64)
        ends = self.older_end(idx)
        out = np.zeros(idx.shape[0], dtype=bool)
        block = max(1, 4_000_000 // max(self.size, 1))
        for lo in range(0, idx.shape[0], block):
            q = idx[lo : lo + block]
            e = ends[lo : lo + block]
            width = int(e.max(initial=0))
            if width == 0:
                continue
            cols = np.arange(width)
            hit = self.same_place(q[:, None], cols[None, :]) & (cols[None, :] < e[:, None])
            out[lo : lo + block] = hit.any(axis=1)
        return out


def find_laps(ranges: np.ndarray, rate: float) -> tuple[np.ndarray, int]:
    """Lap starts of a robot that drives the same round again and again.

    Parameters
    ----------
    ranges
        ``(n, b)`` readings in time order, ``rate`` rows per second.

    Returns
    -------
    (starts, period)
        ``starts``: ``int64`` ``(k,)`` row indices, ``starts[0] == 0``;
        ``period``: rows per lap. With fewer than three laps' worth of rows
        (or laps under 60 s) there is one lap and the period is ``n``.
        The method is in the module docstring.
    """
    x = np.minimum(np.asarray(ranges, dtype=np.float64), CLIP_RANGE)
    n = x.shape[0]
    lo = math.ceil(MIN_AGE * rate)
    hi = n // 3
    if hi < lo:
        return np.zeros(1, dtype=np.int64), n
    lags = np.arange(lo, hi + 1)
    misfit = np.array([np.abs(x[lag:] - x[:-lag]).mean() for lag in lags])
    period = int(lags[np.argmin(misfit)])
    starts = [0]
    reference = x[:period]
    while True:
        centre = starts[-1] + period
        first = max(starts[-1] + 1, int(centre - 0.2 * period))
        last = min(int(centre + 0.2 * period), n - period)
        if first > last:
            break
        err = [np.abs(x[c : c + period] - reference).mean() for c in range(first, last + 1)]
        starts.append(first + int(np.argmin(err)))
    return np.asarray(starts, dtype=np.int64), period


def _phases(n: int, starts: np.ndarray, period: int) -> np.ndarray:
    rows = np.arange(n)
    lap = np.searchsorted(starts, rows, side="right") - 1
    ends = np.append(starts[1:], starts[-1] + period)
    length = (ends - starts)[lap]
    result: np.ndarray = lap + (rows - starts[lap]) / length
    return result


def ground_truth(
    scans: Sequence[Scan], rate: float = SONAR_RATE, lap_tolerance: float = LAP_TOLERANCE
) -> GroundTruth:
    """The ground truth of a log: its poses, or its lap phases if it has no poses.

    Parameters
    ----------
    scans
        All scans of the log, in time order.
    rate
        Rows per second, used to find laps in a log without poses.
    lap_tolerance
        Fraction of a lap within which two scans of such a log are at the same place.

    Raises
    ------
    EvaluationError
        No scans, or some scans have a pose and others not.
    """
    if not scans:
        raise EvaluationError("no scans to evaluate on")
    t = np.array([s.t for s in scans], dtype=np.float64)
    if np.any(np.diff(t) < 0):
        raise EvaluationError("scan times must not decrease")
    with_pose = sum(s.pose is not None for s in scans)
    if with_pose == len(scans):
        poses = np.array([s.pose for s in scans], dtype=np.float64)
        return GroundTruth(t=t, poses=poses)
    if with_pose:
        raise EvaluationError(f"{with_pose} of {len(scans)} scans have a pose: all or none")
    starts, period = find_laps(_stack_ranges(scans), rate)
    return GroundTruth(
        t=t,
        phase=_phases(len(scans), starts, period),
        lap_starts=starts,
        lap_tolerance=lap_tolerance,
    )


def _stack_ranges(scans: Sequence[Scan]) -> np.ndarray:
    widths = {s.ranges.shape[0] for s in scans}
    if len(widths) != 1:
        raise EvaluationError(f"scans of different widths {sorted(widths)}: one sensor per log")
    return np.stack([s.ranges for s in scans]).astype(np.float64)


# -- the precision-recall curve --------------------------------------------------


def precision_recall(
    name: str,
    score: np.ndarray,
    correct: np.ndarray,
    revisit: np.ndarray,
    too_recent: int = 0,
) -> Scores:
    """Score answers to queries, as the module docstring defines.

    Parameters
    ----------
    name
        The method's name in reports.
    score
        ``float64`` ``(q,)``, one per query; NaN where the query has no answer.
    correct
        ``bool`` ``(q,)``: the answer is at the query's place (ignored where
        there is no answer).
    revisit
        ``bool`` ``(q,)``: the query is a revisit (the positives).
    too_recent
        Carried into the result for the report.
    """
    score = np.asarray(score, dtype=np.float64)
    correct = np.asarray(correct, dtype=bool)
    revisit = np.asarray(revisit, dtype=bool)
    if not score.shape == correct.shape == revisit.shape or score.ndim != 1:
        raise ValueError("score, correct and revisit must have the same shape (q,)")
    positives = int(revisit.sum())
    answered = ~np.isnan(score)
    s = score[answered]
    hit = (correct & revisit)[answered]
    order = np.argsort(-s, kind="stable")
    s, hit = s[order], hit[order]
    tp = np.cumsum(hit)
    retrieved = np.arange(1, s.shape[0] + 1)
    last_of_tie = np.append(s[1:] != s[:-1], True) if s.size else np.zeros(0, dtype=bool)
    tp, retrieved, thresholds = tp[last_of_tie], retrieved[last_of_tie], s[last_of_tie]
    precision = tp / np.maximum(retrieved, 1)
    if positives:
        recall = tp / positives
        auc = float(np.sum(np.diff(recall, prepend=0.0) * precision))
        r100 = float(recall[precision >= 1.0 - 1e-12].max(initial=0.0))
        r99 = float(recall[precision >= 0.99 - 1e-12].max(initial=0.0))
    else:
        recall = np.full(tp.shape, np.nan)
        auc = r100 = r99 = math.nan
    return Scores(
        name=name,
        auc_pr=auc,
        r_at_100p=r100,
        r_at_99p=r99,
        queries=int(score.shape[0]),
        answered=int(answered.sum()),
        correct=int(hit.sum()),
        revisits=positives,
        too_recent=too_recent,
        precision=precision.astype(np.float64),
        recall=recall.astype(np.float64),
        thresholds=thresholds.astype(np.float64),
    )


# -- dtem's events ---------------------------------------------------------------


def _number(obj: dict[str, Any], key: str, where: str, *, required: bool = True) -> float:
    value = obj.get(key)
    if value is None and not required:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise EventsFormatError(f"{where}: {key!r} must be a finite number, got {value!r}")
    return float(value)


def _integer(obj: dict[str, Any], key: str, where: str, *, default: int | None = None) -> int:
    value = obj.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise EventsFormatError(f"{where}: {key!r} must be an integer, got {value!r}")
    return value


def _pose(value: Any, where: str) -> Pose | None:
    if value is None:
        return None
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
    ):
        raise EventsFormatError(f"{where}: a pose is [x, y, θ] or null, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _parse_event(obj: Any, line: int, where: str) -> Event:
    if not isinstance(obj, dict):
        raise EventsFormatError(f"{where}: an event is a JSON object")
    modality = obj.get("modality")
    if not isinstance(modality, str):
        raise EventsFormatError(f"{where}: 'modality' must be a string, got {modality!r}")
    raw = obj.get("hypotheses")
    if not isinstance(raw, list):
        raise EventsFormatError(f"{where}: 'hypotheses' must be a list, got {raw!r}")
    hyps = []
    for k, h in enumerate(raw):
        at = f"{where}: hypothesis {k}"
        if not isinstance(h, dict):
            raise EventsFormatError(f"{at}: must be an object")
        hid = _integer(h, "id", at)
        if hid < 0:
            raise EventsFormatError(f"{at}: 'id' must not be negative")
        hyps.append(
            EventHypothesis(
                id=hid,
                seq_id=_integer(h, "seq_id", at, default=-1),
                activity=_number(h, "activity", at),
                pose=_pose(h.get("pose"), at),
                sensors=_integer(h, "sensors", at, default=1),
                confidence=_number(h, "confidence", at, required=False),
                verified=h.get("verified") is True,
            )
        )
    receptors = _integer(obj, "receptors", where)
    if receptors < 0:
        raise EventsFormatError(f"{where}: 'receptors' must not be negative")
    return Event(
        t=_number(obj, "t", where),
        modality=modality,
        hypotheses=tuple(hyps),
        receptors=receptors,
        pose=_pose(obj.get("pose"), where),
        cls=_integer(obj, "cls", where, default=-1),
        similarity=_number(obj, "similarity", where, required=False),
        continuity=_number(obj, "continuity", where, required=False),
        edges=_integer(obj, "edges", where, default=-1),
        line=line,
    )


def read_events(path: str | os.PathLike[str]) -> list[Event]:
    """Read a JSONL events file (one event object a line; blank lines skipped).

    Required per line: ``t``, ``modality``, ``hypotheses`` (each with ``id``
    and ``activity``), ``receptors``; ``pose``, ``cls``, ``similarity``,
    ``continuity``, ``edges`` and a hypothesis' ``seq_id``, ``pose``,
    ``sensors`` are read where present. Unknown keys are ignored.

    Raises
    ------
    EventsFormatError
        The file is missing, or a line is not a valid event (with its number),
        or a modality's times go backwards.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise EventsFormatError(f"{p}: cannot read events: {exc}") from exc
    events: list[Event] = []
    last: dict[str, float] = {}
    for line, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip():
            continue
        where = f"{p}:{line}"
        try:
            obj = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise EventsFormatError(f"{where}: not JSON: {exc.msg}") from exc
        event = _parse_event(obj, line, where)
        if event.t < last.get(event.modality, -math.inf):
            raise EventsFormatError(f"{where}: time {event.t} is before the previous event's")
        last[event.modality] = event.t
        events.append(event)
    return events


def receptor_creation(events: Sequence[Event]) -> np.ndarray:
    """Index of the event that created each receptor id, from the ``receptors`` counts.

    Receptor ``i`` was created at the first event whose running maximum of
    ``receptors`` exceeds ``i``. Returns ``int64`` of shape ``(r,)`` where ``r``
    is the largest count.
    """
    if not events:
        return np.zeros(0, dtype=np.int64)
    counts = np.maximum.accumulate(np.array([e.receptors for e in events], dtype=np.int64))
    ids = np.arange(int(counts[-1]))
    result: np.ndarray = np.searchsorted(counts, ids, side="right").astype(np.int64)
    return result


def event_scan_indices(t: np.ndarray, events: Sequence[Event]) -> np.ndarray:
    """The scan at each event's time: ``int64`` ``(e,)`` indices into ``t`` ``(n,)``.

    Raises
    ------
    EvaluationError
        An event is more than 1 ms away from every scan.
    """
    et = np.array([e.t for e in events], dtype=np.float64)
    if et.size == 0:
        return np.zeros(0, dtype=np.int64)
    right = np.clip(np.searchsorted(t, et, side="left"), 0, t.shape[0] - 1)
    left = np.clip(right - 1, 0, t.shape[0] - 1)
    pick = np.where(np.abs(t[left] - et) <= np.abs(t[right] - et), left, right)
    # among scans sharing one time (a clamped clock) take the first
    pick = np.searchsorted(t, t[pick], side="left")
    off = np.abs(t[pick] - et)
    bad = np.flatnonzero(off > _TIME_TOLERANCE)
    if bad.size:
        e = events[int(bad[0])]
        raise EvaluationError(
            f"event at t={e.t} (line {e.line}) matches no scan of the log "
            f"(nearest {t[pick[bad[0]]]}); {bad.size} such event(s): wrong log?"
        )
    return pick.astype(np.int64)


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
    return precision_recall(name, score, correct, truth.is_revisit(query), int(recent.sum()))


# -- baselines ---------------------------------------------------------------------


def _is_ring(scan: Scan) -> bool:
    n = scan.ranges.shape[0]
    if scan.angle_min is None or scan.angle_max is None or n < 2:
        return False
    step = (scan.angle_max - scan.angle_min) / (n - 1)
    return bool(abs(abs(step) * n - 2 * math.pi) < 1e-6)


def _span(scan: Scan) -> float:
    """The angle the beams cover (π where the log does not say)."""
    n = scan.ranges.shape[0]
    if scan.angle_min is None or scan.angle_max is None or n < 2:
        return math.pi
    step = abs(scan.angle_max - scan.angle_min) / (n - 1)
    return 2 * math.pi if _is_ring(scan) else step * (n - 1)


def sector_descriptors(ranges: np.ndarray, sectors: int = SECTORS) -> np.ndarray:
    """Range-sector descriptors: ranges clipped at 20 m, averaged over equal sectors.

    Parameters
    ----------
    ranges
        ``(n, b)`` ranges in metres.
    sectors
        Sectors wanted; ``min(sectors, b)`` are made, beam ``k`` falls in
        sector ``floor(k · s / b)``.

    Returns
    -------
    ``float32`` ``(n, s)``.
    """
    r = np.minimum(np.asarray(ranges, dtype=np.float64), CLIP_RANGE)
    b = r.shape[1]
    s = min(sectors, b)
    which = (np.arange(b) * s) // b
    starts = np.searchsorted(which, np.arange(s), side="left")
    sums = np.add.reduceat(r, starts, axis=1)
    counts = np.diff(np.append(starts, b))
    result: np.ndarray = (sums / counts).astype(np.float32)
    return result


def _shifted(desc: np.ndarray, max_shift: int, ring: bool) -> np.ndarray:
    """``(n, 2·max_shift + 1, s)`` copies of ``desc`` ``(n, s)`` shifted by whole sectors."""
    s = desc.shape[1]
    out = np.empty((desc.shape[0], 2 * max_shift + 1, s), dtype=np.float32)
    for k, shift in enumerate(range(-max_shift, max_shift + 1)):
        idx = np.arange(s) + shift
        idx = idx % s if ring else np.clip(idx, 0, s - 1)
        out[:, k, :] = desc[:, idx]
    return out


@cache
def _distance_kernel() -> Callable[..., None]:
    import numba  # heavy: imported on first use only

    @numba.njit(parallel=True, cache=True, fastmath=True)  # type: ignore[misc, unused-ignore]
    def kernel(
        desc: np.ndarray, shifted: np.ndarray, rows: np.ndarray, ends: np.ndarray, out: np.ndarray
    ) -> None:
        s = desc.shape[1]
        n_shift = shifted.shape[1]
        for a in numba.prange(rows.shape[0]):
            i = rows[a]
            for j in range(ends[a]):
                best = np.float32(np.inf)
                for k in range(n_shift):
                    acc = np.float32(0.0)
                    for m in range(s):
                        acc += abs(desc[i, m] - shifted[j, k, m])
                    best = min(best, acc)
                out[a, j] = best / s

    return kernel  # type: ignore[no-any-return, unused-ignore]


def _distances(
    desc: np.ndarray, shifted: np.ndarray, rows: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    """Distances of scans ``rows`` ``(r,)`` to scans ``[0, ends[a])``; ``(r, n)``, inf beyond."""
    out = np.full((rows.shape[0], desc.shape[0]), np.inf, dtype=np.float32)
    _distance_kernel()(
        np.ascontiguousarray(desc),
        np.ascontiguousarray(shifted),
        np.ascontiguousarray(rows, dtype=np.int64),
        np.ascontiguousarray(ends, dtype=np.int64),
        out,
    )
    return out


class Matches(NamedTuple):
    """A baseline's answers: ``query``, ``score`` and ``answer``, each of shape ``(q,)``.

    ``query`` and ``answer`` are ``int64`` scan indices, ``score`` is ``float64``
    (minus the distance; NaN where the query has no older candidate, and then
    ``answer`` is 0).
    """

    query: np.ndarray
    score: np.ndarray
    answer: np.ndarray


def baseline_matches(
    scans: Sequence[Scan],
    query_idx: np.ndarray | None = None,
    *,
    sequence_length: int = SEQUENCE_LENGTH,
    verify_k: int = 0,
) -> dict[str, Matches]:
    """The two baselines' answers to queries ``query_idx`` of a log (no scoring).

    Parameters
    ----------
    scans
        All scans of the log, in time order (the database and the sequences).
    query_idx
        ``int`` ``(q,)`` indices into ``scans``; sorted and made unique.
        ``None`` for all scans.
    sequence_length
        Scans per sequence of the sequence baseline.
    verify_k
        With ``verify_k > 0`` (laser logs), also the two-step pipeline: the
        nearest neighbour's ``verify_k`` best candidates, each verified
        against the query scan with dtem's scan matcher; the answer is the
        best verified, scored by its confidence without activity.

    Returns
    -------
    ``{"nearest-neighbour": Matches, "sequence-10": Matches}`` (the number is
    ``sequence_length``), and ``"nn-topK+verify"`` with ``verify_k``.
    """
    if not scans:
        raise EvaluationError("no scans to evaluate on")
    if sequence_length < 1:
        raise ValueError("sequence_length must be at least 1")
    n = len(scans)
    q = np.arange(n) if query_idx is None else np.unique(np.asarray(query_idx, dtype=np.int64))
    if q.size and (q[0] < 0 or q[-1] >= n):
        raise EvaluationError("query indices outside the log")
    t = np.array([s.t for s in scans], dtype=np.float64)
    if np.any(np.diff(t) < 0):
        raise EvaluationError("scan times must not decrease")
    desc = sector_descriptors(_stack_ranges(scans))
    width = _span(scans[0]) / desc.shape[1]
    max_shift = math.floor(math.radians(MAX_SHIFT_DEG) / width + 1e-9)
    shifted = _shifted(desc, max_shift, _is_ring(scans[0]))
    ends = np.searchsorted(t, t[q] - MIN_AGE, side="left").astype(np.int64)

    # rows of the distance matrix the sequences need, and how far along each
    L = sequence_length
    need = np.zeros(n, dtype=np.int64)
    np.maximum.at(need, q, ends)
    for k in range(1, L):
        ok = q - k >= 0
        np.maximum.at(need, q[ok] - k, np.maximum(ends[ok] - k, 0))
    rows = np.flatnonzero(need > 0)
    logger.info("baselines: %d queries, %d distance rows", q.size, rows.size)
    dist = _distances(desc, shifted, rows, need[rows])
    pos = np.full(n, -1, dtype=np.int64)
    pos[rows] = np.arange(rows.size)

    verify = verify_k > 0 and not _is_ring(scans[0])
    vf_score = np.full(q.size, np.nan)
    vf_ans = np.zeros(q.size, dtype=np.int64)
    verifier = _ScanVerifier(scans) if verify else None
    nn_score = np.full(q.size, np.nan)
    nn_ans = np.zeros(q.size, dtype=np.int64)
    seq_score = np.full(q.size, np.nan)
    seq_ans = np.zeros(q.size, dtype=np.int64)
    for a, (i, end) in enumerate(zip(q.tolist(), ends.tolist(), strict=True)):
        if end == 0:
            continue
        row = dist[pos[i], :end]
        j = int(np.argmin(row))
        nn_score[a], nn_ans[a] = -float(row[j]), j
        if verifier is not None:
            k = min(verify_k, end)
            top = np.argpartition(row, k - 1)[:k] if k < end else np.arange(end)
            top = top[np.lexsort((top, row[top]))]  # nearest first, ties by index
            vf_score[a], vf_ans[a] = verifier.best(i, top)
        if i < L - 1 or end < L:
            continue
        # candidate j's sequence is j-L+1..j, the query's i-L+1..i
        acc = np.zeros(end - (L - 1), dtype=np.float64)
        for k in range(L):
            acc += dist[pos[i - k], L - 1 - k : end - k]
        j = int(np.argmin(acc))
        seq_score[a], seq_ans[a] = -float(acc[j]) / L, j + L - 1
    out = {
        "nearest-neighbour": Matches(q, nn_score, nn_ans),
        f"sequence-{L}": Matches(q, seq_score, seq_ans),
    }
    if verify:
        out[f"nn-top{verify_k}+verify"] = Matches(q, vf_score, vf_ans)
    return out


class _ScanVerifier:
    """The standard two-step pipeline's second step, with dtem's own matcher
    and scoring (:mod:`dtem.core.recognition`): every scan of the log is a
    keyframe, the beams' geometry from the log, the laser defaults otherwise."""

    def __init__(self, scans: Sequence[Scan]) -> None:
        from dtem.core.params import RecognitionParams
        from dtem.core.recognition import MatcherSettings

        s0 = scans[0]
        half = math.pi / 2
        self.p = RecognitionParams(
            angle_min=s0.angle_min if s0.angle_min is not None else -half,
            angle_max=s0.angle_max if s0.angle_max is not None else half,
        )
        self.settings = MatcherSettings(inlier=self.p.inlier, spacing=self.p.spacing)
        self.scans = scans
        self._points: dict[int, np.ndarray] = {}

    def points(self, i: int) -> np.ndarray:
        from dtem.core.recognition import scan_points

        pts = self._points.get(i)
        if pts is None:
            p = self.p
            pts = scan_points(self.scans[i].ranges, p.angle_min, p.angle_max, p.max_range)
            self._points[i] = pts
        return pts

    def best(self, i: int, candidates: np.ndarray) -> tuple[float, int]:
        """``(confidence, scan)`` of the candidate that verifies best (first on ties)."""
        from dtem.core.recognition import match_scans, thin_points
        from dtem.core.recognition.recognizer import confidence, evidence

        p = self.p
        query = thin_points(self.points(i), p.spacing)
        best_e, best_j = -1, int(candidates[0])
        for j in candidates.tolist():
            m = match_scans(query, self.points(j), self.settings)
            e = evidence(m, p.place_radius, p.place_heading)
            if e > best_e:
                best_e, best_j = e, j
        return confidence(best_e, 0.0, p.confirm), best_j


def baseline_scores(
    scans: Sequence[Scan],
    query_idx: np.ndarray | None = None,
    *,
    truth: GroundTruth | None = None,
    sequence_length: int = SEQUENCE_LENGTH,
    verify_k: int = 0,
) -> dict[str, Scores]:
    """The two baselines of the README, scored on queries ``query_idx`` of a log.

    Parameters
    ----------
    scans
        All scans of the log, in time order (the database and the sequences).
    query_idx
        ``int`` ``(q,)`` indices into ``scans``; sorted and made unique.
        ``None`` for all scans (the README's table).
    truth
        The log's ground truth, if already computed (:func:`ground_truth`).
    sequence_length
        Scans per sequence of the sequence baseline.

    Returns
    -------
    ``{"nearest-neighbour": Scores, "sequence-10": Scores}`` (the number is
    ``sequence_length``).
    """
    truth = truth or ground_truth(scans)
    matches = baseline_matches(scans, query_idx, sequence_length=sequence_length, verify_k=verify_k)
    out: dict[str, Scores] = {}
    revisit: np.ndarray | None = None
    for name, m in matches.items():
        if revisit is None:
            revisit = truth.is_revisit(m.query)
        out[name] = precision_recall(name, m.score, truth.same_place(m.query, m.answer), revisit)
    return out


# -- the whole evaluation ----------------------------------------------------------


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
            "results": [r.summary() for r in self.results],
        }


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


def _table(report: Report) -> Iterable[str]:
    yield f"log: {report.log} ({report.scans} scans), {report.events} events"
    if report.lap_starts is not None:
        yield f"no poses: laps start at rows {list(report.lap_starts)}"
    yield (
        f"{'method':<22} {'AUC-PR':>7} {'R@100P':>7} {'R@99P':>7} "
        f"{'queries':>8} {'answered':>9} {'correct':>8} {'revisits':>9}"
    )

    def fmt(x: float) -> str:
        return "    n/a" if math.isnan(x) else f"{x:7.3f}"

    for r in report.results:
        yield (
            f"{r.name:<22} {fmt(r.auc_pr)} {fmt(r.r_at_100p)} {fmt(r.r_at_99p)} "
            f"{r.queries:>8} {r.answered:>9} {r.correct:>8} {r.revisits:>9}"
        )
    for r in report.results:
        if r.too_recent:
            yield f"{r.name}: {r.too_recent} answer(s) not counted, receptor 60 s old or younger"
    if report.queries == "scans":
        yield "(every scan a query; dtem answers with its newest event at or before it)"
    elif report.all_scans:
        yield "(baselines queried on all scans; dtem on its events)"


def _run(args: argparse.Namespace) -> int:
    from .bags import log_source

    log = log_source(args.log, args.scan_topic, args.odom_topic)
    report = evaluate(
        log,
        args.events,
        queries=args.queries,
        all_scans=args.all_scans,
        verify_k=args.verify_k,
    )
    if args.json:
        print(json.dumps(report.to_json(), indent=2))
    else:
        for line in _table(report):
            print(line)
    return 0


def register(subparsers: Any) -> None:
    """Add ``dtem eval LOG --events EVENTS [--json] [--all-scans]``."""
    parser = subparsers.add_parser(
        "eval",
        help="score revisit recognition of an events file against a log, with baselines",
        description="Score dtem's events against the log they came from (convention of "
        "the shared data README) beside three baselines: single-scan nearest neighbour, "
        "10-scan sequence matching, and the nearest neighbour's top K verified by "
        "dtem's scan matcher (the standard two-step pipeline).",
    )
    parser.add_argument("log", help="the log (or ROS bag) the events were computed from")
    parser.add_argument("--events", required=True, help="JSONL file, one event a line")
    parser.add_argument("--json", action="store_true", help="print a JSON object")
    parser.add_argument(
        "--queries",
        choices=("scans", "events"),
        default="scans",
        help="scans (default): every scan is a query, dtem answering with its newest "
        "event at or before it; events: one query per event",
    )
    parser.add_argument(
        "--verify-k",
        type=int,
        default=VERIFY_K,
        metavar="K",
        help=f"the two-step baseline verifies the nearest neighbour's K best candidates "
        f"with dtem's scan matcher (default {VERIFY_K}; 0: leave it out)",
    )
    parser.add_argument(
        "--all-scans",
        action="store_true",
        help="with --queries events: query the baselines with every scan of the log",
    )
    from .bags import add_topic_args

    add_topic_args(parser)
    parser.set_defaults(func=_run)
