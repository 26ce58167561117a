"""Bad input raises a typed error with a clear message and leaves the state unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dtem.core import (
    Hypothesis,
    InputError,
    InvalidRemoteError,
    InvalidSampleError,
    Learner,
    Params,
    ParamsError,
    RemoteHypothesis,
    TimeOrderError,
)
from dtem.core.reference import ReferenceLearner
from streams import random_walk_samples


def trained(cls: type):  # type: ignore[no-untyped-def]
    lrn = cls(Params(), modality="a")
    for t, x, pose in random_walk_samples(600, seed=2):
        u = lrn.feed_sample(t, x, pose)
        if u is not None:
            lrn.feed_remote("b", [RemoteHypothesis(1, 1, 0.7)], t=t)
    return lrn


def state(lrn) -> object:  # type: ignore[no-untyped-def]
    return lrn.to_bytes() if isinstance(lrn, Learner) else (lrn.stats(), lrn.last_time)


GOOD = np.full(6, 0.5)
BAD_SAMPLES = [
    (
        "nan",
        lambda t: (t + 1, np.array([0.1, math.nan, 0.2, 0.3, 0.4, 0.5])),
        InvalidSampleError,
        "non-finite",
    ),
    (
        "inf",
        lambda t: (t + 1, np.array([0.1, math.inf, 0.2, 0.3, 0.4, 0.5])),
        InvalidSampleError,
        "non-finite",
    ),
    ("short", lambda t: (t + 1, np.ones(5)), InvalidSampleError, "6"),
    ("2d", lambda t: (t + 1, np.ones((2, 3))), InvalidSampleError, "1-D"),
    ("text", lambda t: (t + 1, ["a"] * 6), InvalidSampleError, "numeric"),
    ("backwards", lambda t: (t - 1, GOOD), TimeOrderError, "backwards"),
    ("nan time", lambda t: (math.nan, GOOD), InvalidSampleError, "finite"),
]


@pytest.mark.parametrize("cls", [Learner, ReferenceLearner])
@pytest.mark.parametrize("name,make,exc,msg", BAD_SAMPLES, ids=[b[0] for b in BAD_SAMPLES])
def test_bad_samples(cls: type, name: str, make, exc: type, msg: str) -> None:  # type: ignore[no-untyped-def]
    lrn = trained(cls)
    before = state(lrn)
    t, x = make(lrn.last_time)
    with pytest.raises(exc, match=msg) as info:
        lrn.feed_sample(t, x)
    assert isinstance(info.value, InputError) and info.value.reason
    assert state(lrn) == before


BAD_SAMPLE_BATCHES = [
    ("backwards inside", lambda t: ([t + 1, t + 0.5], np.ones((2, 6)), None), TimeOrderError),
    ("before the last", lambda t: ([t - 1, t + 1], np.ones((2, 6)), None), TimeOrderError),
    (
        "nan in the second row",
        lambda t: ([t + 1, t + 2], [GOOD, [math.nan] * 6], None),
        InvalidSampleError,
    ),
    ("inf time", lambda t: ([t + 1, math.inf], np.ones((2, 6)), None), InvalidSampleError),
    ("wrong width", lambda t: ([t + 1, t + 2], np.ones((2, 5)), None), InvalidSampleError),
    ("rows and times differ", lambda t: ([t + 1], np.ones((2, 6)), None), InvalidSampleError),
    ("one row, not a batch", lambda t: ([t + 1], GOOD, None), InvalidSampleError),
    ("text", lambda t: ([t + 1], [["a"] * 6], None), InvalidSampleError),
    ("pose of 2", lambda t: ([t + 1], np.ones((1, 6)), [[0.0, 0.0]]), InvalidSampleError),
    ("nan pose", lambda t: ([t + 1], np.ones((1, 6)), [[0.0, math.nan, 0.0]]), InvalidSampleError),
]


@pytest.mark.parametrize("cls", [Learner, ReferenceLearner])
@pytest.mark.parametrize(
    "name,make,exc", BAD_SAMPLE_BATCHES, ids=[b[0] for b in BAD_SAMPLE_BATCHES]
)
def test_bad_sample_batches_change_nothing(cls: type, name: str, make, exc: type) -> None:  # type: ignore[no-untyped-def]
    """A batch is checked whole before any row is learned: the good first row
    of a bad batch is not learned either."""
    lrn = trained(cls)
    before = state(lrn), lrn.samples
    t, x, pose = make(lrn.last_time)
    with pytest.raises(exc) as info:
        lrn.feed_samples(t, x, pose)
    assert info.value.reason
    assert (state(lrn), lrn.samples) == before


BAD_EVENTS = [
    ("negative class", (1.0, -1, 0.9), "class"),
    ("fractional class", (1.0, 1.5, 0.9), "integer"),
    ("huge class", (1.0, 1 << 30, 0.9), "class"),
    ("similarity > 1", (1.0, 3, 1.5), "similarity"),
    ("similarity nan", (1.0, 3, math.nan), "similarity"),
    ("backwards", (-5.0, 3, 0.9), "backwards"),
]


@pytest.mark.parametrize("cls", [Learner, ReferenceLearner])
@pytest.mark.parametrize("name,args,msg", BAD_EVENTS, ids=[b[0] for b in BAD_EVENTS])
def test_bad_events(cls: type, name: str, args: tuple, msg: str) -> None:  # type: ignore[type-arg]
    lrn = trained(cls)
    before = state(lrn)
    t, k, s = args
    with pytest.raises(InputError, match=msg):
        lrn.feed_event(lrn.last_time + t, k, s)
    assert state(lrn) == before


def test_bad_batches_change_nothing() -> None:
    lrn = trained(Learner)
    before = state(lrn)
    t0 = lrn.last_time
    bad = [
        ([t0 + 1, t0], [1, 2], [0.9, 0.9]),  # backwards inside the batch
        ([t0 + 1, t0 + 2], [1, -2], [0.9, 0.9]),
        ([t0 + 1, t0 + 2], [1, 2], [0.9]),
        ([t0 + 1, math.inf], [1, 2], [0.9, 0.9]),
    ]
    for t, k, s in bad:
        with pytest.raises(InputError):
            lrn.feed_events(t, k, s)
    with pytest.raises(InputError):
        lrn.feed_events([t0 + 1], [1], [0.9], pose=[[0.0, 0.0]])
    assert state(lrn) == before


BAD_REMOTE = [
    ("own modality", "a", [RemoteHypothesis(1, 1, 0.5)], "own"),
    ("empty name", "", [RemoteHypothesis(1, 1, 0.5)], "non-empty"),
    ("nan activity", "b", [RemoteHypothesis(1, 1, math.nan)], "activity"),
    ("negative id", "b", [RemoteHypothesis(-1, 1, 0.5)], "negative"),
    ("repeated id", "b", [RemoteHypothesis(1, 1, 0.5), RemoteHypothesis(1, 1, 0.4)], "repeated"),
    ("not a hypothesis", "b", [object()], "malformed"),
    ("too long", "b", [RemoteHypothesis(i, 1, 0.5) for i in range(100)], "entries"),
]


@pytest.mark.parametrize("cls", [Learner, ReferenceLearner])
@pytest.mark.parametrize("name,mod,hyps,msg", BAD_REMOTE, ids=[b[0] for b in BAD_REMOTE])
def test_bad_remote_lists(cls: type, name: str, mod: str, hyps: list, msg: str) -> None:  # type: ignore[type-arg]
    lrn = trained(cls)
    before = state(lrn)
    with pytest.raises(InvalidRemoteError, match=msg):
        lrn.feed_remote(mod, hyps, t=lrn.last_time)
    assert state(lrn) == before


def test_hypotheses_of_an_update_feed_another_learner() -> None:
    a, b = Learner(modality="a"), Learner(modality="b")
    u = a.feed_event(1.0, 3, 1.0)
    b.feed_remote("a", u.hypotheses, t=u.t)
    b.feed_remote("a", [Hypothesis(0, 1, 0.5, None, 1, 0.5)], t=2.0)
    assert b.stats()["mirrors"] == 1


def test_invalid_params_are_rejected(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError):
        Params(alpha_low=0.6)
    with pytest.raises(ValueError):
        Params(m_pub=9)
    bad = tmp_path / "p.json"
    bad.write_text('{"c_a": -1}')
    with pytest.raises(ParamsError, match="c_a"):
        Params.from_file(bad)
    with pytest.raises(ParamsError):
        Params.from_file(tmp_path / "missing.json")
