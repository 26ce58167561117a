"""The fused semantics of run_fused, with a recording learner and the real one."""

from __future__ import annotations

import numpy as np
import pytest

from dtem.core import Learner, Params, Update
from dtem.core.fusion import run_fused
from dtem.core.reference import ReferenceLearner
from dtem.core.types import Hypothesis, RemoteHypothesis


class Recorder:
    """Emits an event at every sample; records what it is fed."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.calls: list[tuple] = []

    def feed_sample(self, t, x, pose=None):
        self.calls.append(("sample", t))
        h = (Hypothesis(int(t), 0, 0.9, None, 1, 0.9),)
        return Update(t, 0, 1.0, pose, h, 0.0, None, int(t) + 1, 0)

    def feed_remote(self, modality, hypotheses, t=None):
        self.calls.append(("remote", modality, t))


def test_lists_arrive_before_the_next_time_in_t_then_modality_order():
    a, b, c = Recorder("a"), Recorder("b"), Recorder("c")
    stream = [
        (1.0, {"a": 0, "b": 0, "c": 0}, None),
        (2.0, {"a": 0, "c": 0}, None),
        (3.0, {"b": 0}, None),
    ]
    run_fused({"c": c, "a": a, "b": b}, stream)
    assert a.calls == [("sample", 1.0), ("remote", "b", 1.0), ("remote", "c", 1.0), ("sample", 2.0)]
    # b had no sample at 2.0: at 3.0 it gets t=1 lists first, then t=2, a before c
    assert b.calls == [
        ("sample", 1.0),
        ("remote", "a", 1.0),
        ("remote", "c", 1.0),
        ("remote", "a", 2.0),
        ("remote", "c", 2.0),
        ("sample", 3.0),
    ]


def _stream(n=300, seed=0):
    rng = np.random.default_rng(seed)
    protos = rng.uniform(0.5, 9.0, size=(6, 90))
    for i in range(n):
        x = protos[(i // 7) % 6] + rng.normal(0.0, 0.05, 90)
        yield i * 0.25, {"a": x[:45].copy(), "b": x[45:].copy()}, (float(i), 0.0, 0.0)


def test_run_fused_makes_cross_edges_and_is_deterministic():
    p = Params.model_validate(
        {"default_modality": {"preprocess": {"kind": "quantiles", "bins": 18, "max_range": 10}}}
    )
    runs = []
    for _ in range(2):
        lrns = {m: Learner(p, modality=m) for m in "ab"}
        ups = run_fused(lrns, _stream())
        runs.append(({m: lr.to_bytes() for m, lr in lrns.items()}, ups))
        assert all(lr.stats()["cross_edges"] > 0 for lr in lrns.values())
    assert runs[0] == runs[1]


def _aliased_route(learner, cross_agreement: float) -> list[int]:
    """Modality ``a`` sees places P and Q alike (classes 1..5); ``b`` tells
    them apart (its receptors 10.. at P, 20.. at Q), sure of both (0.9).
    Three passes through P teach ``a`` the sequence and its context; then a
    pass through Q. Returns how many receptors ``a`` made on each pass."""
    p = Params(cross_agreement=cross_agreement)
    lrn = learner(p, modality="a")
    made = []
    t = 0.0
    for place in (10, 10, 10, 20):
        n = 0
        for k in range(1, 6):
            lrn.feed_remote("b", [RemoteHypothesis(place + k, 1, 0.9, 1)], t - 0.1)
            u = lrn.feed_event(t, k, 1.0)
            n += u.created is not None
            t += 1.0
        made.append(n)
        t += 30.0
    return made


@pytest.mark.parametrize("learner", [Learner, ReferenceLearner])
def test_another_modality_tells_an_aliased_place_apart(learner) -> None:
    """A place recognised by its own sequence, where a sure modality's cross
    edges say "not here", is a new place (change 7); off, it is recognised."""
    on, off = _aliased_route(learner, 0.25), _aliased_route(learner, 0.0)
    assert on[1:3] == off[1:3] == [0, 0]  # P recognised once learned, either way
    assert off[3] == 0  # the rule off: Q taken for P
    assert on[3] > 0  # on: Q gets receptors of its own
