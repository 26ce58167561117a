"""Recognition you can act on: candidates, verification, confidence.

After each event of a range-scan modality, :class:`Recognizer` gathers
revisit candidates from four sources, aligns the current scan to each
candidate's keyframe with the scan matcher, and ranks them by a confidence
that combines the match and the sequence activity (docs/algorithm.md,
change 6):

- **wave**: the event's hypotheses (the thesis' activity waves);
- **cluster**: receptors of the event's own and the nearest clusters;
- **appearance**: the keyframes nearest in appearance (:mod:`.keyframes`);
- **track**: the receptors created just after the places confirmed at the
  previous event (receptor ids are in creation order, so these are the old
  visit's next places: the robot following a route it drove before).

An event that confirms no place also gets the **route** answer
(:mod:`.route`): the old receptor made as long after the place confirmed
last as has passed since, as sure as that place, scaled down and fading.

Only receptors created at least ``min_age`` before the event are verified:
the robot's own recent trail is no earlier visit. The wave's younger
hypotheses stay in the list, unverified (``recent``), below what a match
confirms. Pure: the result is a function of the calls, in order.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..params import RecognitionParams
from ..state import RecognitionState
from .free_space import conflicts, horizon
from .keyframes import KeyframeStore, descriptor
from .matcher import (
    Match,
    MatcherSettings,
    Query,
    Target,
    match_prepared,
    prepare_query,
    prepare_target,
    scan_points,
    thin_points,
)
from .route import Anchor, follow_route
from .workers import each

__all__ = [
    "SOURCES", "Candidate", "Recognizer", "calibrated", "confidence", "evidence",
    "matcher_settings", "scored",
]  # fmt: skip

F64 = NDArray[np.float64]

SOURCES = ("wave", "cluster", "appearance", "track", "recent", "route")
_TRACK_KEPT = 2  # confirmed places followed at the next event
_TARGETS_CACHED = 256  # prepared keyframes kept: the same few recur event after event
_TARGETS_BYTES = 32 << 20  # ... and at most this much of their search grids (a 360° scan
# of a 30 m hall makes a grid of 2 MB)


class _Keyframe(NamedTuple):
    """A keyframe made ready for verification (derived from the store, cached)."""

    target: Target | None
    horizon: F64
    """How far each of its beams saw free (:func:`.free_space.horizon`)."""


def _grid_bytes(k: _Keyframe) -> int:
    t = k.target
    return 0 if t is None or t.inliers is None else int(t.inliers.pyramid.nbytes)


class _Scan(NamedTuple):
    """The current scan made ready for verification."""

    query: Query
    horizon: F64


class Candidate(NamedTuple):
    """One verified (or unverifiable) revisit candidate."""

    receptor: int
    """Local receptor id."""
    activity: float
    """Its activity in the event's wave (0 where it is not in the wave)."""
    confidence: float
    verified: bool
    inliers: int
    offset: tuple[float, float, float] | None
    """The current scan's pose ``(dx, dy, dθ)`` in the keyframe's frame."""
    sources: tuple[str, ...]


UNVERIFIED = 0.25
"""An unverifiable hypothesis (no keyframe) is as sure as a quarter of its activity."""


OFF_PLACE = 0.25
"""What is left of a match's evidence when the scan lies outside the place."""


def evidence(
    m: Match, radius: float, heading: float, against: float = 0.0, isotropy: float = 0.0
) -> int:
    """Matched structure, counted from both sides, less ``against`` (the
    weighted conflicts, :func:`.free_space.conflicts`); a quarter of it where
    the alignment puts the scan further than ``radius`` metres or ``heading``
    radians from the keyframe (a neighbouring place, not this one); scaled by
    ``m.isotropy / isotropy`` where that is below 1 (a corridor's walls match
    anywhere along it: they do not say which place of it this is)."""
    e = max(0, int(min(m.inliers, m.overlap) - against))
    if math.hypot(m.dx, m.dy) > radius or abs(m.dtheta) > heading:
        e = int(e * OFF_PLACE)
    if m.isotropy < isotropy:
        e = int(e * m.isotropy / isotropy)
    return e


def scored(
    m: Match, query: F64, query_horizon: F64, target: F64, target_horizon: F64,
    p: RecognitionParams,
) -> int:  # fmt: skip
    """The :func:`evidence` of match ``m`` between thinned ``query`` and
    ``target`` points, with the free-space conflicts that ``p`` asks for
    (their beams' :func:`.free_space.horizon`), each worth
    ``p.free_space_weight`` inliers."""
    against = 0.0
    if p.free_space_margin is not None:
        against = p.free_space_weight * conflicts(
            query, query_horizon, target, target_horizon, (m.dx, m.dy, m.dtheta),
            p.angle_min, p.angle_max, p.free_space_margin,
        )  # fmt: skip
    return evidence(m, p.place_radius, p.place_heading, against, p.isotropy)


def matcher_settings(p: RecognitionParams) -> MatcherSettings:
    """The scan matcher as ``p`` sets it: its search, its guesses and what counts as matched."""
    return MatcherSettings(
        window=p.window, window_heading=p.window_heading, heading_step=p.heading_step,
        headings=p.headings, shifts=p.shifts, sideways=p.sideways, inlier=p.inlier,
        spacing=p.spacing,
    )  # fmt: skip


def confidence(inliers: int | None, activity: float, confirm: int) -> float:
    """How sure an answer is, in ``[0, 1)``.

    Verified: ``v = i / (i + confirm)`` is 0.5 at ``confirm`` inliers; the
    sequence activity ``a`` of the wave closes part of the rest:
    ``v + (1 - v)·v·a/2``. The match decides the order; a wave that agrees
    with it raises it, activity without a match (``v = 0``) adds nothing.
    Unverified (``inliers`` None): ``UNVERIFIED · a``.
    """
    if inliers is None:
        return UNVERIFIED * activity
    v = inliers / (inliers + confirm)
    return v + (1.0 - v) * v * activity * 0.5


def calibrated(score: float, a: float, b: float) -> float:
    """The published confidence of a ranking ``score`` in ``[0, 1)``:
    ``σ(a · logit(score) + b)`` (Platt scaling; 0 stays 0). Increasing for
    ``a > 0``, so the order of the answers is the score's (docs/algorithm.md,
    change 16)."""
    if score <= 0.0:
        return 0.0
    if score >= 1.0:  # no score reaches 1 (an activity stays below it); kept finite if one did
        return 1.0
    z = a * math.log(score / (1.0 - score)) + b
    return 1.0 / (1.0 + math.exp(-z)) if z > -700.0 else 0.0


class Recognizer:
    """Keyframes and verification of one modality (see the module docstring)."""

    def __init__(self, params: RecognitionParams) -> None:
        self.p = params
        self.settings = matcher_settings(params)
        # the cascade's first stage: the headings alone, no search, no refinement
        self.quick = self.settings._replace(window=0.0, shifts=(0.0,), sideways=(), iterations=0)
        self._targets: OrderedDict[int, _Keyframe] = OrderedDict()  # derived, never saved
        self._target_bytes = 0  # of their search grids
        self.keyframes: KeyframeStore | None = None  # made by the first keyframe
        self.born = np.zeros(0)  # creation time by local receptor id (NaN: unknown)
        self.track: list[int] = []  # receptors confirmed at the last event
        self.anchor: Anchor | None = None  # the place confirmed last, for the route
        self.hits = dict.fromkeys(SOURCES, 0)  # candidates per source, for stats

    def step(
        self,
        t: float,
        ranges: F64,
        wave: Sequence[tuple[int, float]],
        cluster: Sequence[int],
        created: int | None,
    ) -> list[Candidate]:
        """One event: verify its candidates against its scan ``ranges``
        ``(beams,)`` and keep the keyframe of the receptor it ``created``.

        ``wave`` holds the event's hypotheses as ``(receptor id, activity)``,
        ``cluster`` the receptors of its nearest clusters. Returns the
        candidates, best first, their confidence :func:`calibrated` as
        ``p.calibration`` asks; a wave hypothesis without a keyframe comes
        back unverified.
        """
        p = self.p
        points = scan_points(ranges, p.angle_min, p.angle_max, p.max_range)
        desc = descriptor(points)
        found = self.candidates(t, desc, [r for r, _ in wave], cluster)
        active = dict(wave)
        out = self._verify(self._scan(ranges, points), active, found)
        confirmed = [c for c in out if c.inliers >= p.confirm]
        self.track = [c.receptor for c in confirmed][:_TRACK_KEPT]
        if confirmed:
            self.anchor = Anchor(confirmed[0].receptor, t, confirmed[0].confidence)
        elif self.anchor is not None and p.route_weight > 0.0:
            out = self._with_route(t, active, out)
        if created is not None:
            if created >= self.born.size:
                grown = np.full(max(64, 2 * created + 2), np.nan)
                grown[: self.born.size] = self.born
                self.born = grown
            self.born[created] = t
            if self.keyframes is None:
                self.keyframes = KeyframeStore(ranges.shape[0], p.max_keyframes)
            self.keyframes.add(created, t, ranges, desc)
        if p.calibration is not None:  # what is published; the anchor keeps the score
            out = [c._replace(confidence=calibrated(c.confidence, *p.calibration)) for c in out]
        return out

    def _with_route(
        self, t: float, active: dict[int, float], out: list[Candidate]
    ) -> list[Candidate]:
        """``out`` with the route's answer at ``t`` (:func:`.route.follow_route`),
        unless a candidate already names that receptor more surely."""
        assert self.anchor is not None
        p = self.p
        route = follow_route(self.born, self.anchor, t, p.min_age, p.route_weight, p.route_decay)
        if route is None:
            return out
        r, c = route
        self.hits["route"] += 1
        same = next((x for x in out if x.receptor == r), None)
        if same is not None and same.confidence >= c:
            return out
        # the match did not confirm it (else the anchor would have moved): unverified
        sources = ("route",) if same is None else (*same.sources, "route")
        answer = Candidate(r, active.get(r, 0.0), c, False, 0, None, sources)
        rest = [x for x in out if x.receptor != r]
        return sorted([answer, *rest], key=lambda x: (-x.confidence, x.receptor))

    def still_there(self, ranges: F64) -> bool:
        """Whether scan ``ranges`` still verifies the place confirmed last
        (the quick matcher, ``confirm`` or more): true with none confirmed."""
        kf, p = self.keyframes, self.p
        row = kf.row_of(self.track[0]) if kf is not None and self.track else None
        if kf is None or row is None:
            return True
        points = scan_points(ranges, p.angle_min, p.angle_max, p.max_range)
        return (
            self._evidence(self._scan(ranges, points), self._target(self.track[0], row), True)[0]
            >= p.confirm
        )

    # snapshot support
    def state(self) -> RecognitionState:
        """What a snapshot keeps (keyframes, creation times, the places
        followed); it shares memory with the recognizer."""
        kf = self.keyframes
        return RecognitionState(
            None if kf is None else kf.arrays(),
            None if kf is None else kf.beams,
            self.born,
            list(self.track),
            None if (a := self.anchor) is None else (int(a[0]), float(a[1]), float(a[2])),
        )

    def restore(self, saved: RecognitionState) -> None:
        """A fresh recognizer takes ``saved`` (copied, not shared)."""
        self.born, self.track = saved.born.copy(), list(saved.track)
        self.anchor = None if saved.anchor is None else Anchor(*saved.anchor)
        if saved.keyframes is not None and saved.beams is not None:
            self.keyframes = KeyframeStore.from_arrays(
                saved.beams, self.p.max_keyframes, saved.keyframes
            )

    def candidates(
        self, t: float, desc: NDArray[np.float32], wave: Sequence[int], cluster: Sequence[int]
    ) -> dict[int, list[str]]:
        """Revisit candidates by receptor id, with the sources that proposed
        them, in the order first proposed (wave, cluster, appearance, track)."""
        kf, p, born = self.keyframes, self.p, self.born
        out: dict[int, list[str]] = {}
        before = t - p.min_age

        def offer(r: int, source: str) -> None:
            # unknown age (made by feed_event, or restored from an older map): old
            if r < 0 or (r < born.size and born[r] >= before):
                if source == "wave":  # the recent trail: listed, never verified
                    out.setdefault(r, []).append("recent")
                return
            if source == "wave" or (kf is not None and kf.row_of(r) is not None):
                out.setdefault(r, []).append(source)

        for r in wave:
            offer(r, "wave")
        for r in cluster:
            offer(r, "cluster")
        if kf is not None:
            for row in kf.similar(desc, before, p.appearance).tolist():
                offer(int(kf.receptor[row]), "appearance")
        for r in self.track:
            for nxt in range(r - 1, r + p.track + 1):
                offer(nxt, "track")
        return out

    def _scan(self, ranges: F64, points: F64) -> _Scan:
        p = self.p
        query = prepare_query(thin_points(points, p.spacing), self.settings)
        return _Scan(query, horizon(ranges, p.max_range))

    def _target(self, receptor: int, row: int) -> _Keyframe:
        """The prepared keyframe of ``receptor`` (cached, least recently used out)."""
        cache = self._targets
        if receptor in cache:
            cache.move_to_end(receptor)
            return cache[receptor]
        assert self.keyframes is not None
        p = self.p
        pts = self.keyframes.points(row, p.angle_min, p.angle_max, p.max_range)
        ranges = self.keyframes.ranges[row].astype(np.float64)
        k = cache[receptor] = _Keyframe(
            prepare_target(pts, self.settings), horizon(ranges, p.max_range)
        )
        self._target_bytes += _grid_bytes(k)
        while len(cache) > _TARGETS_CACHED or (
            self._target_bytes > _TARGETS_BYTES and len(cache) > 1
        ):
            self._target_bytes -= _grid_bytes(cache.popitem(last=False)[1])
        return k

    def _evidence(self, scan: _Scan, keyframe: _Keyframe, quick: bool) -> tuple[int, Match]:
        """Match ``scan`` to ``keyframe`` (the quick matcher or the full one) and score it."""
        m = match_prepared(scan.query, keyframe.target, self.quick if quick else self.settings)
        if keyframe.target is None:
            return 0, m
        t = keyframe.target.thinned
        return scored(m, scan.query.points, scan.horizon, t, keyframe.horizon, self.p), m

    def _verify(
        self, scan: _Scan, active: dict[int, float], found: dict[int, list[str]]
    ) -> list[Candidate]:
        """Every candidate through the full matcher; more than ``p.refine``
        of them, a cascade: all through the quick matcher first, its
        ``p.refine`` best through the full one (the quick one costs half the
        full one, so it pays only where it spares many full matches). Each
        stage's matches spread over the cores (:mod:`.workers`)."""
        p, kf = self.p, self.keyframes
        out: list[Candidate] = []
        todo: list[tuple[int, _Keyframe]] = []  # (receptor, keyframe) to verify
        for r, sources in found.items():
            for s in sources:
                self.hits[s] += 1
            row = kf.row_of(r) if kf is not None else None
            if row is None or kf is None or sources == ["recent"]:
                a = active.get(r, 0.0)
                c = confidence(None, a, p.confirm)
                out.append(Candidate(r, a, c, False, 0, None, tuple(sources)))
                continue
            todo.append((r, self._target(r, row)))
        cascade = len(todo) > p.refine
        matched = each(lambda rk: self._evidence(scan, rk[1], cascade), todo)
        ranked = sorted(
            ((e, r, k, m) for (r, k), (e, m) in zip(todo, matched, strict=True)),
            key=lambda q: (-q[0], q[1]),
        )
        refined = (
            each(lambda q: self._evidence(scan, q[2], False), ranked[: p.refine]) if cascade else []
        )
        for rank, (e, r, _, m) in enumerate(ranked):
            if rank < len(refined):
                e, m = refined[rank]
            a = active.get(r, 0.0)
            c = confidence(e, a, p.confirm)
            offset = (m.dx, m.dy, m.dtheta)
            out.append(Candidate(r, a, c, True, e, offset, tuple(found[r])))
        out.sort(key=lambda c: (-c.confidence, c.receptor))
        return out
