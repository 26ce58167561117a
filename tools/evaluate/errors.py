"""The evaluation's errors: inputs that do not fit together, a bad events file."""

from __future__ import annotations

from dtem.core.errors import DtemError

__all__ = [
    "EvaluationError",
    "EventsFormatError",
]


class EvaluationError(DtemError, ValueError):  # type: ignore[misc, unused-ignore]
    """The evaluation's inputs do not fit together (events and log, ground truth)."""


class EventsFormatError(EvaluationError):
    """The events file is missing or one of its lines is not a valid event."""
