"""Values the learner returns: hypotheses, updates (one per event) and predictions.

Hypotheses and predictions are immutable named tuples; an Update is an
immutable value that behaves like one (see :class:`Update`).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple

__all__ = [
    "SNAPSHOT_FORMAT",
    "Hypothesis",
    "Pose",
    "Prediction",
    "RemoteHypothesis",
    "Update",
    "UpdateValues",
]

SNAPSHOT_FORMAT = "dtem.map"
"""The one name of a map snapshot: of the learner's bytes (:mod:`.snapshot`) and
of the wire's snapshot message that carries them (``dtem.wire.SnapshotHeader``)."""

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
    confidence: float
    """What to threshold: the activity where the modality verifies nothing,
    else the verification combined with the activity (docs/algorithm.md,
    change 6). Lists are sorted by it."""
    verified: bool = False
    """Whether the current scan was aligned to the receptor's keyframe."""
    offset: Pose | None = None
    """Where verified: the current scan's pose ``(dx, dy, dθ)`` in the frame
    of the receptor's keyframe (metres, radians)."""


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


UpdateValues = tuple[
    float,
    int,
    float,
    Pose | None,
    tuple[Hypothesis, ...],
    float,
    int | None,
    int,
    int,
    tuple[Prediction, ...],
]
"""An Update's fields, in order."""


class Update:
    """What one event did to the map: an immutable value.

    Built with the fields in this order, like a named tuple (``Update(t, cls,
    similarity, pose, hypotheses, continuity, created, receptors, edges)``);
    compared, hashed, unpacked and pickled by its fields. ``feed_events``
    returns Updates that read their fields from the batch's output rows when
    first asked (:mod:`.updates`): the same values, built only where used.
    """

    __slots__ = ("_v",)
    _fields = (
        "t",
        "cls",
        "similarity",
        "pose",
        "hypotheses",
        "continuity",
        "created",
        "receptors",
        "edges",
        "imagined",
    )
    _v: UpdateValues

    def __init__(
        self,
        t: float,
        cls: int,
        similarity: float,
        pose: Pose | None,
        hypotheses: tuple[Hypothesis, ...],
        continuity: float,
        created: int | None,
        receptors: int,
        edges: int,
        imagined: tuple[Prediction, ...] = (),
    ) -> None:
        self._v = (
            t, cls, similarity, pose, hypotheses, continuity, created, receptors, edges, imagined
        )  # fmt: skip

    @classmethod
    def of(cls, values: UpdateValues) -> Update:
        """An Update of its field values, in field order (no copying)."""
        u = object.__new__(cls)
        u._v = values
        return u

    def values(self) -> UpdateValues:
        """The field values, in field order."""
        return self._v

    @property
    def t(self) -> float:
        """Time of the event (the stream's clock)."""
        return self.values()[0]

    @property
    def cls(self) -> int:
        """The event's class (cluster)."""
        return self.values()[1]

    @property
    def similarity(self) -> float:
        return self.values()[2]

    @property
    def pose(self) -> Pose | None:
        return self.values()[3]

    @property
    def hypotheses(self) -> tuple[Hypothesis, ...]:
        """The published activity list, best first (at most ``m_pub``)."""
        return self.values()[4]

    @property
    def continuity(self) -> float:
        return self.values()[5]

    @property
    def created(self) -> int | None:
        """Id of the receptor this event created, or None."""
        return self.values()[6]

    @property
    def receptors(self) -> int:
        """Receptors in the map after the event (mirrors excluded)."""
        return self.values()[7]

    @property
    def edges(self) -> int:
        """Internal edges in the map after the event."""
        return self.values()[8]

    @property
    def imagined(self) -> tuple[Prediction, ...]:
        """Anticipated events imagined since the previous event, in time order."""
        return self.values()[9]

    def _replace(self, **changes: Any) -> Update:
        """A copy with some fields changed (as a named tuple's ``_replace``)."""
        return Update(**{**self._asdict(), **changes})

    def _asdict(self) -> dict[str, Any]:
        return dict(zip(self._fields, self.values(), strict=True))

    def __iter__(self) -> Iterator[Any]:
        return iter(self.values())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Update):
            return NotImplemented
        return self.values() == other.values()

    def __hash__(self) -> int:
        return hash(self.values())

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in zip(self._fields, self.values(), strict=True))
        return f"Update({inner})"

    def __reduce__(self) -> tuple[type[Update], UpdateValues]:
        return (Update, self.values())
