"""How a node runs (``dtem node``'s flags) and the learner API it drives."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Protocol

from dtem import wire as w
from dtem.core import Params
from dtem.core.errors import DtemError
from dtem.core.fusion import FusedLearner
from dtem.core.types import Pose, Prediction, Update

__all__ = ["Clock", "LearnerLike", "NodeConfig", "NodeError"]

Clock = Literal["source", "receipt"]
"""Which time a remote list is learned at: its own (``source``) or its receipt."""


class NodeError(DtemError):
    """A node cannot start (bad configuration)."""


class LearnerLike(FusedLearner, Protocol):
    """The learner API a node drives (:class:`dtem.core.Learner` and the
    reference): what fusion needs (:class:`dtem.core.fusion.FusedLearner`) and more."""

    params: Params

    def feed_event(
        self, t: float, cls: int, similarity: float, pose: Pose | None = None
    ) -> Update: ...
    def feed_samples(self, t: object, x: object, pose: object = None) -> list[Update]: ...
    def anticipate(self, now: float) -> Prediction | None: ...
    @property
    def next_anticipation(self) -> float | None: ...
    def to_bytes(self) -> bytes: ...
    def stats(self) -> dict[str, int]: ...
    def place_receptors(self, receptor: int, within: float) -> list[int]: ...
    def seq_of(self, receptor: int) -> int: ...
    def to_graphml(self) -> str: ...
    def to_json(self) -> dict[str, Any]: ...
    def cross_inputs(self, receptor: int) -> list[tuple[str, int, float]]: ...


@dataclass(frozen=True)
class NodeConfig:
    """How a node runs (``dtem node`` flags)."""

    mesh: str
    modality: str
    clock: Clock = "source"
    restore: bool = True
    snapshot_every: float | None = 60.0
    """Seconds between periodic snapshots (None: only on request and at exit)."""
    restore_timeout: float = 2.0
    """How long to wait for a storage to answer at start."""
    sync_timeout: float = 10.0
    """How long a lock-step sample waits for its lists before going ahead."""
    heartbeat: float = 0.5
    max_payload: int = w.MAX_PAYLOAD
    max_queued: int = 200_000
    """Input messages (a ``Samples`` batch is one) queued beyond this are dropped
    (reason ``overload``, counted in samples: a dropped batch counts its rows)."""
    progress_every: int = 512
    """Publish progress at least every this many processed inputs under load."""
    landmark_reach: float = 20.0
    """A landmark label names the receptors created within this many seconds
    of the one its cross edge goes into (the same stretch of path): one input
    labels a place, not one receptor (docs/experiments.md, experiment 5)."""
