"""The evaluation convention on cases checkable by hand, the baselines against a
brute-force oracle, the README's baseline table, laps, and ``dtem eval``."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from dtem.tools import evaluate as ev
from dtem.tools.logs import Scan, load_scans

from dtem.core.errors import DtemError

DATA = (Path(__file__).parents[1] / ".." / "shared" / "data").resolve()
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"the shared robot logs are not at {DATA}"
)

# -- a synthetic world: a circle of radius 10 m driven at one lap per 120 s -------------

LAP = 120  # scans per lap, one per second
RADIUS = 10.0


def loop_pose(t: float) -> tuple[float, float, float]:
    a = 2 * math.pi * t / LAP
    return (RADIUS * math.cos(a), RADIUS * math.sin(a), a + math.pi / 2)


def loop_ranges(t: float, beams: int = 180) -> np.ndarray:
    """What the robot sees depends on where it is on the lap only: laps repeat exactly."""
    a = 2 * math.pi * (t % LAP) / LAP
    k = np.arange(beams)
    return 5.0 + 2.0 * np.sin(a + k / 25.0) + np.cos(3 * a - k / 40.0)


def loop_scans(laps: int = 3) -> list[Scan]:
    return [
        Scan(float(t), loop_ranges(t), loop_pose(t), None, t, -math.pi / 2, math.pi / 2)
        for t in range(laps * LAP)
    ]


def event(t: float, receptors: int, top: int | None = None, activity: float = 0.9) -> ev.Event:
    hyps = () if top is None else (ev.EventHypothesis(top, 0, activity, None, 1),)
    return ev.Event(t=t, modality="laser", hypotheses=hyps, receptors=receptors)


def events_lap2(answer_offset: int) -> list[ev.Event]:
    """Lap 1 (phase 0..99 s) creates receptor k at t = k; lap 2 answers each
    scan at phase p with the receptor of phase p + answer_offset."""
    out = [event(float(k), k + 1) for k in range(100)]
    out += [event(float(LAP + p), 100, (p + answer_offset) % 100) for p in range(100)]
    return out


# -- the precision-recall curve by hand ------------------------------------------------


def test_pr_curve_by_hand() -> None:
    # 4 answered queries, best first: right, wrong, right, wrong; a 5th revisit unanswered
    score = np.array([0.9, 0.8, 0.7, 0.6, np.nan])
    correct = np.array([True, False, True, False, False])
    revisit = np.ones(5, dtype=bool)
    s = ev.precision_recall("x", score, correct, revisit)
    # points (P, R): (1, .2) (.5, .2) (2/3, .4) (.5, .4)
    assert s.precision == pytest.approx([1, 0.5, 2 / 3, 0.5])
    assert s.recall == pytest.approx([0.2, 0.2, 0.4, 0.4])
    assert s.auc_pr == pytest.approx(0.2 * 1 + 0.2 * 2 / 3)
    assert (s.r_at_100p, s.r_at_99p) == (pytest.approx(0.2), pytest.approx(0.2))
    assert (s.queries, s.answered, s.correct, s.revisits) == (5, 4, 2, 5)


def test_pr_at_a_confidence_is_what_acting_on_those_answers_gives() -> None:
    score = np.array([0.9, 0.8, 0.7, 0.6, np.nan])
    correct = np.array([True, False, True, False, False])
    s = ev.precision_recall("x", score, correct, np.ones(5, dtype=bool))
    assert s.at(0.85) == (pytest.approx(1.0), pytest.approx(0.2))
    assert s.at(0.7) == (pytest.approx(2 / 3), pytest.approx(0.4))
    assert s.at(0.0) == (pytest.approx(0.5), pytest.approx(0.4))
    p, r = s.at(0.95)  # nothing that sure
    assert math.isnan(p) and r == 0.0


def test_pr_ties_form_one_point() -> None:
    s = ev.precision_recall(
        "x", np.array([0.5, 0.5]), np.array([True, False]), np.array([True, True])
    )
    assert s.precision.tolist() == [0.5]
    assert s.auc_pr == pytest.approx(0.25)
    assert s.r_at_100p == 0.0


def test_pr_correct_answer_to_a_non_revisit_is_not_a_hit_and_no_positives_is_nan() -> None:
    s = ev.precision_recall("x", np.array([1.0]), np.array([True]), np.array([False]))
    assert s.correct == 0
    assert math.isnan(s.auc_pr) and math.isnan(s.r_at_99p)
    assert s.summary()["auc_pr"] is None


def test_pr_r99_allows_one_wrong_in_a_hundred() -> None:
    correct = np.ones(200, dtype=bool)
    correct[50] = False  # precision 0.99 reached again at 100 retrieved
    correct[150] = False
    score = -np.arange(200, dtype=np.float64)
    s = ev.precision_recall("x", score, correct, np.ones(200, dtype=bool))
    assert s.r_at_100p == pytest.approx(50 / 200)
    assert s.r_at_99p == pytest.approx(198 / 200)  # 198 right of 200 retrieved = 0.99


# -- ground truth ----------------------------------------------------------------------


def test_revisits_need_an_older_scan_within_3m_and_45deg() -> None:
    t = np.array([0.0, 10.0, 70.0, 70.5, 80.0, 200.0])
    poses = np.array(
        [
            [0, 0, 0],
            [100, 0, 0],
            [2.9, 0, 0.7],  # 2.9 m, 40° from scan 0 (70 s older): revisit
            [0, 3.1, 0],  # 3.1 m: no
            [0, 0, 0.9],  # 52° off: no
            [100, 0, 0],  # scan 1 is 190 s older: revisit
        ],
        dtype=np.float64,
    )
    truth = ev.GroundTruth(t=t, poses=poses)
    assert truth.is_revisit(np.arange(6)).tolist() == [False, False, True, False, False, True]
    # 60 s exactly is not older than 60 s
    edge = ev.GroundTruth(t=np.array([0.0, 60.0]), poses=np.zeros((2, 3)))
    assert edge.is_revisit(np.array([1])).tolist() == [False]


# -- dtem's events on the synthetic loop ---------------------------------------------


def test_every_scan_is_answered_by_the_newest_event_at_or_before_it() -> None:
    """Lap 2 has events at phases 0, 2, 4, …: the odd scans between take the
    answer of the event one scan before, and scans before any event stay
    unanswered; the confidence, where given, is what is scored."""
    scans = loop_scans(2)
    events = [event(float(k), k + 1) for k in range(100)]
    for p in range(0, 100, 2):
        e = event(float(LAP + p), 100, p, activity=0.2)
        hyp = e.hypotheses[0]._replace(confidence=0.1 + p / 1000)
        events.append(e._replace(hypotheses=(hyp,)))
    s = ev.score_events(scans, events, every_scan=True)
    # 240 queries, revisits: lap 2's 120 scans and lap 1's last 5 (near its start)
    assert (s.queries, s.revisits) == (240, 125)
    # answered: lap 2's 120 scans, none of lap 1 (its events have no hypotheses);
    # right: phases 0..99 (receptor p or p - 1) and 100..103, still within 3 m of
    # receptor 98, which answers the rest of the lap
    assert (s.answered, s.correct) == (120, 104)
    assert s.thresholds.max() == pytest.approx(0.1 + 98 / 1000)  # the confidence
    by_event = ev.score_events(scans, events)
    assert (by_event.queries, by_event.answered) == (150, 50)


def test_receptor_creation_from_counts() -> None:
    events = [event(0, 0), event(1, 1), event(2, 1), event(3, 3), event(4, 2), event(5, 4)]
    # running max 0 1 1 3 3 4: id 0 at event 1, ids 1 and 2 at event 3, id 3 at event 5
    assert ev.receptor_creation(events).tolist() == [1, 3, 3, 5]


def test_perfect_answers_score_one() -> None:
    s = ev.score_events(loop_scans(2), events_lap2(0))
    assert (s.queries, s.revisits, s.answered, s.correct) == (200, 100, 100, 100)
    assert (s.auc_pr, s.r_at_100p, s.r_at_99p) == (1.0, 1.0, 1.0)


def test_wrong_answers_score_zero() -> None:
    s = ev.score_events(loop_scans(2), events_lap2(50))  # the far side of the circle
    assert (s.answered, s.correct) == (100, 0)
    assert (s.auc_pr, s.r_at_100p, s.r_at_99p) == (0.0, 0.0, 0.0)


def test_answer_younger_than_60s_counts_neither_way() -> None:
    scans = loop_scans(2)
    events = events_lap2(0)
    # at t=125 the top hypothesis is a receptor created 25 s before (at the t=100 event)
    events.insert(100, event(100.0, 101))
    at_125 = next(k for k, e in enumerate(events) if e.t == 125.0)
    events[at_125] = event(125.0, 101, top=100, activity=0.99)
    s = ev.score_events(scans, events)
    assert s.too_recent == 1
    assert (s.answered, s.correct, s.revisits) == (99, 99, 100)
    assert s.precision[0] == 1.0  # not counted as wrong ...
    assert s.r_at_100p == pytest.approx(0.99)  # ... nor as right


def test_hypothesis_pose_is_the_answer_when_given() -> None:
    scans = loop_scans(2)
    events = events_lap2(0)
    far = (100.0, 100.0, 0.0)
    events = [
        e._replace(hypotheses=(e.hypotheses[0]._replace(pose=far),)) if e.hypotheses else e
        for e in events
    ]
    assert ev.score_events(scans, events).correct == 0


def test_events_that_match_no_scan_or_no_receptor_are_errors() -> None:
    scans = loop_scans(1)
    with pytest.raises(ev.EvaluationError, match="matches no scan"):
        ev.score_events(scans, [event(0.5, 1)])
    with pytest.raises(ev.EvaluationError, match="no event created"):
        ev.score_events(scans, [event(0.0, 1), event(70.0, 1, top=3)])
    with pytest.raises(ev.EvaluationError, match="several modalities"):
        ev.score_events(scans, [event(0.0, 1), event(1.0, 1)._replace(modality="sonar")])


# -- the events file -------------------------------------------------------------------


def write_events(path: Path, events: Sequence[ev.Event]) -> None:
    lines = []
    for e in events:
        lines.append(
            json.dumps(
                {
                    "t": e.t,
                    "modality": e.modality,
                    "cls": 3,
                    "similarity": 0.9,
                    "pose": None,
                    "hypotheses": [
                        {
                            "id": h.id,
                            "seq_id": h.seq_id,
                            "activity": h.activity,
                            "pose": h.pose,
                            "sensors": h.sensors,
                        }
                        for h in e.hypotheses
                    ],
                    "continuity": 0.5,
                    "receptors": e.receptors,
                    "edges": 0,
                }
            )
        )
    path.write_text("\n".join(lines) + "\n")


def test_read_events_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "events.jsonl"
    write_events(path, events_lap2(0))
    events = ev.read_events(path)
    assert len(events) == 200
    assert events[150].hypotheses[0].id == 50
    assert events[150].line == 151
    assert ev.score_events(loop_scans(2), events).auc_pr == 1.0


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("{not json", "not JSON"),
        ('{"t": 1, "modality": "m", "hypotheses": [], "receptors": -1}', "receptors"),
        ('{"t": "1", "modality": "m", "hypotheses": [], "receptors": 1}', "'t'"),
        ('{"t": 1, "modality": "m", "hypotheses": [{"id": 0}], "receptors": 1}', "activity"),
        ('{"t": 1, "modality": "m", "hypotheses": [], "receptors": 1, "pose": [1]}', "pose"),
        ('{"t": 1, "hypotheses": [], "receptors": 1}', "modality"),
        ('{"t": 0.5, "modality": "m", "hypotheses": [], "receptors": 1}', "before"),
    ],
)
def test_bad_event_lines_name_their_line(tmp_path: Path, line: str, match: str) -> None:
    path = tmp_path / "events.jsonl"
    good = '{"t": 1, "modality": "m", "hypotheses": [], "receptors": 0}'
    path.write_text(f"{good}\n\n{line}\n")
    with pytest.raises(ev.EventsFormatError, match=match) as info:
        ev.read_events(path)
    assert "events.jsonl:3:" in str(info.value)
    assert isinstance(info.value, DtemError)


def test_missing_events_file(tmp_path: Path) -> None:
    with pytest.raises(ev.EventsFormatError, match="cannot read events"):
        ev.read_events(tmp_path / "none.jsonl")


# -- baselines -------------------------------------------------------------------------


def oracle_matches(scans: Sequence[Scan], length: int) -> tuple[list[int], list[int]]:
    """Brute force, straight from the module docstring: answers per query (-1: none)."""
    desc = ev.sector_descriptors(np.stack([s.ranges for s in scans])).astype(np.float64)
    m = desc.shape[1]
    shift = math.floor(15 / (180 / m) + 1e-9)

    def dist(a: int, b: int) -> float:
        best = math.inf
        for s in range(-shift, shift + 1):
            moved = desc[b][np.clip(np.arange(m) + s, 0, m - 1)]
            best = min(best, float(np.mean(np.abs(desc[a] - moved))))
        return best

    nn, seq = [], []
    for i, q in enumerate(scans):
        older = [j for j, c in enumerate(scans) if q.t - c.t > 60]
        nn.append(min(older, key=lambda j: dist(i, j)) if older else -1)
        cands = [j for j in older if j >= length - 1] if i >= length - 1 else []
        seq.append(
            min(cands, key=lambda j: sum(dist(i - k, j - k) for k in range(length)))
            if cands
            else -1
        )
    return nn, seq


def test_baselines_match_a_brute_force_oracle() -> None:
    rng = np.random.default_rng(7)
    scans = [
        Scan(float(4 * k), rng.uniform(0.5, 30.0, 180), (0.0, 0.0, 0.0), None, k) for k in range(30)
    ]
    got = ev.baseline_matches(scans, sequence_length=3)
    nn, seq = oracle_matches(scans, 3)
    m_nn, m_seq = got["nearest-neighbour"], got["sequence-3"]
    assert np.where(np.isnan(m_nn.score), -1, m_nn.answer).tolist() == nn
    assert np.where(np.isnan(m_seq.score), -1, m_seq.answer).tolist() == seq


def test_baselines_on_a_world_that_repeats_exactly() -> None:
    scores = ev.baseline_scores(loop_scans(3))
    for s in scores.values():
        # laps 2 and 3 find their exact twin (distance 0, all tied at the top); the
        # sequences that straddle the start of lap 2 and the end of lap 1 do not
        assert s.r_at_100p > 0.9
        assert s.auc_pr > 0.9


def test_baselines_on_event_scans_only() -> None:
    scans = loop_scans(2)
    query = np.array([10, 130, 131, 170])
    scores = ev.baseline_scores(scans, query)
    nn = scores["nearest-neighbour"]
    assert (nn.queries, nn.revisits, nn.answered, nn.correct) == (4, 3, 3, 3)


@pytest.mark.slow
@needs_data
def test_baselines_reproduce_the_readme_table() -> None:
    """README: freiburg 0.184/0.050 and 0.186/0.043; intel 0.170/0.004 and 0.102/0.022.

    Tolerance, AUC-PR: 0.005. The nearest variants of the convention (±8
    instead of ±7 sector shifts, comparing shifted descriptors on their
    overlap only) move these AUCs by 0.003-0.008, so 0.005 says "this
    descriptor and this curve", not merely "some place recognition".
    R@99P hinges on a handful of top-ranked answers (one more wrong answer in
    the first ~100 moves it by up to 0.02-0.04): 0.005 where we match the
    README exactly, 0.02 for freiburg's sequence (0.028 against 0.043). The
    values measured here are also pinned to 1e-3 so that any change shows.
    """
    readme = {
        "freiburg-079": ((0.184, 0.050, 0.005), (0.186, 0.043, 0.02)),
        "intel": ((0.170, 0.004, 0.005), (0.102, 0.022, 0.005)),
    }
    measured = {
        "freiburg-079": ((0.1858, 0.0500), (0.1895, 0.0282)),
        "intel": ((0.1680, 0.0039), (0.1014, 0.0216)),
    }
    for name, rows in readme.items():
        scans = load_scans(DATA / "carmen" / f"{name}-corrected.log.gz")
        got = ev.baseline_scores(scans)
        for s, (auc, r99, r99_tol), (m_auc, m_r99) in zip(
            got.values(), rows, measured[name], strict=True
        ):
            assert s.queries == len(scans)
            assert s.auc_pr == pytest.approx(auc, abs=0.005), (name, s.name)
            assert s.r_at_99p == pytest.approx(r99, abs=r99_tol), (name, s.name)
            assert (s.auc_pr, s.r_at_99p) == (
                pytest.approx(m_auc, abs=1e-3),
                pytest.approx(m_r99, abs=1e-3),
            ), (name, s.name)


# -- laps (the sonar log has no poses) ---------------------------------------------------


def test_find_laps_on_a_periodic_signal() -> None:
    rng = np.random.default_rng(1)
    period, laps, rate = 900, 3, 9.0
    phase = np.arange(period * laps) / period * 2 * np.pi
    k = np.arange(24) * 2 * np.pi / 24
    x = 2.5 + np.sin(phase[:, None] + k) + 0.5 * np.cos(3 * phase[:, None] - 2 * k)
    x += rng.normal(0, 0.05, x.shape)
    starts, got = ev.find_laps(x, rate)
    assert got == period
    assert starts.tolist() == [0, 900, 1800]
    scans = [
        Scan(i / rate, row, None, None, i, 0.0, 23 * 2 * math.pi / 24) for i, row in enumerate(x)
    ]
    truth = ev.ground_truth(scans)
    assert truth.phase is not None and truth.phase[1350] == pytest.approx(1.5)
    # receptors of lap 1 answer lap 2 at the same phase: all right
    events = [ev.Event(float(i / rate), "sonar", (), i // 10 + 1) for i in range(0, 900, 10)]
    events += [
        ev.Event(
            float(i / rate), "sonar", (ev.EventHypothesis((i - 900) // 10, 0, 0.9, None, 1),), 90
        )
        for i in range(900, 1800, 10)
    ]
    s = ev.score_events(scans, events, truth=truth)
    # rows 810..890 of lap 1 are within 10 % of a lap of its start: revisits, unanswered
    assert (s.answered, s.correct, s.revisits) == (90, 90, 99)
    assert s.auc_pr == pytest.approx(90 / 99)
    assert s.r_at_100p == pytest.approx(90 / 99)


@needs_data
def test_sonar_laps_of_the_shared_file() -> None:
    scans = load_scans(DATA / "sonar" / "wall-following-24.csv")
    truth = ev.ground_truth(scans)
    assert truth.lap_starts is not None
    expected = [0, 900, 1824, 2794, 3634, 4542]
    assert len(truth.lap_starts) == len(expected)
    assert np.all(np.abs(truth.lap_starts - expected) <= 30)


# -- dtem eval ------------------------------------------------------------------------


def write_carmen(path: Path, scans: Sequence[Scan]) -> None:
    with path.open("w") as f:
        for s in scans:
            assert s.pose is not None
            x, y, th = s.pose
            rs = " ".join(f"{r:.4f}" for r in s.ranges)
            f.write(
                f"FLASER {s.ranges.size} {rs} {x:.5f} {y:.5f} {th:.5f} "
                f"{x:.5f} {y:.5f} {th:.5f} {s.t} host {s.t}\n"
            )


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="dtem")
    ev.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_cli_table_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "loop.log"
    write_carmen(log, loop_scans(2))
    events = tmp_path / "events.jsonl"
    write_events(events, events_lap2(0))
    assert run_cli(["eval", str(log), "--events", str(events)]) == 0
    table = capsys.readouterr().out
    assert "AUC-PR" in table and "dtem[laser]" in table and "sequence-10" in table
    assert "dtem[laser] precision / recall at confidence" in table
    cli = ["eval", str(log), "--events", str(events), "--json", "--queries", "events"]
    assert run_cli([*cli, "--all-scans"]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = {r["name"]: r for r in report["results"]}
    assert rows["dtem[laser]"]["auc_pr"] == 1.0
    levels = rows["dtem[laser]"]["at_confidence"]
    assert [c["confidence"] for c in levels] == [0.5, 0.6, 0.7, 0.8, 0.9]
    assert "at_confidence" not in rows["nearest-neighbour"]
    assert rows["dtem[laser]"]["queries"] == 200
    assert rows["nearest-neighbour"]["queries"] == 2 * LAP
    assert report["all_scans"] is True and report["scans"] == 2 * LAP


def test_cli_bad_input_raises_typed_errors(tmp_path: Path) -> None:
    log = tmp_path / "loop.log"
    write_carmen(log, loop_scans(1))
    bad = tmp_path / "events.jsonl"
    bad.write_text('{"t": 0, "modality": "m", "hypotheses": [], "receptors": 0}\n[1, 2]\n')
    with pytest.raises(DtemError, match=r"events\.jsonl:2"):
        run_cli(["eval", str(log), "--events", str(bad)])
    good = tmp_path / "good.jsonl"
    good.write_text('{"t": 0, "modality": "m", "hypotheses": [], "receptors": 0}\n')
    with pytest.raises(DtemError, match="no such file"):
        run_cli(["eval", str(tmp_path / "none.log"), "--events", str(good)])
    with pytest.raises(DtemError, match="cannot read events"):
        run_cli(["eval", str(log), "--events", str(tmp_path / "none.jsonl")])
