"""The mesh over real Zenoh on loopback: node and store subprocesses, the test
process as hub and feeder. Multicast scouting off, one free port per test; all
waiting is on liveliness, progress messages or query replies, with timeouts."""

from __future__ import annotations

import contextlib
import queue
import signal
import struct
import time

import msgpack
import numpy as np
import pytest
from dtem.tools.publish import split_scans

from dtem import wire as w
from dtem.core import Learner
from dtem.core.fusion import run_fused
from dtem.mesh import keys
from dtem.mesh.feeder import Feeder

pytestmark = [pytest.mark.mesh, pytest.mark.slow, pytest.mark.timeout(240)]

MODS = ["laser_left", "laser_right"]


def get_one(mesh, selector: str, expect=None, timeout: float = 10.0):
    replies = [r for r in mesh.transport.get(selector, timeout=timeout) if r.ok]
    assert replies, f"no reply to {selector}"
    if expect is None:
        return replies[0].payload
    return w.decode(replies[0].payload, (expect,), max_size=None)


def status(mesh, mod: str) -> w.Status:
    return get_one(mesh, keys.status(mesh.name, mod), w.Status)


def live_map(mesh, mod: str) -> w.Snapshot:
    return get_one(mesh, keys.live_map(mesh.name, mod), w.Snapshot)


class ProgressWatch:
    """Progress messages of a mesh, to wait on."""

    def __init__(self, mesh) -> None:
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self.h = mesh.transport.subscribe(keys.progress_all(mesh.name), self.q.put)

    def wait(self, pred, timeout: float = 20.0) -> w.Progress:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                s = self.q.get(timeout=left)
            except queue.Empty:
                break
            p = w.decode(s.payload, (w.Progress,))
            if pred(p):
                return p
        raise AssertionError("the awaited progress did not come")

    def close(self) -> None:
        self.h.close()


def test_two_nodes_store_feeder_equal_in_process_fusion(
    mesh, freiburg_scans, params_file, test_params, tmp_path
):
    n1, n2 = 600, 800
    steps = list(split_scans(freiburg_scans[:n2], MODS))
    db = tmp_path / "maps.db"
    mesh.store(db)
    procs = {m: mesh.node(m, "--params", str(params_file), "--snapshot-every", "0") for m in MODS}

    feeder = Feeder(mesh.transport, mesh.name, MODS, rate=None)
    feeder.wait_ready(storage=True, timeout=60)
    t0 = time.monotonic()
    assert feeder.feed(steps[:n1]) == n1
    fed_s = time.monotonic() - t0

    lrns = {m: Learner(test_params, modality=m) for m in MODS}
    run_fused(lrns, steps[:n1])
    for m in MODS:
        snap = live_map(mesh, m)
        assert snap.learner == lrns[m].to_bytes(), f"{m}: mesh map differs from run_fused"
        st = status(mesh, m)
        assert st.stats["cross_edges"] > 0, st.stats
        assert st.samples == n1 and not st.rejected, st
        assert set(st.peers) == set(MODS) - {m}

    # every node exits (SIGTERM: final snapshot), then the store has the maps
    for m in MODS:
        assert mesh.stop(procs[m]) == 0, mesh.log_of(procs[m])
    assert mesh.nodes.wait_for(lambda a: not a, 10)
    saved = {}
    for m in MODS:
        snap = get_one(mesh, keys.stored_map(mesh.name, m), w.Snapshot)
        assert snap.learner == lrns[m].to_bytes()
        assert snap.header.samples == n1 and snap.header.modality == m
        saved[m] = snap.learner

    # restarted nodes restore and go on learning where they stopped
    for m in MODS:
        procs[m] = mesh.node(m, "--params", str(params_file), "--snapshot-every", "0")
        st = status(mesh, m)
        assert st.restored and st.samples == n1
    feeder.close()
    feeder = Feeder(mesh.transport, mesh.name, MODS, rate=None)
    feeder.wait_ready(storage=True, timeout=60)
    feeder.feed(steps[n1:n2])
    again = {m: Learner.from_bytes(saved[m]) for m in MODS}
    run_fused(again, steps[n1:n2])
    for m in MODS:
        assert live_map(mesh, m).learner == again[m].to_bytes()
        assert status(mesh, m).samples == n2
    feeder.close()
    print(f"lock-step over Zenoh: {n1 / fed_s:.0f} steps/s")


def test_sigkill_noticed_within_a_second_and_restore(mesh, freiburg_scans, params_file, tmp_path):
    steps = list(split_scans(freiburg_scans[:120], MODS))
    mesh.store(tmp_path / "maps.db")
    left = mesh.node("laser_left", "--params", str(params_file))
    right = mesh.node("laser_right", "--params", str(params_file))
    feeder = Feeder(mesh.transport, mesh.name, MODS, rate=None)
    feeder.wait_ready(storage=True, timeout=60)
    feeder.feed(steps[:80])
    feeder.close()

    # a snapshot on request, confirmed by the store
    snap = get_one(mesh, keys.live_map(mesh.name, "laser_right") + "?snapshot=put", w.Snapshot)
    created = snap.header.created
    deadline = time.monotonic() + 10
    stored = False
    while not stored and time.monotonic() < deadline:
        # the store's writer may be behind the put: ask until its reply says it has it
        replies = mesh.transport.get(keys.stored_map(mesh.name, "laser_right") + "?meta", timeout=5)
        stored = any(r.ok and msgpack.unpackb(r.payload)["created"] == created for r in replies)
    assert stored

    watch = ProgressWatch(mesh)
    killed = time.monotonic()
    right.send_signal(signal.SIGKILL)
    right.wait(10)
    p = watch.wait(lambda p: p.modality == "laser_left" and "laser_right" not in p.peers, 5)
    noticed = time.monotonic() - killed
    watch.close()
    assert p.modality == "laser_left"
    assert noticed < 1.0, f"noticed after {noticed:.2f} s"

    # the survivor keeps mapping
    solo = Feeder(mesh.transport, mesh.name, ["laser_left"], sync=False, rate=None)
    solo.wait_ready(timeout=30)
    solo.feed([(t, {"laser_left": s["laser_left"]}, pose) for t, s, pose in steps[80:100]])
    solo.close()
    assert status(mesh, "laser_left").samples == 100
    assert left.poll() is None

    # the killed one restores its last snapshot
    mesh.node("laser_right", "--params", str(params_file))
    st = status(mesh, "laser_right")
    assert st.restored and st.samples == 80
    assert live_map(mesh, "laser_right").learner == snap.learner


def _sample(t, x) -> bytes:
    # model_construct: the sender side skips validation, the node must not
    x = np.asarray(x, dtype=np.float32)
    return w.encode(
        w.Sample.model_construct(v=1, type="sample", t=t, x=x, pose=None, seq=None, sync=None)
    )


def test_bad_input_rejected_counted_map_unchanged(mesh, freiburg_scans, params_file):
    steps = list(split_scans(freiburg_scans[:40], ["laser_left"]))
    node = mesh.node("laser_left", "--params", str(params_file), "--snapshot-every", "0")
    feeder = Feeder(mesh.transport, mesh.name, ["laser_left"], sync=False, rate=None)
    feeder.wait_ready(timeout=30)
    feeder.feed(steps)
    feeder.close()
    before = live_map(mesh, "laser_left").learner
    t_last = steps[-1][0]
    good = steps[-1][1]["laser_left"]

    samples = keys.samples(mesh.name, "laser_left")
    activity = keys.activity(mesh.name, "laser_right")
    nan = good.copy()
    nan[3] = np.nan
    bad_version = msgpack.packb({**msgpack.unpackb(_sample(t_last + 1, good)), "v": 99})
    unknown = w.ActivityList.model_construct(  # skips the check the node must make
        modality="laser_right",
        seq=0,
        t=t_last,
        receptors=3,
        hypotheses=[w.HypothesisEntry(id=7, seq_id=0, activity=0.9)],
    )
    big = b"\x00" * (50 * 1024 * 1024)
    cases = [
        (samples, b"\xc1 not msgpack", "decode_error"),
        (samples, struct.pack("<d", 1.0) * 3, "decode_error"),
        (samples, bad_version, "schema_version"),
        (samples, _sample(t_last + 1, nan), "invalid_sample"),
        (samples, _sample(t_last + 1, good[:10]), "invalid_sample"),
        (samples, big, "too_large"),
        (samples, _sample(t_last - 100.0, good), "time_backwards"),
        (samples, w.encode(unknown), "wrong_type"),
        (activity, w.encode(unknown), "unknown_receptor"),
        (activity, b"garbage", "decode_error"),
        (activity, msgpack.packb({"v": 2, "type": "activity"}), "schema_version"),
    ]
    watch = ProgressWatch(mesh)
    for key, payload, _ in cases:
        mesh.transport.put(key, payload)
    watch.wait(lambda p: p.modality == "laser_left" and p.rejected >= len(cases), 30)
    watch.close()

    st = status(mesh, "laser_left")
    want: dict[str, int] = {}
    for _, _, reason in cases:
        want[reason] = want.get(reason, 0) + 1
    assert st.rejected == want
    assert node.poll() is None
    assert st.samples == len(steps)
    assert live_map(mesh, "laser_left").learner == before
    log = mesh.log_of(node)
    for reason in want:
        assert f"({reason}," in log


@pytest.mark.parametrize("kind", ["memory", "zenoh"])
def test_an_inbox_takes_what_other_transports_publish_never_its_own(kind, new_port) -> None:
    """A node takes its peers' lists from an inbox on its own thread; its own
    lists, published on a key the inbox matches, must never land there (a full
    inbox would block the very put that should have been drained)."""
    from dtem.mesh.session import loopback_options, open_session
    from dtem.mesh.transport import MemoryBus, ZenohTransport

    if kind == "memory":
        bus = MemoryBus()
        mine, other = bus.transport(), bus.transport()
    else:
        port = new_port()
        mine = ZenohTransport(open_session(loopback_options(port, listen=True)))
        other = ZenohTransport(open_session(loopback_options(port)))
    try:
        box = mine.inbox("t/*/activity", 4)
        own, theirs = mine.publisher("t/a/activity"), other.publisher("t/b/activity")
        # a plain subscription beside the inbox says when the other's puts arrive
        arrived: queue.SimpleQueue[object] = queue.SimpleQueue()
        watch = mine.subscribe("t/b/activity", arrived.put)
        got: list[tuple[str, bytes]] = []
        deadline = time.monotonic() + 20.0
        n = 0
        while len(got) < 3 and time.monotonic() < deadline:
            own.put(b"own")  # delivered at once if it were delivered at all
            got += [(s.key, s.payload) for s in box.take(100)]
            theirs.put(b"%d" % n)  # before the subscription is known, this may be lost
            n += 1
            with contextlib.suppress(queue.Empty):
                arrived.get(timeout=0.05)
            got += [(s.key, s.payload) for s in box.take(100)]
        watch.close()
        assert len(got) >= 3, got
        assert all(key == "t/b/activity" and payload != b"own" for key, payload in got), got
        assert [int(p) for _, p in got] == sorted(int(p) for _, p in got)  # in order
        box.close()
    finally:
        mine.close()
        other.close()
