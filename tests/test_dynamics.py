"""The dynamics of ALGORITHM §3–§5, on both learners (numba and reference)."""

from __future__ import annotations

import pytest

from dtem.core import Learner, Params, Update
from dtem.core.reference import ReferenceLearner

LEARNERS = [Learner, ReferenceLearner]


def cycle(lrn, classes, cycles, dt, t0=0.0, s=1.0):  # type: ignore[no-untyped-def]
    """Feed ``classes`` ``cycles`` times, ``dt`` apart; return updates per cycle."""
    t, out = t0, []
    for _ in range(cycles):
        ups = []
        for k in classes:
            t += dt
            ups.append(lrn.feed_event(t, k, s))
        out.append(ups)
    return out


def top(u: Update) -> float:
    return u.hypotheses[0].activity if u.hypotheses else 0.0


@pytest.mark.parametrize("cls", LEARNERS)
def test_boost_sequence_of_fig_2_2(cls: type) -> None:
    # s = 1, f = 1 (fast recharge), no prophylactic decay, every edge ω = 0.7 hit on time
    lrn = cls(Params(c_d=0.0, c_r=50.0), modality="a")
    first, second = cycle(lrn, range(8), 2, 1.0)
    assert all(u.created is not None for u in first)
    acts = [top(u) for u in second[:5]]
    assert acts == pytest.approx([0.058, 0.262, 0.687, 0.947, 0.982], abs=1e-3)


@pytest.mark.parametrize("cls", LEARNERS)
def test_delta_converges_and_sigma_floors(cls: type) -> None:
    p = Params(c_t=0.0)  # no time warp: δ itself must learn the new interval
    lrn = cls(p, modality="a")
    cycle(lrn, range(6), 3, 2.0)
    cycle(lrn, range(6), 40, 2.15, t0=1000.0)
    # the edges the wave runs along (their learning rate has decayed with use)
    trained = [e for e in _edges(lrn) if e["omega"] > 0.5 and e["lambda"] < 0.1]
    assert len(trained) >= 5
    for e in trained:
        assert e["delta"] == pytest.approx(2.15, abs=0.01)
        # σ follows the residual |Δt - δ| down to its floor p_max·δ, from σ_0·δ
        # (20 times the floor) as the learning rate decays with use
        assert p.p_max * e["delta"] <= e["sigma"] < 1.15 * p.p_max * e["delta"]


@pytest.mark.parametrize("cls", LEARNERS)
def test_sigma_floors_at_p_max_delta_on_exact_replay(cls: type) -> None:
    p = Params()
    lrn = cls(p, modality="a")
    cycle(lrn, range(6), 60, 2.0)
    trained = [e for e in _edges(lrn) if e["omega"] > 0.5 and e["lambda"] < 0.1]
    assert len(trained) >= 5
    for e in trained:
        assert e["delta"] == pytest.approx(2.0, abs=1e-9)
        assert e["sigma"] >= p.p_max * e["delta"]
        assert e["sigma"] == pytest.approx(p.p_max * e["delta"], rel=0.1)


@pytest.mark.parametrize("cls", LEARNERS)
def test_tau_tracks_a_uniformly_slower_replay(cls: type) -> None:
    lrn = cls(Params(), modality="a")
    cycle(lrn, range(8), 4, 2.0)
    slow = cycle(lrn, range(8), 30, 2.0 * 1.15, t0=1000.0)
    warped = [e for e in _edges(lrn) if e["lambda"] < 0.1 and e["tau"] != 1.0]
    assert len(warped) >= 6, "time warp never engaged"
    for e in warped:
        # the warped delay τ·Δt meets the learned δ
        assert e["tau"] * 2.3 == pytest.approx(e["delta"], rel=0.03)
    assert min(top(u) for u in slow[-1]) > 0.9
    assert all(u.created is None for u in slow[-1])


@pytest.mark.parametrize("cls", LEARNERS)
def test_replayed_sequence_is_recognised_without_growth(cls: type) -> None:
    lrn = cls(Params(), modality="a")
    passes = cycle(lrn, [3, 1, 4, 5, 9, 2, 6, 8], 6, 0.5)
    n_after_two = passes[1][-1].receptors
    for later in passes[2:]:
        assert all(u.created is None for u in later)
        assert all(top(u) > 0.5 for u in later)
    assert passes[-1][-1].receptors == n_after_two
    assert passes[-1][-1].continuity > 0.99


@pytest.mark.parametrize("cls", LEARNERS)
def test_unrecognised_input_starts_a_new_sequence(cls: type) -> None:
    lrn = cls(Params(), modality="a")
    known = cycle(lrn, range(8), 4, 0.5)
    seq_known = {h.seq_id for u in known[-1] for h in u.hypotheses[:1]}
    novel = cycle(lrn, range(100, 106), 1, 0.5, t0=500.0)[0]
    assert all(u.created is not None for u in novel)
    seqs = {lrn.to_json()["receptors"][u.created]["seq_id"] for u in novel}
    assert len(seqs) == 1 and not seqs & seq_known


@pytest.mark.parametrize("cls", LEARNERS)
@pytest.mark.parametrize("anticipation", [True, False])
def test_single_missed_event_is_bridged_only_by_anticipation(cls: type, anticipation: bool) -> None:
    lrn = cls(Params(anticipation=anticipation), modality="a")
    classes = [0, 1, 2, 3, 4, 5]
    passes = cycle(lrn, classes, 6, 1.0)
    t = passes[-1][-1].t
    ups = [lrn.feed_event(t + 1.0, 0, 1.0), lrn.feed_event(t + 2.0, 1, 1.0)]
    bridged = lrn.feed_event(t + 4.0, 3, 1.0)  # class 2 was missed
    after = lrn.feed_event(t + 5.0, 4, 1.0)
    assert all(top(u) > 0.9 for u in ups)
    if anticipation:
        assert [p.cls for p in bridged.imagined] == [2]
        assert bridged.imagined[0].kept
        assert top(bridged) > 0.5 and bridged.created is None
        assert top(after) > 0.9
    else:
        assert bridged.imagined == ()
        assert top(bridged) < 0.5
        assert bridged.created is not None


def _fused_run(cls: type, fuse: bool) -> tuple[int, int]:
    """Modality a sees class 0 on arriving at either of two places, A and B;
    b sees each place as its own class, 0.1 s before a does.

    The robot is repeatedly put at A or B with no temporal context (a long
    gap, as after a kidnap), so a's temporal context cannot tell the places
    apart. Returns (correct, total) of a's top answer on arrival, over the
    last 8 arrivals.
    """
    p = Params()
    a, b = cls(p, modality="a"), cls(p, modality="b")
    episodes = {"A": [(0, 10), (3, 13), (7, 17)], "B": [(0, 20), (4, 24), (8, 28)]}
    place_of: dict[int, str] = {}
    correct = total = 0
    t = 0.0
    for n, place in enumerate("ABABBAABABBABAAB"):
        t += 100.0 * 1.5**n  # gaps no edge can learn: no temporal context
        for j, (ka, kb) in enumerate(episodes[place]):
            ub = b.feed_event(t + j - 0.1, kb, 1.0)
            if fuse:
                a.feed_remote("b", ub.hypotheses, t=ub.t)
            ua = a.feed_event(t + j, ka, 1.0)
            if fuse:
                b.feed_remote("a", ua.hypotheses, t=ua.t)
            if j == 0 and n >= 8:
                total += 1
                correct += bool(ua.hypotheses) and place_of.get(ua.hypotheses[0].id) == place
            if ua.created is not None:
                place_of[ua.created] = place
    return correct, total


@pytest.mark.parametrize("cls", LEARNERS)
def test_cross_edges_disambiguate_an_aliased_modality(cls: type) -> None:
    alone, n_alone = _fused_run(cls, fuse=False)
    fused, n_fused = _fused_run(cls, fuse=True)
    assert n_alone == n_fused == 8
    assert fused == 8  # every arrival named its own place
    assert alone <= 4  # alone, a cannot tell A from B


def _edges(lrn):  # type: ignore[no-untyped-def]
    return lrn.to_json()["edges"]
