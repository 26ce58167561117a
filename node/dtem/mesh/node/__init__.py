"""A mapper node: one modality's learner on the mesh (docs/architecture.md,
"The node"). :class:`MapperNode` is in :mod:`.mapper`; the concerns it calls
each have their module (see there)."""

from __future__ import annotations

from .config import Clock, LearnerLike, NodeConfig, NodeError
from .mapper import MapperNode

__all__ = ["Clock", "LearnerLike", "MapperNode", "NodeConfig", "NodeError"]
