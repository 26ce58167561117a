"""The fused semantics of run_fused, with a recording learner and the real one."""

from __future__ import annotations

import numpy as np

from dtem.core import Learner, Params, Update
from dtem.core.fusion import run_fused
from dtem.core.types import Hypothesis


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
