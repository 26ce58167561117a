"""The baselines: range-sector descriptors, nearest neighbour, sequences, top K verified."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from functools import cache
from typing import NamedTuple

import numpy as np

from ..logs import Scan
from .convention import CLIP_RANGE, MAX_SHIFT_DEG, MIN_AGE, SECTORS, SEQUENCE_LENGTH
from .curve import Scores, precision_recall
from .errors import EvaluationError
from .truth import GroundTruth, ground_truth, stack_ranges

__all__ = [
    "Matches",
    "ScanVerifier",
    "baseline_matches",
    "baseline_scores",
    "sector_descriptors",
]


logger = logging.getLogger(__name__)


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
    desc = sector_descriptors(stack_ranges(scans))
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
    verifier = ScanVerifier(scans) if verify else None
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


class _ScanView(NamedTuple):
    points: np.ndarray
    thinned: np.ndarray
    horizon: np.ndarray


class ScanVerifier:
    """The standard two-step pipeline's second step, with dtem's own matcher
    and scoring (:mod:`dtem.core.recognition`): every scan of the log is a
    keyframe, the beams' geometry from the log, the laser defaults otherwise."""

    def __init__(self, scans: Sequence[Scan]) -> None:
        from dtem.core.params import RecognitionParams
        from dtem.core.recognition.recognizer import matcher_settings

        s0 = scans[0]
        half = math.pi / 2
        self.p = RecognitionParams(
            angle_min=s0.angle_min if s0.angle_min is not None else -half,
            angle_max=s0.angle_max if s0.angle_max is not None else half,
        )
        self.settings = matcher_settings(self.p)  # the same matcher as dtem's (search included)
        self.scans = scans
        self._seen: dict[int, _ScanView] = {}

    def _view(self, i: int) -> _ScanView:
        """Scan ``i``'s points, thinned points and beam horizon, made once."""
        from dtem.core.recognition import scan_points, thin_points
        from dtem.core.recognition.free_space import horizon

        v = self._seen.get(i)
        if v is None:
            p = self.p
            ranges = self.scans[i].ranges
            pts = scan_points(ranges, p.angle_min, p.angle_max, p.max_range)
            v = self._seen[i] = _ScanView(
                pts, thin_points(pts, p.spacing), horizon(ranges, p.max_range)
            )
        return v

    def best(self, i: int, candidates: np.ndarray) -> tuple[float, int]:
        """``(confidence, scan)`` of the candidate that verifies best (first on ties)."""
        from dtem.core.recognition import match_scans
        from dtem.core.recognition.recognizer import confidence, scored

        p, q = self.p, self._view(i)
        best_e, best_j = -1, int(candidates[0])
        for j in candidates.tolist():
            k = self._view(j)
            m = match_scans(q.thinned, k.points, self.settings)
            e = scored(m, q.thinned, q.horizon, k.thinned, k.horizon, p)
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
