"""Every sample sent to a node is learned or counted with a reason (issue 15).

The 10-minute soak at 10 000 samples/s (docs/reliability.md) found samples
neither learned nor counted: ``overload`` counted messages, not samples, and
samples lost on the way never showed. Here a node is flooded over real Zenoh
sessions on loopback until it drops, with gaps in the feeder's sequence
numbers standing for messages lost in transit.
"""

from __future__ import annotations

import itertools
import threading
import time
import uuid
from collections.abc import Callable

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dtem import wire as w
from dtem.core import Params
from dtem.mesh import keys
from dtem.mesh.node import MapperNode, NodeConfig
from dtem.mesh.node.intake import Intake
from dtem.mesh.session import loopback_options, open_session
from dtem.mesh.transport import Incoming, ZenohTransport

P = Params.model_validate(
    {"default_modality": {"preprocess": {"kind": "quantiles", "bins": 18, "max_range": 10}}}
)


def _batch(seq: int, rows: int, rng: np.random.Generator) -> bytes:
    t = np.arange(seq, seq + rows, dtype=np.float64) * 0.01
    x = rng.uniform(0.5, 9.0, size=(rows, 45)).astype(np.float32)
    return w.encode(w.Samples(t=t, x=x, seq=seq))


def test_peek_seq_reads_seq_and_rows_of_sample_messages_only() -> None:
    rng = np.random.default_rng(0)
    assert w.peek_seq(_batch(700, 50, rng)) == (700, 50)
    one = w.encode(w.Sample(t=1.0, x=np.ones(4, np.float32), seq=9))
    assert w.peek_seq(one) == (9, 1)
    assert w.peek_seq(w.encode(w.Sample(t=1.0, x=np.ones(4, np.float32)))) is None  # no seq
    assert w.peek_seq(b"\xc1 not msgpack") is None
    assert w.peek_seq(one, max_size=10) is None  # too large: not even unpacked


def test_intake_counts_gaps_and_drops_in_samples_and_a_new_stream_is_no_loss() -> None:
    rng = np.random.default_rng(0)
    i = Intake(None)
    i.arrived(_batch(0, 50, rng), dropped=False)
    i.arrived(_batch(50, 50, rng), dropped=True)  # queue full: its 50 rows
    i.arrived(_batch(150, 50, rng), dropped=False)  # 100..149 never came
    i.arrived(_batch(0, 10, rng), dropped=False)  # seq back: a restarted feeder
    i.arrived(_batch(10, 10, rng), dropped=False)
    i.arrived(b"garbage", dropped=True)  # no seq: one input
    assert i.counts() == {"overload": 51, "lost_in_transit": 50}


@pytest.mark.mesh
@pytest.mark.slow
def test_a_flood_is_learned_or_counted_sample_for_sample(new_port: Callable[[], int]) -> None:
    """sent == learned + overload + lost_in_transit, each exactly."""
    mesh, mod = f"t{uuid.uuid4().hex[:8]}", "a"
    port = new_port()
    feed = ZenohTransport(open_session(loopback_options(port, listen=True)))
    node_tp = ZenohTransport(open_session(loopback_options(port)))
    cfg = NodeConfig(mesh=mesh, modality=mod, restore=False, snapshot_every=None, max_queued=8)
    node = MapperNode(node_tp, cfg, params=P)
    up = threading.Event()

    def on_progress(s: Incoming) -> None:
        up.set()

    sub = feed.subscribe(keys.progress(mesh, mod), on_progress)
    node.start()
    try:
        pub = feed.publisher(keys.samples(mesh, mod))
        assert up.wait(30), "the node published no progress"
        rng = np.random.default_rng(1)
        rows, batches = 50, 300
        gaps = {40, 41, 200}  # batches never sent: lost on the way, as far as the node knows
        seq = 0
        for b in range(batches):
            if b not in gaps:
                pub.put(_batch(seq, rows, rng))
            seq += rows
        pub.put(_batch(seq, 1, rng))  # the last: shows a loss just before it
        sent = seq + 1
        # a node answers status from its learner thread after what was queued
        # before the query, so this one counts every batch above
        replies = [r for r in feed.get(keys.status(mesh, mod), timeout=30) if r.ok]
        assert replies, "no status"
        st = w.decode(replies[0].payload, (w.Status,), max_size=None)
        pub.close()
    finally:
        sub.close()
        node.stop()
        node_tp.close()
        feed.close()
    lost, over = st.rejected.get("lost_in_transit", 0), st.rejected.get("overload", 0)
    figures = f"sent {sent}, learned {st.samples}, rejected {st.rejected}"
    assert lost == len(gaps) * rows, figures
    assert over > 0, f"the flood did not overload the node: {figures}"
    assert over % rows in (0, 1), figures  # whole batches (and perhaps the last sample)
    assert set(st.rejected) <= {"lost_in_transit", "overload"}, figures
    assert st.samples + over + lost == sent, figures


@pytest.mark.mesh
@pytest.mark.slow
def test_a_subscriber_that_stops_reading_stalls_neither_the_node_nor_its_links(
    new_port: Callable[[], int],
) -> None:
    """A watcher of the node's events (a dashboard) whose Zenoh thread stops
    for 20 s. With ``BLOCK`` events the node's learner thread waited 5 s in a
    put (``block.wait_before_close``) and Zenoh then closed the transport to
    the watcher (measured: a 5.02 s gap in the node's progress); had the
    watcher been the feeder, the samples in flight on it were lost with it."""
    mesh, mod = f"t{uuid.uuid4().hex[:8]}", "a"
    port = new_port()
    feed = ZenohTransport(open_session(loopback_options(port, listen=True)))
    node_tp = ZenohTransport(open_session(loopback_options(port)))
    dash = ZenohTransport(open_session(loopback_options(port)))
    node = MapperNode(
        node_tp, NodeConfig(mesh=mesh, modality=mod, restore=False, snapshot_every=None), params=P
    )
    stalled, release = threading.Event(), threading.Event()
    beats: list[float] = []
    beat = threading.Event()

    def on_event(s: Incoming) -> None:
        if not stalled.is_set():  # the first event stops the watcher
            stalled.set()
            release.wait(20.0)  # Zenoh's thread for this link stops reading

    def on_progress(s: Incoming) -> None:
        beats.append(time.monotonic())
        beat.set()

    subs = [
        dash.subscribe(keys.events(mesh, mod), on_event),
        feed.subscribe(keys.progress(mesh, mod), on_progress),
    ]
    node.start()
    try:
        pub = feed.publisher(keys.samples(mesh, mod))
        assert beat.wait(30), "the node published no progress"
        rng = np.random.default_rng(2)
        protos = rng.uniform(0.5, 9.0, size=(40, 45)).astype(np.float32)
        seq, rows = 0, 50
        t_end = time.monotonic() + 22.0  # past the stall and a 5 s blocked put
        while time.monotonic() < t_end:
            t = np.arange(seq, seq + rows, dtype=np.float64) * 0.01
            idx = (np.arange(seq, seq + rows) // 3) % len(protos)
            x = protos[idx] + rng.normal(0.0, 0.05, (rows, 45)).astype(np.float32)
            pub.put(w.encode(w.Samples(t=t, x=x, seq=seq)))
            seq += rows
            release.wait(0.005)  # a sensor's pace, 10 000 samples/s
        release.set()
        replies = [r for r in feed.get(keys.status(mesh, mod), timeout=30) if r.ok]
        st = w.decode(replies[0].payload, (w.Status,), max_size=None)
        pub.close()
    finally:
        release.set()
        for h in subs:
            h.close()
        node.stop()
        for tp in (dash, node_tp, feed):
            tp.close()
    gap = max(b - a for a, b in itertools.pairwise(beats))
    figures = f"sent {seq}, learned {st.samples}, rejected {st.rejected}, longest gap {gap:.2f} s"
    assert stalled.is_set()
    assert gap < 3.0, figures
    assert st.samples + sum(st.rejected.values()) == seq, figures


_VALUES = st.one_of(
    st.none(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(),
    st.sampled_from(["sample", "samples", "event"]),
    st.binary(max_size=16),
    st.lists(st.integers(-5, 2**40) | st.floats() | st.text(max_size=2), max_size=3),
)
_FIELDS = st.sampled_from(["v", "type", "seq", "t", "x", "shape", "dtype", "data"])
_MAPS = st.recursive(
    st.dictionaries(_FIELDS, _VALUES, max_size=6),
    lambda inner: st.dictionaries(_FIELDS, _VALUES | inner, max_size=6),
    max_leaves=12,
)


@pytest.mark.fuzz
@given(st.binary(max_size=512) | _MAPS.map(lambda d: bytes(msgpack.packb(d))))
@settings(max_examples=400, deadline=None, database=None)
def test_peek_seq_never_raises_and_gives_a_sane_pair_or_none(payload: bytes) -> None:
    got = w.peek_seq(payload)  # on a Zenoh thread for every input: it must not raise
    assert got is None or (got[0] >= 0 and got[1] >= 1)


@pytest.mark.fuzz
@given(st.integers(0, 2**40), st.integers(1, 64))
@settings(max_examples=50, deadline=None, database=None)
def test_peek_seq_agrees_with_the_decoder(seq: int, rows: int) -> None:
    payload = _batch(seq, rows, np.random.default_rng(seq % 1000))
    msg = w.decode(payload, (w.Samples,))
    assert w.peek_seq(payload) == (msg.seq, len(msg.t))
