"""Values the learner returns: hypotheses, updates (one per event) and predictions.

They are immutable named tuples: cheap to build in bulk (``feed_events``),
comparable, and plain to serialise.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["Hypothesis", "Pose", "Prediction", "RemoteHypothesis", "Update"]

Pose = tuple[float, float, float]
"""``(x, y, θ)``: carried for evaluation and display only, never used to map."""


class Hypothesis(NamedTuple):
    """One localisation hypothesis: an active receptor."""

    id: int
    seq_id: int
    activity: float
    pose: Pose | None
    """The pose at which the receptor was created, where known."""
    sensors: int
    """1 + the number of modalities whose cross edges contributed to it."""


class RemoteHypothesis(NamedTuple):
    """An entry of another modality's activity list, as ``feed_remote`` takes it."""

    id: int
    seq_id: int
    activity: float
    sensors: int = 1


class Prediction(NamedTuple):
    """An anticipated (imagined) event, ALGORITHM §4."""

    t: float
    """When the event was expected (the stream's clock)."""
    id: int
    """The receptor that was imagined."""
    seq_id: int
    cls: int
    activity: float
    """Its imagined activity, already damped by ``d_im``."""
    kept: bool
    """Whether it joined the imagined set (activity above ``alpha_low``)."""


class Update(NamedTuple):
    """What one event did to the map."""

    t: float
    cls: int
    similarity: float
    pose: Pose | None
    hypotheses: tuple[Hypothesis, ...]
    """The published activity list, best first (at most ``m_pub``)."""
    continuity: float
    created: int | None
    """Id of the receptor this event created, or None."""
    receptors: int
    """Receptors in the map after the event (mirrors excluded)."""
    edges: int
    """Internal edges in the map after the event."""
    imagined: tuple[Prediction, ...] = ()
    """Anticipated events imagined since the previous event, in time order."""
