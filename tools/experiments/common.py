"""What the experiments share: sensor configurations, running learners (in
process or on a mesh), turning updates into :mod:`dtem.tools.evaluate` events,
scoring beside the baselines, and plotting.

Learner parameters: every experiment starts from ``Params()`` (the graph's
defaults as they are) and sets only the per-modality preprocessing and
clustering of its sensors (:data:`SENSORS`), plus the variant it studies.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from dtem.tools.evaluate import (
    Event,
    EventHypothesis,
    GroundTruth,
    Scores,
    baseline_scores,
    event_scan_indices,
    ground_truth,
    score_events,
)

from dtem.core import Learner, Params
from dtem.core.types import Pose, Update

__all__ = [
    "CARMEN",
    "DATA",
    "SENSORS",
    "SONAR_CSV",
    "Backend",
    "InProcess",
    "LandmarkLearner",
    "Run",
    "Step",
    "figure",
    "params_for",
    "round_floats",
    "score_with_baselines",
    "to_events",
]

Step = tuple[float, Mapping[str, np.ndarray], Pose | None]

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
CARMEN = DATA / "carmen"
SONAR_CSV = DATA / "sonar" / "wall-following-24.csv"

_LASER = {"preprocess": {"kind": "quantiles", "bins": 18, "max_range": 10.0, "smooth": 3}}
_HALF = {"preprocess": {"kind": "quantiles", "bins": 12, "max_range": 10.0, "smooth": 3}}
SENSORS: dict[str, dict[str, Any]] = {
    # a whole scan: the configuration the mesh tests map laser halves with
    "laser": _LASER,
    "laser_left": _HALF,
    "laser_right": _HALF,
    # a simulated 16-sonar ring: sector means keep the ring's order
    "sonar": {
        "preprocess": {"kind": "sectors", "bins": 8, "max_range": 6.0, "smooth": 5},
        "clustering": {"radius": 0.2},
    },
    # 16 cones derived from a 180° scan (experiment 4)
    "sonar16": {
        "preprocess": {"kind": "sectors", "bins": 8, "max_range": 6.0, "smooth": 5},
        "clustering": {"radius": 0.2},
    },
    # the real 24-sonar ring (wall-following data)
    "sonar24": {
        "preprocess": {"kind": "sectors", "bins": 12, "max_range": 5.0, "smooth": 5},
        "clustering": {"radius": 0.15},
    },
    "odometry": {
        "preprocess": {"kind": "none", "scale": 1.0, "smooth": 4},
        "clustering": {"radius": 0.15},
    },
    # landmark events: classes are labels, the learner takes them as events
    "landmarks": {},
}


def params_for(modalities: Iterable[str], **overrides: Any) -> Params:
    """``Params()`` with the sensor configuration of each modality and ``overrides``."""
    base = Params().model_dump()
    base.update(overrides)
    mods = dict(base.get("modalities") or {})
    for m in modalities:
        if SENSORS.get(m):
            mods[m] = SENSORS[m]
    base["modalities"] = mods
    return Params.model_validate(base)


class LandmarkLearner:
    """A learner whose samples are landmark classes ``[k]``: each becomes the
    event ``(t, k, s = 1)`` (ALGORITHM §6), so :func:`run_fused` can drive it."""

    def __init__(self, params: Params, modality: str = "landmarks") -> None:
        self.learner = Learner(params, modality=modality)

    def feed_sample(self, t: float, x: Any, pose: Pose | None = None) -> Update | None:
        return self.learner.feed_event(t, int(np.asarray(x).reshape(-1)[0]), 1.0, pose)

    def feed_remote(self, modality: str, hypotheses: Sequence[Any], t: float | None = None) -> None:
        self.learner.feed_remote(modality, hypotheses, t)

    def stats(self) -> dict[str, int]:
        return self.learner.stats()


def to_events(modality: str, updates: Sequence[Update]) -> list[Event]:
    """Updates as the events :func:`score_events` scores (what ``dtem replay --out`` writes)."""
    return [
        Event(
            t=u.t,
            modality=modality,
            hypotheses=tuple(
                EventHypothesis(h.id, h.seq_id, h.activity, h.pose, h.sensors) for h in u.hypotheses
            ),
            receptors=u.receptors,
            pose=u.pose,
            cls=u.cls,
            similarity=u.similarity,
            continuity=u.continuity,
            edges=u.edges,
        )
        for u in updates
    ]


@dataclass
class Run:
    """What one run of learners produced: per modality its events and final stats."""

    events: dict[str, list[Event]]
    stats: dict[str, dict[str, int]]
    wall: float = 0.0
    learners: dict[str, Any] = field(default_factory=dict)
    updates: dict[str, list[Update]] = field(default_factory=dict)


class Backend(Protocol):
    """Runs a stream of steps through one learner per modality, fused."""

    def run(self, params: Params, modalities: Sequence[str], steps: Iterable[Step]) -> Run: ...


class InProcess:
    """:func:`dtem.core.fusion.run_fused` in this process (what the mesh reproduces)."""

    def run(self, params: Params, modalities: Sequence[str], steps: Iterable[Step]) -> Run:
        from dtem.core.fusion import run_fused

        learners: dict[str, Any] = {
            m: LandmarkLearner(params, m) if m == "landmarks" else Learner(params, modality=m)
            for m in modalities
        }
        t0 = time.perf_counter()
        updates = run_fused(learners, steps)
        wall = time.perf_counter() - t0
        return Run(
            events={m: to_events(m, us) for m, us in updates.items()},
            stats={m: lrn.stats() for m, lrn in learners.items()},
            wall=wall,
            learners=learners,
            updates=updates,
        )


def score_with_baselines(
    scans: Sequence[Any],
    events: Mapping[str, Sequence[Event]],
    *,
    truth: GroundTruth | None = None,
    baselines: bool = True,
) -> dict[str, Scores]:
    """dtem per modality (``dtem[mod]``), and the two baselines on the union of the
    events' scans, as ``dtem eval`` reports them."""
    truth = truth or ground_truth(scans)
    out: dict[str, Scores] = {}
    for m in sorted(events):
        if events[m]:
            out[f"dtem[{m}]"] = score_events(scans, events[m], truth=truth, name=f"dtem[{m}]")
    if baselines:
        allev = [e for m in sorted(events) for e in events[m]]
        q = np.unique(event_scan_indices(truth.t, allev)) if allev else None
        out.update(baseline_scores(scans, q, truth=truth))
    return out


def round_floats(obj: Any, digits: int = 4) -> Any:
    """``obj`` with floats rounded (NaN → None), for printing JSON."""
    if isinstance(obj, float):
        return None if math.isnan(obj) else round(obj, digits)
    if isinstance(obj, dict):
        return {k: round_floats(v, digits) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [round_floats(v, digits) for v in obj]
    if isinstance(obj, np.floating | np.integer):
        return round_floats(obj.item(), digits)
    return obj


def figure(ncols: int = 1, nrows: int = 1, size: tuple[float, float] = (6.0, 4.0)) -> Any:
    """A matplotlib figure and axes on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        nrows, ncols, figsize=(size[0] * ncols, size[1] * nrows), squeeze=False
    )
    return fig, axes


def save(fig: Any, out: Path, name: str) -> str:
    """Write ``fig`` to ``out/name`` and close it; returns the path."""
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
