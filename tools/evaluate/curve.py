"""The precision-recall curve of answers to queries, and its summary figures."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .convention import CONFIDENCE_LEVELS

__all__ = [
    "Scores",
    "precision_recall",
]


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

    def at(self, threshold: float) -> tuple[float, float]:
        """``(precision, recall)`` of the answers scored ``threshold`` or more:
        what a user who acts only on those gets (precision NaN if there are none)."""
        kept = np.flatnonzero(self.thresholds >= threshold)
        if kept.size == 0:
            return math.nan, 0.0
        i = int(kept[-1])
        return float(self.precision[i]), float(self.recall[i])

    def at_levels(self) -> list[tuple[float, float, float]]:
        """``(confidence, precision, recall)`` at each of :data:`CONFIDENCE_LEVELS`."""
        return [(c, *self.at(c)) for c in CONFIDENCE_LEVELS]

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


def precision_recall(
    name: str,
    score: np.ndarray,
    correct: np.ndarray,
    revisit: np.ndarray,
    too_recent: int = 0,
) -> Scores:
    """Score answers to queries, as the package docstring defines.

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
