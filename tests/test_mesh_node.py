"""Node logic in process, over the in-memory transport (no Zenoh sessions)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dtem import wire as w
from dtem.core import Learner, Params
from dtem.core.fusion import run_fused
from dtem.mesh import keys
from dtem.mesh.feeder import Feeder
from dtem.mesh.node import MapperNode, NodeConfig
from dtem.mesh.store import MapStore
from dtem.mesh.transport import MemoryBus

P = Params.model_validate(
    {"default_modality": {"preprocess": {"kind": "quantiles", "bins": 18, "max_range": 10}}}
)


def _stream(n=300, seed=1, gaps=False):
    rng = np.random.default_rng(seed)
    protos = rng.uniform(0.5, 9.0, size=(6, 90))
    for i in range(n):
        x = protos[(i // 7) % 6] + rng.normal(0.0, 0.05, 90)
        s = {"a": x[:45].astype(np.float32), "b": x[45:].astype(np.float32)}
        if gaps and i % 5 == 0:
            del s["b"]
        yield i * 0.25, s, (float(i), 0.0, 0.0)


@pytest.fixture
def bus(tmp_path):
    b = MemoryBus()
    store = MapStore(b.transport(), tmp_path / "maps.db", mesh="t")
    store.start()
    yield b
    store.stop()


def _nodes(bus, **kw):
    nodes = {}
    for m in "ab":
        cfg = NodeConfig(mesh="t", modality=m, snapshot_every=None, **kw)
        nodes[m] = MapperNode(bus.transport(), cfg, params=P)
        nodes[m].start()
    return nodes


@pytest.mark.parametrize("gaps", [False, True])
def test_lock_step_nodes_compute_run_fused(bus, gaps):
    nodes = _nodes(bus)
    f = Feeder(bus.transport(), "t", ["a", "b"])
    f.wait_ready(storage=True, timeout=10)
    f.feed(_stream(gaps=gaps))
    for n in nodes.values():
        n.stop()
    ref = {m: Learner(P, modality=m) for m in "ab"}
    run_fused(ref, _stream(gaps=gaps))
    for m, n in nodes.items():
        assert n.learner.to_bytes() == ref[m].to_bytes()
        assert n.learner.stats()["cross_edges"] > 0
        assert not n.rejected


def test_queries_restore_and_landmarks(bus):
    nodes = _nodes(bus)
    tp = bus.transport()
    f = Feeder(tp, "t", ["a", "b"], sync=False)
    f.wait_ready(timeout=10)
    f.feed(_stream(100))
    tp.put(keys.samples("t", "a"), w.encode(w.Landmark(t=100.0, label="door")))
    tp.put(keys.samples("t", "a"), w.encode(w.Event(t=101.0, cls=3, similarity=0.8)))
    f.drain()
    (st,) = [w.decode(r.payload, (w.Status,)) for r in tp.get(keys.status("t", "a"))]
    assert st.samples == 102 and st.peers == {"b": [nodes["b"].zid]}
    (summary,) = [
        w.decode(r.payload, (w.MapSummary,))
        for r in tp.get(keys.live_map("t", "a") + "?format=summary")
    ]
    assert summary.stats["receptors"] == nodes["a"].learner.stats()["receptors"]
    (gml,) = tp.get(keys.live_map("t", "a") + "?format=graphml")
    assert b"graphml" in gml.payload
    (js,) = tp.get(keys.live_map("t", "a") + "?format=json")
    assert isinstance(json.loads(js.payload), dict)
    (bad,) = tp.get(keys.live_map("t", "a") + "?format=nope")
    assert not bad.ok
    before = nodes["a"].learner.to_bytes()
    for n in nodes.values():
        n.stop()
    again = MapperNode(bus.transport(), NodeConfig(mesh="t", modality="a"), params=P)
    again.start()
    assert again.restored and again.labels == {"door": 0}
    assert again.learner.to_bytes() == before
    again.stop()


def test_no_storage_starts_a_new_map():
    bus = MemoryBus()
    n = MapperNode(bus.transport(), NodeConfig(mesh="t", modality="a", restore_timeout=0.1))
    n.start()
    assert not n.restored
    n.stop()


def test_final_snapshot_is_confirmed_by_either_storage():
    import msgpack

    from dtem.mesh.node.snapshots import confirms

    node = MapperNode(MemoryBus().transport(), NodeConfig(mesh="m", modality="a"))
    snap = node.snapshot()
    created = snap.header.created
    # dtem store answers ?meta with a small map
    assert confirms(msgpack.packb({"key": "k", "version": 3, "created": created}), created)
    assert not confirms(msgpack.packb({"created": created + 1.0}), created)
    # zenohd's storage manager ignores ?meta and returns the snapshot itself
    assert confirms(w.encode(snap), created)
    assert not confirms(b"\x00garbage", created)


def test_batched_windowed_feed_equals_the_learner_and_bad_rows_are_rejected():
    bus = MemoryBus()
    cfg = NodeConfig(mesh="t", modality="a", snapshot_every=None, restore=False)
    node = MapperNode(bus.transport(), cfg, params=P)
    node.start()
    f = Feeder(bus.transport(), "t", ["a"], sync=False, window=64, batch=16)
    assert f.batch == 16
    f.wait_ready(timeout=10)
    steps = [(t, {"a": s["a"]}, pose) for t, s, pose in _stream(200)]
    f.feed(steps)
    tp = bus.transport()
    key = keys.samples("t", "a")
    x = np.ones((3, 45), np.float32)
    nan = x.copy()
    nan[1, 2] = np.nan
    tp.put(key, w.encode(w.Samples.model_construct(t=np.array([100.0, 101, 102]), x=nan)))
    tp.put(key, w.encode(w.Samples(t=np.array([1.0, 2, 3]), x=x)))  # every row too old
    t_end = steps[-1][0]
    # one row back in time: the others are learned, one by one
    tp.put(key, w.encode(w.Samples(t=np.array([t_end + 1, t_end + 0.5, t_end + 2]), x=x)))
    # rows the wire takes and the learner refuses (30 values, not 45): each rejected
    narrow = np.ones((2, 30), np.float32)
    tp.put(key, w.encode(w.Samples(t=np.array([t_end + 3, t_end + 4]), x=narrow)))
    f.close()
    node.stop()
    ref = Learner(P, modality="a")
    for t, s, pose in steps:
        ref.feed_sample(t, s["a"], pose)
    ref.feed_sample(t_end + 1, x[0])
    ref.feed_sample(t_end + 2, x[2])
    assert node.learner.to_bytes() == ref.to_bytes()
    assert node.samples == len(steps) + 2
    assert node.rejected == {"invalid_sample": 3, "time_backwards": 4}
