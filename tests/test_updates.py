"""Updates as values, and the batch's Updates that are built on first read."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest

from dtem.core import Hypothesis, Learner, Update
from dtem.core.updates import CHUNK
from streams import random_walk_events


def _stream(n: int, seed: int) -> tuple[np.ndarray, ...]:
    ev = list(random_walk_events(n, seed=seed))
    return tuple(np.array(c) for c in zip(*ev, strict=True))


def test_update_is_a_value() -> None:
    h = (Hypothesis(3, 1, 0.9, (1.0, 2.0, 0.5), 2, 0.9),)
    u = Update(1.5, 7, 0.8, None, h, 0.25, None, 10, 12)
    same = Update(t=1.5, cls=7, similarity=0.8, pose=None, hypotheses=h, continuity=0.25,
                  created=None, receptors=10, edges=12)  # fmt: skip
    assert u == same and hash(u) == hash(same) and u != u._replace(cls=8)
    assert u._replace(cls=8).cls == 8 and u.cls == 7
    assert tuple(u) == (1.5, 7, 0.8, None, h, 0.25, None, 10, 12, ())
    assert u._asdict()["hypotheses"] == h and u.imagined == ()
    assert pickle.loads(pickle.dumps(u)) == u
    assert repr(u).startswith("Update(t=1.5, cls=7, similarity=0.8,")
    with pytest.raises(AttributeError):
        u.cls = 3  # type: ignore[misc]


def test_batch_updates_read_late_equal_read_at_once() -> None:
    """A batch's Updates read after the learner went on (more batches, single
    events, storage growing) are those read straight away."""
    n = 5 * CHUNK + 17  # not a multiple of the chunk
    t, k, s, pose = _stream(2 * n, seed=5)
    now = Learner(modality="a").feed_events(t[:n], k[:n], s[:n], pose[:n])
    read_now = [u.values() for u in now]

    lrn = Learner(modality="a")
    late = lrn.feed_events(t[:n], k[:n], s[:n], pose[:n])
    lrn.feed_events(t[n:-5], k[n:-5], s[n:-5], pose[n:-5])
    for i in range(2 * n - 5, 2 * n):
        lrn.feed_event(float(t[i]), int(k[i]), float(s[i]), tuple(pose[i]))
    assert lrn.stats()["receptors"] > late[-1].receptors  # the map moved on
    # out of order, across chunk edges, then everything
    for i in [n - 1, CHUNK, CHUNK - 1, 0, 3 * CHUNK + 5]:
        assert late[i].values() == read_now[i], i
    assert [u.values() for u in late] == read_now
    assert any(u.hypotheses for u in late) and any(u.created is not None for u in late)


def test_batch_updates_survive_pickling_and_compare_with_eager_ones() -> None:
    t, k, s, pose = _stream(300, seed=6)
    batch = Learner(modality="a").feed_events(t, k, s, pose)
    one = Learner(modality="a")
    eager = [one.feed_event(float(a), int(b), float(c), tuple(d)) for a, b, c, d in
             zip(t, k, s, pose, strict=True)]  # fmt: skip
    assert pickle.loads(pickle.dumps(batch)) == eager
    assert {hash(u) for u in batch} == {hash(u) for u in eager}
    assert all(isinstance(u, Update) for u in batch)


def test_hypothesis_poses_when_only_some_receptors_have_one(assert_same: Any) -> None:
    """Receptors created without a pose, then a batch with poses: the batch's
    hypotheses name both kinds, each with its own creation pose (or None), as
    the reference records them."""
    from dtem.core.reference import ReferenceLearner

    t, k, s, pose = _stream(800, seed=7)
    fast, ref = Learner(modality="a"), ReferenceLearner(modality="a")
    for i in range(400):
        a, b, c = float(t[i]), int(k[i]), float(s[i])
        assert_same(fast.feed_event(a, b, c), ref.feed_event(a, b, c), i)
    batch = fast.feed_events(t[400:], k[400:], s[400:], pose[400:])
    for j, u in enumerate(batch):
        i = 400 + j
        assert_same(u, ref.feed_event(float(t[i]), int(k[i]), float(s[i]), tuple(pose[i])), i)
    poses = [h.pose for u in batch for h in u.hypotheses]
    assert None in poses and any(p is not None for p in poses)
