"""Keyframes, the scan matcher and verified hypotheses (docs/algorithm.md, change 6)."""

from __future__ import annotations

import math
from pathlib import Path

import msgpack
import numpy as np
import pytest

from dtem.core import CorruptSnapshotError, Learner, Params
from dtem.core.params import RecognitionParams
from dtem.core.recognition import Match, Recognizer, match_scans, scan_points, thin_points
from dtem.core.recognition.free_space import conflicts, horizon, seen_through
from dtem.core.recognition.keyframes import KeyframeStore, descriptor
from dtem.core.recognition.recognizer import calibrated, confidence, evidence, scored
from dtem.core.recognition.route import FLOOR, Anchor, follow_route

DATA = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data").resolve()
SEATTLE = DATA / "carmen" / "seattle-corrected.log.gz"

# -- a synthetic room: walls, a doorway and a box, seen by a 180° laser ------------------

WALLS = [
    ((-2.0, -3.0), (8.0, -3.0)),
    ((8.0, -3.0), (8.0, 3.0)),
    ((8.0, 3.0), (-2.0, 3.0)),
    ((-2.0, 3.0), (-2.0, 1.0)),
    ((-2.0, -1.0), (-2.0, -3.0)),
    ((3.0, -1.0), (4.0, -1.0)),
    ((4.0, -1.0), (4.0, 0.5)),
    ((4.0, 0.5), (3.0, 0.5)),
    ((3.0, 0.5), (3.0, -1.0)),
]


# a bare corridor 2 m wide, its ends out of range
CORRIDOR = [((-40.0, -1.0), (40.0, -1.0)), ((-40.0, 1.0), (40.0, 1.0))]


def raycast(
    pose: tuple[float, float, float], beams: int = 361, max_range: float = 30.0, walls=WALLS
):
    """Ranges of a laser at ``pose`` over -90° … +90° (first beam rightmost)."""
    x, y, th = pose
    out = np.full(beams, max_range)
    for i, a in enumerate(np.linspace(-math.pi / 2, math.pi / 2, beams)):
        dx, dy = math.cos(th + a), math.sin(th + a)
        for (ax, ay), (bx, by) in walls:
            ex, ey = bx - ax, by - ay
            den = -dx * ey + dy * ex
            if abs(den) < 1e-12:
                continue
            t = (-(ax - x) * ey + (ay - y) * ex) / den
            u = (dx * (ay - y) - dy * (ax - x)) / den
            if t > 0 and 0 <= u <= 1 and t < out[i]:
                out[i] = t
    return out


def points(ranges: np.ndarray) -> np.ndarray:
    return scan_points(ranges, -math.pi / 2, math.pi / 2, 30.0)


@pytest.mark.parametrize(
    "pose",
    [(0.0, 0.0, 0.0), (0.5, 0.3, 0.2), (1.5, -0.5, -0.35), (-0.4, 0.6, 0.3), (1.2, 0.0, 0.0)],
)
def test_matcher_recovers_a_known_transform(pose: tuple[float, float, float]) -> None:
    rng = np.random.default_rng(1)
    target = points(raycast((0.0, 0.0, 0.0)))
    query = thin_points(points(raycast(pose) + rng.normal(0.0, 0.01, 361)), 0.1)
    m = match_scans(query, target)
    assert math.hypot(m.dx - pose[0], m.dy - pose[1]) < 0.05
    assert abs(m.dtheta - pose[2]) < 0.02
    assert m.inliers >= 0.8 * m.points and m.overlap >= 0.6 * m.points


@pytest.mark.parametrize("pose", [(0.3, 2.0, 0.2), (0.0, 2.0, 0.6), (0.2, -1.8, -0.5)])
def test_the_default_guesses_reach_a_route_driven_two_metres_aside(
    pose: tuple[float, float, float],
) -> None:
    """The recognizer's guesses (change 13: five headings, sideways shifts)
    align a scan taken 2 m aside and turned up to 0.6 rad; three headings
    and forward shifts alone ended 0.4 m and 2.6 m off on the first two."""
    settings = Recognizer(RecognitionParams(window=0.0)).settings
    assert settings.sideways and len(settings.headings) == 5
    target = points(raycast((0.0, 0.0, 0.0)))
    m = match_scans(thin_points(points(raycast(pose)), 0.1), target, settings)
    assert math.hypot(m.dx - pose[0], m.dy - pose[1]) < 0.05
    assert abs(m.dtheta - pose[2]) < 0.02


@pytest.mark.parametrize(
    ("pose", "guesses_reach"),
    [
        ((0.5, 2.6, 0.6), False),  # from the guesses ICP ends 6 m off
        ((2.5, 1.5, 0.5), False),  # ... and 0.5 m off
        ((1.0, -1.8, -0.5), True),
        ((-1.4, 1.0, 0.75), True),
        ((-1.0, -2.0, -0.7), True),
    ],
)
def test_the_search_reaches_what_the_guesses_do_not(
    pose: tuple[float, float, float], guesses_reach: bool
) -> None:
    """Change 15: the correlative search starts ICP from the pose with most
    inliers in ±3 m and ±0.8 rad, and recovers every pose here; from the
    guesses (window 0) ICP ends elsewhere on two of them."""
    target = points(raycast((0.0, 0.0, 0.0)))
    query = thin_points(points(raycast(pose)), 0.1)
    searched = Recognizer(RecognitionParams()).settings
    guessed = Recognizer(RecognitionParams(window=0.0)).settings
    m = match_scans(query, target, searched)
    assert math.hypot(m.dx - pose[0], m.dy - pose[1]) < 0.05
    assert abs(m.dtheta - pose[2]) < 0.02
    g = match_scans(query, target, guessed)
    reached = math.hypot(g.dx - pose[0], g.dy - pose[1]) < 0.05 and abs(g.dtheta - pose[2]) < 0.02
    assert reached == guesses_reach


def _brute_best(query: np.ndarray, grid, window: float, headings: float, step: float) -> int:
    """Every pose of the search's lattice scored on level 0: its best count."""
    from dtem.core.recognition.search import _score

    n = math.ceil(window / grid.resolution)
    na = 2 * math.floor(headings / step + 1e-9) + 1
    best = -1
    for a in range(na):
        th = (a - na // 2) * step
        c, s = math.cos(th), math.sin(th)
        cx = np.floor((c * query[:, 0] - s * query[:, 1] - grid.x0) / grid.resolution)
        cy = np.floor((s * query[:, 0] + c * query[:, 1] - grid.y0) / grid.resolution)
        cx, cy = cx.astype(np.int64)[None], cy.astype(np.int64)[None]
        for i in range(-n, n + 1):
            for j in range(-n, n + 1):
                best = max(best, _score(grid.pyramid, 0, cx, cy, 0, i, j))
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_branch_and_bound_finds_the_best_pose_of_the_lattice(seed: int) -> None:
    """The pyramid bounds every block from above, so pruning loses nothing:
    the search's count is the best of all poses, scored one by one."""
    from dtem.core.recognition.search import best_pose, inlier_grid

    rng = np.random.default_rng(seed)
    target = points(raycast((0.0, 0.0, 0.0)))
    grid = inlier_grid(thin_points(target, 0.1), 0.1, 0.2)
    pose = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-0.5, 0.5))
    noisy = raycast(pose) + rng.normal(0.0, 0.03, 361)
    query = thin_points(points(noisy), 0.3)
    found, dx, dy, dth = best_pose(query, grid, 2.5, 0.6, 0.05)
    assert found == _brute_best(query, grid, 2.5, 0.6, 0.05)
    assert found >= 0.7 * query.shape[0]  # the scan was taken inside the window
    # deterministic: the same call, the same pose
    assert best_pose(query, grid, 2.5, 0.6, 0.05) == (found, dx, dy, dth)


def test_a_blocks_children_are_scored_as_one_by_one() -> None:
    """The search scores a block's four children in one pass over the points:
    the same counts as :func:`_score` on each, at the grid's edges too."""
    from dtem.core.recognition.search import LEVELS, _children, _score, inlier_grid

    rng = np.random.default_rng(5)
    grid = inlier_grid(thin_points(points(raycast((0.0, 0.0, 0.0))), 0.1), 0.1, 0.2)
    query = thin_points(points(raycast((1.0, -0.5, 0.3))), 0.3)
    cx = np.floor((query[:, 0] - grid.x0) / 0.1).astype(np.int64)[None]
    cy = np.floor((query[:, 1] - grid.y0) / 0.1).astype(np.int64)[None]
    ci, cj, cb = (np.empty(4, dtype=np.int64) for _ in range(3))
    n = 30
    for _ in range(300):
        h = int(rng.integers(1, LEVELS + 1))
        i, j = (int(v) for v in rng.integers(-n - 8, n + 1, 2))
        m = _children(grid.pyramid, h, cx, cy, 0, i, j, n, -1, ci, cj, cb)
        half = 1 << (h - 1)
        want = [
            (ii, jj, _score(grid.pyramid, h - 1, cx, cy, 0, ii, jj))
            for ii in (i, i + half)
            for jj in (j, j + half)
            if ii <= n and jj <= n
        ]
        assert list(zip(ci[:m].tolist(), cj[:m].tolist(), cb[:m].tolist(), strict=True)) == want


def test_a_keyframe_too_wide_for_a_search_grid_is_matched_from_the_guesses() -> None:
    """A scan spanning kilometres (a huge max_range in a --params file) would
    make a grid of gigabytes: none is built, and the guesses match it."""
    from dtem.core.recognition.matcher import match_prepared, prepare_query, prepare_target

    settings = Recognizer(RecognitionParams()).settings
    room = points(raycast((0.0, 0.0, 0.0)))
    far = np.vstack([room, [[2000.0, 2000.0], [2000.0, 2000.1], [2000.0, 2000.2]]])
    target = prepare_target(far, settings)
    assert target is not None and target.inliers is None
    assert prepare_target(room, settings).inliers is not None
    m = match_prepared(
        prepare_query(thin_points(points(raycast((0.3, 0.2, 0.1))), 0.1), settings),
        target,
        settings,
    )
    assert math.hypot(m.dx - 0.3, m.dy - 0.2) < 0.05


def test_the_search_is_bounded_by_its_parameters() -> None:
    with pytest.raises(ValueError, match="headings a side"):
        RecognitionParams(window_heading=3.0, heading_step=0.005)
    with pytest.raises(ValueError, match="steps a side"):
        RecognitionParams(window=10.0, spacing=0.01)


def test_a_scan_of_another_room_matches_little() -> None:
    target = points(raycast((0.0, 0.0, 0.0)))
    bearings = np.linspace(-math.pi / 2, math.pi / 2, 361)
    cave = 2.5 + 1.2 * np.sin(7 * bearings)  # a wavy cave: no straight wall anywhere
    other = thin_points(points(cave), 0.1)
    m = match_scans(other, target)
    same = match_scans(thin_points(points(raycast((0.2, 0.1, 0.05))), 0.1), target)
    assert min(m.inliers, m.overlap) < 0.3 * min(same.inliers, same.overlap)


def test_a_corridor_match_fixes_no_place_along_it() -> None:
    """Change 14: a bare corridor aligns a scan anywhere along it, so its
    match is nearly anisotropic and counts for little; the room's is not."""
    rng = np.random.default_rng(2)
    noise = rng.normal(0.0, 0.01, 361)
    corridor = points(raycast((0.0, 0.0, 0.0), walls=CORRIDOR))
    along = match_scans(
        thin_points(points(raycast((4.0, 0.1, 0.0), walls=CORRIDOR) + noise), 0.1), corridor
    )
    assert along.inliers >= 0.6 * along.points  # the walls match ...
    assert along.isotropy < 0.05  # ... and say nothing along them
    room = match_scans(
        thin_points(points(raycast((0.5, 0.3, 0.2)) + noise), 0.1), points(raycast((0.0, 0.0, 0.0)))
    )
    assert room.isotropy > 0.2  # above the default 0.15: counted in full
    p = RecognitionParams()
    assert p.isotropy == 0.15
    m = Match(80, 100, 90, 0.5, 0.2, 0.1, 0.05)
    assert evidence(m, 3.0, math.pi / 4, 0.0, p.isotropy) == 26  # a third of 80
    assert evidence(m._replace(isotropy=0.4), 3.0, math.pi / 4, 0.0, p.isotropy) == 80
    assert evidence(m, 3.0, math.pi / 4, 0.0, 0.0) == 80  # off


def test_matcher_edge_cases() -> None:
    target = points(raycast((0.0, 0.0, 0.0)))
    assert match_scans(np.zeros((2, 2)), target).inliers == 0  # too few points
    with pytest.raises(ValueError, match="shape"):
        match_scans(np.zeros((5, 3)), target)
    # scan_points drops no-returns and non-positive ranges
    assert scan_points(np.array([1.0, 30.0, 0.0, 2.0]), -1.0, 1.0, 30.0).shape == (2, 2)


def test_horizon_is_what_each_beam_saw_free() -> None:
    r = np.array([5.0, 5.0, 1.0, 5.0, 5.0, 81.0, 81.0, 81.0, 0.0, 5.0, 5.0])
    h = horizon(r, 30.0)
    assert h[0] == 5.0 and h[-1] == 5.0  # the ends keep their own range
    assert h[1] == h[2] == h[3] == 1.0  # a beam beside a near one: not seen through
    assert h[6] == 30.0  # no return: free up to max_range
    assert h[7] == h[8] == h[9] == 0.0  # an invalid reading claims nothing


def test_structure_in_the_other_scans_free_space_is_counted() -> None:
    h = horizon(raycast((0.0, 0.0, 0.0)), 30.0)  # the room seen from its origin
    pts = np.array([[2.0, 0.0], [7.99, 0.0], [9.0, 0.0], [-1.0, 0.5], [2.0, 2.0]])
    # free: 2 m ahead (the wall is at 8 m) and 2 m ahead 2 m left; on or behind the
    # wall, or behind the laser: not counted
    assert seen_through(pts, h, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0, 0.2) == 2
    # seen from 1 m further forward, turned left by 90°, the first point is now
    # 1 m behind the laser's right side: out of its field of view
    assert seen_through(pts[:1], h, -math.pi / 2, math.pi / 2, 3.0, 0.0, math.pi / 2, 0.2) == 0


def test_a_wrong_alignment_conflicts_and_a_right_one_does_not() -> None:
    from dtem.core.recognition import match_scans as match

    a, b = raycast((0.0, 0.0, 0.0)), raycast((1.0, 0.5, 0.2))
    pa, pb = thin_points(points(a), 0.1), thin_points(points(b), 0.1)
    ha, hb = horizon(a, 30.0), horizon(b, 30.0)
    geometry = (-math.pi / 2, math.pi / 2, 0.2)
    right = match(pb, points(a))
    assert conflicts(pb, hb, pa, ha, (right.dx, right.dy, right.dtheta), *geometry) <= 2
    # the same scans laid 1.5 m aside: each holds walls where the other saw free
    wrong = conflicts(pb, hb, pa, ha, (right.dx, right.dy - 1.5, right.dtheta), *geometry)
    assert wrong > 0.3 * min(len(pa), len(pb))
    m = Match(80, 100, 90, 0.5, 0.2, 0.1)
    assert evidence(m, 3.0, math.pi / 4, 30) == 50
    assert evidence(m, 3.0, math.pi / 4, 200) == 0  # never below nothing
    # each conflict costs free_space_weight inliers (change 10)
    laid = right._replace(inliers=10_000, overlap=10_000, dy=right.dy - 1.5)
    by_weight = {
        w: scored(laid, pb, hb, pa, ha, RecognitionParams(free_space_weight=w, place_radius=50.0))
        for w in (0.0, 1.0, 3.0)
    }
    assert by_weight == {0.0: 10_000, 1.0: 10_000 - wrong, 3.0: 10_000 - 3 * wrong}


def test_thinning_keeps_about_one_point_per_spacing() -> None:
    line = np.stack([np.linspace(0.0, 10.0, 1001), np.zeros(1001)], axis=1)
    kept = thin_points(line, 0.1)
    assert 95 <= kept.shape[0] <= 101
    assert np.all(np.diff(kept[:, 0]) >= 0.1 - 1e-9)


def test_descriptor_is_a_distribution_a_rotation_does_not_change() -> None:
    p = points(raycast((0.5, 0.0, 0.0)))
    c, s = math.cos(0.7), math.sin(0.7)
    turned = p @ np.array([[c, s], [-s, c]])
    assert descriptor(p).sum() == pytest.approx(1.0, abs=1e-5)
    assert np.abs(descriptor(p) - descriptor(turned)).sum() < 1e-5


def test_evidence_quarters_a_match_outside_the_place_and_confidence_orders() -> None:
    near = Match(80, 100, 90, 0.5, 0.2, 0.1)
    far = Match(80, 100, 90, 3.5, 0.0, 0.1)
    turned = Match(80, 100, 90, 0.0, 0.0, 0.9)
    assert evidence(near, 3.0, math.pi / 4) == 80
    assert evidence(far, 3.0, math.pi / 4) == 20 == evidence(turned, 3.0, math.pi / 4)
    assert confidence(40, 0.0, 40) == pytest.approx(0.5)
    assert confidence(40, 1.0, 40) > confidence(40, 0.0, 40) > confidence(20, 1.0, 40)
    assert confidence(None, 0.8, 40) == pytest.approx(0.2)  # unverified: a quarter


def test_calibration_keeps_the_order_and_the_bounds() -> None:
    """Change 16: the published confidence is an increasing map of the score
    into [0, 1), 0 kept 0, so thresholds move and the ranking does not."""
    a, b = RecognitionParams().calibration or (1.0, 0.0)
    scores = [0.0, 1e-9, 1e-4, 0.05, 0.3, 0.5, 0.7, 0.9, 0.99, 0.999999]
    mapped = [calibrated(c, a, b) for c in scores]
    assert mapped[0] == 0.0 and all(0.0 < m < 1.0 for m in mapped[1:])
    assert mapped == sorted(mapped) and len(set(mapped)) == len(mapped)
    assert calibrated(1.0, a, b) == 1.0  # never a score, but no division by zero
    assert calibrated(0.5, 1.0, 0.0) == pytest.approx(0.5)  # (1, 0): the score itself
    assert calibrated(0.8, 1.0, 0.0) == pytest.approx(0.8)
    # the default reads a middling score as less sure: on the shared logs, answers
    # scored 0.4-0.7 were right 0-30 % of the time (docs/results.md)
    assert calibrated(0.6, a, b) < 0.4
    # any accepted (A, B), however extreme, gives a confidence, never an error
    for ab in ((1e300, 0.0), (1e-300, 0.0), (1.0, 1e300), (1.0, -1e300), (1e300, -1e300)):
        RecognitionParams(calibration=ab)
        assert all(0.0 <= calibrated(c, *ab) <= 1.0 for c in scores)
    for bad in ((0.0, 1.0), (-1.0, 0.0), (math.inf, 0.0), (1.0, math.nan)):
        with pytest.raises(ValueError, match="calibration"):
            RecognitionParams(calibration=bad)
    assert RecognitionParams(calibration=None).calibration is None


def test_recognizer_verifies_only_old_receptors_and_lists_the_recent_trail() -> None:
    rec = Recognizer(RecognitionParams(min_age=60.0))
    room = raycast((0.0, 0.0, 0.0))
    assert rec.step(0.0, room, [], [], created=0) == []  # nothing to verify yet
    rec.step(10.0, raycast((3.0, 0.0, math.pi)), [], [], created=1)
    # 30 s later: receptor 0 is in the wave but too recent, listed unverified
    (c,) = rec.step(30.0, raycast((0.1, 0.0, 0.0)), [(0, 0.9)], [], created=None)
    assert (c.receptor, c.verified, c.sources) == (0, False, ("recent",))
    # 100 s later it is a revisit candidate: the appearance index finds it,
    # the matcher confirms it with the offset
    found = rec.step(100.0, raycast((0.3, -0.2, 0.1)), [], [], created=None)
    best = found[0]
    assert best.receptor == 0 and best.verified and "appearance" in best.sources
    assert best.offset is not None and abs(best.offset[0] - 0.3) < 0.05
    assert [c.confidence for c in found] == sorted((c.confidence for c in found), reverse=True)
    # confirmed: the next event also follows receptor 0's successors
    assert rec.track[0] == 0
    assert "track" in rec.step(101.0, room, [], [], created=None)[0].sources
    # the robot still there, a little moved or turned: the place holds;
    # turned 1.4 rad on the spot (no guess reaches it: the widest heading
    # guess is 0.7 rad, change 13), or seeing nothing: it no longer does
    # (change 8)
    assert rec.track[0] == 0
    assert rec.still_there(raycast((0.2, 0.1, 0.05))) and rec.still_there(raycast((0.2, 0.1, 1.0)))
    assert not rec.still_there(raycast((0.2, 0.1, 1.4)))
    assert not rec.still_there(np.full(361, 30.0))


def test_the_route_leads_to_the_old_receptor_made_as_long_after() -> None:
    """The route's answer: the receptor created nearest the anchor's creation
    time plus the time since, among those old enough; as sure as the anchor,
    times the weight, fading by e every ``decay`` seconds (change 12)."""
    born = np.array([0.0, 2.0, 4.0, np.nan, 9.0, 150.0])
    anchor = Anchor(receptor=1, t=200.0, confidence=0.8)
    r, c = follow_route(born, anchor, 203.0, 60.0, 0.3, 5.0) or (None, None)
    assert r == 2 and c == pytest.approx(0.8 * 0.3 * math.exp(-3 / 5))  # born 2 + 3 s: 4
    # 6 s on: born 8, nearest 9 (NaN skipped)
    assert follow_route(born, anchor, 206.0, 60.0, 0.3, 5.0)[0] == 4
    assert follow_route(born, anchor, 200.0, 60.0, 0.3, 5.0)[0] == 1  # at the anchor: itself
    # 148 s on, receptor 5 (born 150) is nearest, but younger than min_age 250: receptor 4
    assert follow_route(born, anchor, 348.0, 60.0, 1.0, 1e9)[0] == 5
    assert follow_route(born, anchor, 348.0, 250.0, 1.0, 1e9)[0] == 4
    # nothing to say: faded below the floor, an unknown anchor, or nothing old enough
    faded = 200.0 + 5.0 * math.log(0.8 * 0.3 / FLOOR) + 0.1
    assert follow_route(born, anchor, faded, 60.0, 0.3, 5.0) is None
    assert follow_route(born, anchor._replace(receptor=3), 203.0, 60.0, 0.3, 5.0) is None
    assert follow_route(born, anchor._replace(receptor=9), 203.0, 60.0, 0.3, 5.0) is None
    assert follow_route(born, anchor, 203.0, 1e4, 0.3, 5.0) is None
    assert follow_route(born, anchor, 199.0, 60.0, 0.3, 5.0) is None  # before the anchor
    ties = np.array([0.0, 1.0, 3.0])
    # born 2 lies between 1 and 3: the lower id
    assert follow_route(ties, Anchor(0, 100.0, 1.0), 102.0, 60.0, 1.0, 5.0)[0] == 1


@pytest.mark.parametrize("weight", [0.3, 0.0])
def test_an_event_that_confirms_nothing_follows_the_route(weight: float) -> None:
    """After a confirmed place, an event whose scan verifies nothing is
    answered by the route (unless ``route_weight`` is 0); a confirmed place
    moves the anchor, and the recognizer's state keeps it."""
    rec = Recognizer(RecognitionParams(min_age=60.0, route_weight=weight, route_decay=5.0))
    for r in range(4):  # the first visit: a receptor every 2 s along the room
        rec.step(2.0 * r, raycast((0.5 * r, 0.0, 0.0)), [], [], created=r)
    best = rec.step(100.0, raycast((0.1, 0.0, 0.0)), [], [], created=None)[0]
    assert best.receptor == 0 and best.inliers >= rec.p.confirm
    # the anchor keeps the ranking score; what is published is calibrated (change 16)
    score = confidence(best.inliers, best.activity, rec.p.confirm)
    assert best.confidence == calibrated(score, *rec.p.calibration)
    assert rec.anchor == (0, 100.0, score)
    blind = np.full(361, 30.0)  # sees nothing: no candidate verifies
    found = rec.step(104.0, blind, [], [], created=None)
    assert all(c.confidence == 0.0 for c in found if c.verified)
    route = [c for c in found if "route" in c.sources]
    if weight == 0.0:
        assert route == []
        return
    assert found[0] == route[0]
    assert found[0].receptor == 2 and not found[0].verified  # born 4 = 0 + (104 - 100)
    route_score = score * 0.3 * math.exp(-4 / 5)
    assert found[0].confidence == pytest.approx(calibrated(route_score, *rec.p.calibration))
    assert rec.anchor == (0, 100.0, score)  # only a confirmed place moves it
    again = Recognizer(rec.p)
    again.restore(rec.state())
    assert again.anchor == rec.anchor
    later = [r.step(105.0, blind, [], [], created=None) for r in (again, rec)]
    assert later[0] == later[1] and later[0][0].receptor == 2


@pytest.mark.parametrize("refine", [0, 2, 5])
def test_the_quick_matcher_only_picks_among_more_than_refine(monkeypatch, refine: int) -> None:
    """Up to ``refine`` candidates all go through the full matcher; beyond,
    all through the quick one and its ``refine`` best through the full one."""
    rec = Recognizer(RecognitionParams(min_age=0.0, refine=refine, appearance=0))
    for r in range(4):
        rec.step(float(r), raycast((0.1 * r, 0.0, 0.0)), [], [], created=r)
    calls: list[bool] = []
    evidence_of = Recognizer._evidence

    def counted(self, scan, keyframe, quick):  # type: ignore[no-untyped-def]
        calls.append(quick)
        return evidence_of(self, scan, keyframe, quick)

    monkeypatch.setattr(Recognizer, "_evidence", counted)
    found = rec.step(10.0, raycast((0.05, 0.0, 0.0)), [], [0, 1, 2, 3], created=None)
    assert len(found) == 4 and all(c.verified for c in found)
    if refine >= 4:
        assert calls == [False] * 4
    else:
        assert calls == [True] * 4 + [False] * refine


def test_keyframe_budget_and_restore_checks() -> None:
    store = KeyframeStore(4, capacity=2)
    d = np.full(32, 1 / 32, dtype=np.float32)
    assert store.add(0, 0.0, np.ones(4), d) and store.add(3, 1.0, np.ones(4), d)
    assert not store.add(5, 2.0, np.ones(4), d)  # over budget: not kept
    assert len(store) == 2 and store.row_of(3) == 1 and store.row_of(5) is None
    arrays = store.arrays()
    assert arrays["ranges"].dtype == np.float16
    again = KeyframeStore.from_arrays(4, 2, arrays)
    assert all(np.array_equal(again.arrays()[k], v) for k, v in arrays.items())
    bad = {**arrays, "receptor": np.array([1, 1])}
    with pytest.raises(ValueError, match="distinct"):
        KeyframeStore.from_arrays(4, 2, bad)


needs_data = pytest.mark.skipif(not SEATTLE.exists(), reason=f"shared data not found at {DATA}")


@pytest.mark.slow
@needs_data
def test_laser_hypotheses_are_verified_sorted_and_survive_a_snapshot(monkeypatch) -> None:
    from dtem.tools.logs import load_scans

    monkeypatch.setenv("DTEM_VERIFY_THREADS", "3")
    scans = load_scans(SEATTLE)
    a = Learner(modality="laser")
    for s in scans[:150]:
        a.feed_sample(s.t, s.ranges, s.pose)
    assert a.keyframe_count == a.stats()["receptors"] > 0
    data = a.to_bytes()
    assert msgpack.unpackb(data, raw=False)["version"] == 3
    b = Learner.from_bytes(data)
    assert b.to_bytes() == data and b.keyframe_count == a.keyframe_count
    ua = [a.feed_sample(s.t, s.ranges, s.pose) for s in scans[150:]]
    ub = [b.feed_sample(s.t, s.ranges, s.pose) for s in scans[150:]]
    assert ua == ub and a.to_bytes() == b.to_bytes()
    lists = [u.hypotheses for u in ua if u is not None and u.hypotheses]
    verified = [h for hs in lists for h in hs if h.verified]
    assert verified and all(h.offset is not None and 0 <= h.confidence < 1 for h in verified)
    assert all(
        [h.confidence for h in hs] == sorted((h.confidence for h in hs), reverse=True)
        for hs in lists
    )
    # the same stream again, verified in one thread: the same answers (no
    # state outside the stream, and the threads change nothing)
    monkeypatch.setenv("DTEM_VERIFY_THREADS", "1")
    c = Learner(modality="laser")
    uc = [c.feed_sample(s.t, s.ranges, s.pose) for s in scans]
    assert uc[150:] == ua


@needs_data
def test_a_changed_view_answers_anew_and_leaves_the_map_as_it_was() -> None:
    """Samples without an event whose scan no longer verifies the confirmed
    place give an Update of their own (similarity 0, nothing created, the
    counts unchanged); the map is the one a learner without verification
    makes of the same stream, event for event (change 8)."""
    from dtem.tools.logs import load_scans

    scans = load_scans(SEATTLE)
    params = Params()
    laser = params.modalities["laser"].model_copy(update={"recognition": None})
    off = params.model_copy(update={"modalities": {**params.modalities, "laser": laser}})
    on, plain = Learner(params, modality="laser"), Learner(off, modality="laser")
    views = events = 0
    for s in scans:
        u, v = on.feed_sample(s.t, s.ranges, s.pose), plain.feed_sample(s.t, s.ranges, s.pose)
        if v is not None:  # an event: both have it, the same one
            events += 1
            assert u is not None and (u.t, u.cls, u.created) == (v.t, v.cls, v.created)
        elif u is not None:  # a changed view
            views += 1
            assert (u.similarity, u.created) == (0.0, None) and u.hypotheses
            assert (u.receptors, u.edges) == (plain.stats()["receptors"], plain.stats()["edges"])
    assert views > 0 and events > 0
    assert on.to_json() == plain.to_json()


@needs_data
def test_modality_without_a_verifier_behaves_as_before() -> None:
    from dtem.tools.logs import load_scans

    scans = load_scans(SEATTLE)[:120]
    params = Params()
    laser = params.modalities["laser"].model_copy(update={"recognition": None})
    off = params.model_copy(update={"modalities": {**params.modalities, "laser": laser}})
    lrn = Learner(off, modality="laser")
    for s in scans:
        u = lrn.feed_sample(s.t, s.ranges, s.pose)
        if u is not None:
            assert all(not h.verified and h.confidence == h.activity for h in u.hypotheses)
    assert lrn.keyframe_count == 0
    assert msgpack.unpackb(lrn.to_bytes(), raw=False)["version"] == 3


@needs_data
def test_damaged_keyframes_are_refused() -> None:
    from dtem.tools.logs import load_scans

    lrn = Learner(modality="laser")
    for s in load_scans(SEATTLE)[:80]:
        lrn.feed_sample(s.t, s.ranges, s.pose)
    doc = msgpack.unpackb(lrn.to_bytes(), raw=False)
    body = msgpack.unpackb(doc["body"], raw=False)
    import zlib

    def with_recognition(**change: object) -> bytes:
        damaged = {**body, "recognition": {**body["recognition"], **change}}
        packed = msgpack.packb(damaged, use_bin_type=True)
        doc_ = {**doc, "body": packed, "crc32": zlib.crc32(packed)}
        return msgpack.packb(doc_, use_bin_type=True)

    for track in ([10**6], [True]):  # a bool is no receptor id, though Python calls True 1
        with pytest.raises(CorruptSnapshotError, match="tracked places"):
            Learner.from_bytes(with_recognition(track=track))
    bad = (
        [10**6, 1.0, 0.5],
        [0, float("nan"), 0.5],
        [0, 1.0, 2.0],
        [0, 1.0],
        "x",
        [True, 1.0, 0.5],
    )
    for anchor in bad:
        with pytest.raises(CorruptSnapshotError, match="route anchor"):
            Learner.from_bytes(with_recognition(anchor=anchor))
    # a version-3 map from before change 12 has no anchor: it loads, following no route
    old = {k: v for k, v in body["recognition"].items() if k != "anchor"}
    assert Learner.from_bytes(with_recognition(**old, anchor=None)).stats()["receptors"] > 0


def test_verification_threads_keep_the_order_and_the_errors(monkeypatch) -> None:
    from dtem.core.recognition import workers

    monkeypatch.setenv("DTEM_VERIFY_THREADS", "3")
    items = list(range(23))
    assert workers.each(lambda x: x * x, items) == [x * x for x in items]
    assert workers.each(lambda x: x, [1]) == [1]  # too few to hand off

    def boom(x: int) -> int:
        if x == 17:
            raise ValueError("seventeen")
        return x

    with pytest.raises(ValueError, match="seventeen"):
        workers.each(boom, items)
    monkeypatch.setenv("DTEM_VERIFY_THREADS", "many")
    with pytest.raises(ValueError, match="DTEM_VERIFY_THREADS"):
        workers.threads()
