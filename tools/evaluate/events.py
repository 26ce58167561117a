"""dtem's events file (JSONL): its values, the reader, receptors' creation, events' scans."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from dtem.core.types import Pose

from .errors import EvaluationError, EventsFormatError

__all__ = [
    "Event",
    "EventHypothesis",
    "event_scan_indices",
    "read_events",
    "receptor_creation",
]


_TIME_TOLERANCE = 1e-3  # seconds between an event's time and its scan's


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
