"""The numba learner against the reference oracle: every Update within 1e-9."""

from __future__ import annotations

from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dtem.core import Learner, Params, ParamsError
from dtem.core.reference import ReferenceLearner
from streams import random_walk_events, random_walk_samples

DATA = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data").resolve()
FREIBURG = DATA / "carmen" / "freiburg-079-corrected.log.gz"


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "params", [Params(), Params(anticipation=False, c_t=0.0, m_keep=8, m_pub=8)]
)
def test_random_event_streams(seed: int, params: Params, assert_same: Any) -> None:
    fast, ref = Learner(params, modality="a"), ReferenceLearner(params, modality="a")
    for i, (t, k, s, pose) in enumerate(random_walk_events(2500, seed=seed)):
        assert_same(fast.feed_event(t, k, s, pose), ref.feed_event(t, k, s, pose), i)
    assert fast.stats() == ref.stats()


def test_batch_equals_per_call() -> None:
    ev = list(random_walk_events(4000, seed=3))
    t, k, s, pose = (np.array(c) for c in zip(*ev, strict=True))
    one = Learner(modality="a")
    per_call = [one.feed_event(*e) for e in ev]
    batch = Learner(modality="a").feed_events(t, k, s, pose)
    assert batch == per_call


@pytest.mark.parametrize("cls", [Learner, ReferenceLearner])
def test_sample_batches_equal_per_call(cls: type) -> None:  # type: ignore[type-arg]
    """``feed_samples`` is ``feed_sample`` row by row: the same updates, the same map."""
    rows = list(random_walk_samples(3000, seed=5))
    one, batched = cls(Params(), modality="a"), cls(Params(), modality="a")
    per_call = [u for t, x, pose in rows if (u := one.feed_sample(t, x, pose)) is not None]
    got = []
    for k in range(0, len(rows), 37):  # batches that end anywhere, an event or not
        t, x, pose = (np.array(c) for c in zip(*rows[k : k + 37], strict=True))
        got += batched.feed_samples(t, x, pose)
    assert got == per_call
    assert batched.stats() == one.stats() and batched.samples == one.samples
    if cls is Learner:
        assert batched.to_bytes() == one.to_bytes()


@pytest.mark.skipif(not FREIBURG.exists(), reason="../shared/data is not here")
def test_sample_batches_of_a_verifying_laser_equal_per_call() -> None:
    """The same with scan verification on (its view changes happen without an event)."""
    from dtem.tools.logs import load_scans

    scans = load_scans(FREIBURG)[:900]
    one, batched = Learner(modality="laser"), Learner(modality="laser")
    per_call = [u for s in scans if (u := one.feed_sample(s.t, s.ranges)) is not None]
    got = []
    for k in range(0, len(scans), 50):
        part = scans[k : k + 50]
        got += batched.feed_samples([s.t for s in part], np.stack([s.ranges for s in part]))
    assert got == per_call
    assert batched.to_bytes() == one.to_bytes()


def test_reserve_changes_nothing() -> None:
    ev = list(random_walk_events(3000, seed=4))
    t, k, s, pose = (np.array(c) for c in zip(*ev, strict=True))
    grown, reserved = Learner(modality="a"), Learner(modality="a")
    reserved.reserve(len(ev))
    assert reserved.feed_events(t, k, s, pose) == grown.feed_events(t, k, s, pose)
    assert reserved.to_bytes() == grown.to_bytes()
    with pytest.raises(ParamsError):
        reserved.reserve(-1)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 4])
def test_samples_with_remote_input(seed: int, assert_same: Any) -> None:
    p = Params(default_modality={"preprocess": {"smooth": 2}})
    fast = {m: Learner(p, modality=m) for m in "ab"}
    ref = {m: ReferenceLearner(p, modality=m) for m in "ab"}
    streams = {
        "a": random_walk_samples(4000, seed=seed),
        "b": random_walk_samples(4000, seed=seed + 10),
    }
    cross = 0
    for i in range(4000):
        for m, other in (("a", "b"), ("b", "a")):
            t, x, pose = next(streams[m])
            u, v = fast[m].feed_sample(t, x, pose), ref[m].feed_sample(t, x, pose)
            assert_same(u, v, (m, i))
            if u is not None and v is not None:
                fast[other].feed_remote(m, u.hypotheses, t=u.t)
                ref[other].feed_remote(m, v.hypotheses, t=v.t)
    for m in "ab":
        assert fast[m].stats() == ref[m].stats()
        cross += fast[m].stats()["cross_edges"]
    assert cross > 100  # the remote input really made cross edges


@pytest.mark.slow
@pytest.mark.skipif(not FREIBURG.exists(), reason=f"shared data not found at {DATA}")
def test_real_log_two_fused_halves(assert_same: Any) -> None:
    from dtem.tools.logs import read_scans

    pp = {"kind": "quantiles", "bins": 12, "max_range": 10.0, "smooth": 3}
    p = Params(default_modality={"preprocess": pp, "clustering": {"radius": 0.08}})
    fast = {m: Learner(p, modality=m) for m in ("left", "right")}
    ref = {m: ReferenceLearner(p, modality=m) for m in ("left", "right")}
    n_events = nearby = 0
    for i, scan in enumerate(islice(read_scans(FREIBURG), 1500)):
        half = scan.ranges.size // 2
        ups = {}
        for m, x in (("left", scan.ranges[:half]), ("right", scan.ranges[half:])):
            u, v = (
                fast[m].feed_sample(scan.t, x, scan.pose),
                ref[m].feed_sample(scan.t, x, scan.pose),
            )
            assert_same(u, v, (m, i))
            ups[m] = (u, v)
            # only nearby answers publish below alpha_low (ACT holds none)
            nearby += u is not None and any(h.activity <= p.alpha_low for h in u.hypotheses)
        for m, other in (("left", "right"), ("right", "left")):
            u, v = ups[m]
            if u is not None and v is not None:
                n_events += 1
                fast[other].feed_remote(m, u.hypotheses, t=u.t)
                ref[other].feed_remote(m, v.hypotheses, t=v.t)
    assert n_events > 300
    assert nearby > 50  # both learners' nearby answers were compared too
    for m in fast:
        assert fast[m].stats() == ref[m].stats()
        assert fast[m].stats()["cross_edges"] > 0
