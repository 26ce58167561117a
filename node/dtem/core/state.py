"""A learner's state as plain arrays and scalars: what :class:`~.learner.Learner`
exposes (:meth:`~.learner.Learner.state`) and is built from
(:meth:`~.learner.Learner.from_state`), and all that the snapshot codec
(:mod:`.snapshot`) and the exporters (:mod:`.export`) read. Neither of them
knows the learner's attributes, nor does the learner know their formats.

``arrays`` holds the named arrays in the snapshot's order: ``rf`` (the
receptor rows of ``graph.SNAPSHOT_RF``, then the creation pose x, y, θ; 0
where none), ``ri`` (``graph.SNAPSHOT_RI``), ``ef`` and ``ei`` (``graph``'s
``EF_*`` and ``EI_*`` order, every edge slot up to the high-water mark),
``gs`` and ``gf`` (the procedure's scalars), ``clu_*`` (the clusterer's
arrays) and ``pre_window`` (the preprocessor's window). A state a learner
gives shares memory with it: read it before the learner's next input.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import graph as g
from .params import Params
from .types import Pose

__all__ = ["LearnerState", "RecognitionState"]


@dataclass
class RecognitionState:
    """What a modality that verifies keeps beside the graph (change 6)."""

    keyframes: dict[str, np.ndarray] | None
    """The keyframes' arrays (receptor ids, times, float16 ranges,
    descriptors), or None before the first keyframe."""
    beams: int | None
    """Beams of a keyframe's scan (None without keyframes)."""
    born: np.ndarray
    """Creation time of each local receptor (float64, by id; NaN: unknown)."""
    track: list[int]
    """Local ids of the places being followed."""
    anchor: tuple[int, float, float] | None = None
    """The place confirmed last, whose route is followed (change 12): its
    local id, the confirming event's time, the confidence it had then."""


@dataclass
class LearnerState:
    """One learner as plain data (see the module docstring for ``arrays``)."""

    modality: str
    params: Params
    arrays: dict[str, np.ndarray]
    remote_index: dict[str, int]
    """Remote modality -> its index (``RI_MOD`` of its mirrors), in the order heard."""
    sample_dim: int | None
    clusterer_dim: int | None
    last_time: float | None
    samples: int
    counts: dict[str, int]
    """The learner's ``stats()``."""
    recognition: RecognitionState | None = None
    members_counted: bool = True
    """False for a map whose ``gs[G_MEMBERS]`` was not saved (snapshot
    version 1): the restore counts it instead of checking it."""
    _poses: list[Pose | None] | None = field(default=None, repr=False, compare=False)

    @property
    def remote_modalities(self) -> list[str]:
        """Remote modalities in the order they were first heard."""
        return sorted(self.remote_index, key=self.remote_index.__getitem__)

    @property
    def n_receptors(self) -> int:
        """Receptor records: local receptors and mirrors."""
        return int(self.arrays["rf"].shape[1])

    def ri(self, field_index: int) -> np.ndarray:
        """Receptor int field ``field_index`` (a ``graph.RI_*``) of every receptor."""
        for j, (view, f) in enumerate(g.SNAPSHOT_RI):
            if view == "ri" and f == field_index:
                row: np.ndarray = self.arrays["ri"][j]
                return row
        raise KeyError(f"RI field {field_index} is not saved")

    def rf(self, field_index: int) -> np.ndarray:
        """Receptor float field ``field_index`` (a ``graph.RF_*``) of every receptor."""
        row: np.ndarray = self.arrays["rf"][g.SNAPSHOT_RF.index(field_index)]
        return row

    def poses(self) -> list[Pose | None]:
        """Creation pose of each receptor record (None for mirrors and where
        none was given)."""
        if self._poses is None:
            n = self.n_receptors
            rows = self.arrays["rf"][len(g.SNAPSHOT_RF) :]
            out: list[Pose | None] = [None] * n
            has = np.flatnonzero((self.ri(g.RI_HASPOSE) == 1) & (self.ri(g.RI_MOD) < 0))
            for i, p in zip(has.tolist(), rows[:, has].T.tolist(), strict=True):
                out[i] = (p[0], p[1], p[2])
            self._poses = out
        return self._poses
