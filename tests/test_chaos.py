"""Faults with real processes over real Zenoh (issue 15): the store killed
with SIGKILL in the middle of a burst of snapshot puts; the store's disk
full; a node killed while it writes snapshots; time going backwards or
jumping ahead; a flood of garbage and huge messages."""

from __future__ import annotations

import hashlib
import signal
import sqlite3
import threading
import time

import msgpack
import psutil
import pytest

from dtem.mesh import keys

pytestmark = [pytest.mark.mesh, pytest.mark.slow, pytest.mark.timeout(240)]


def _payload(i: int, size: int = 1 << 20) -> bytes:
    """``size`` bytes that say which put they are and whether they are whole:
    the index, a filler, and the SHA-256 of the rest at the end."""
    body = i.to_bytes(8, "little") + hashlib.sha256(str(i).encode()).digest() * (size // 32)
    return body + hashlib.sha256(body).digest()


def _whole(payload: bytes) -> int | None:
    body, digest = payload[:-32], payload[-32:]
    return int.from_bytes(body[:8], "little") if hashlib.sha256(body).digest() == digest else None


def test_store_killed_during_a_burst_keeps_whole_versions(mesh, tmp_path) -> None:
    db = tmp_path / "maps.db"
    key = keys.stored_map(mesh.name, "chaos")
    store = mesh.store(db, "--keep", "1000")
    stop = threading.Event()
    sent: list[int] = []

    def burst() -> None:
        i = 0
        while not stop.is_set() and i < 400:
            mesh.transport.put(key, _payload(i))
            sent.append(i)
            i += 1

    feeder = threading.Thread(target=burst)
    feeder.start()
    deadline = time.monotonic() + 60
    stored = 0
    while stored < 10 and time.monotonic() < deadline:  # kill once some are written
        replies = [r for r in mesh.transport.get(f"{key}?versions", timeout=5) if r.ok]
        stored = len(msgpack.unpackb(replies[0].payload)) if replies else 0
    assert stored >= 10
    store.send_signal(signal.SIGKILL)
    assert store.wait(10) == -signal.SIGKILL
    stop.set()
    feeder.join(30)

    with sqlite3.connect(db) as con:  # opening recovers the WAL of the killed writer
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = con.execute(
            "SELECT version, payload FROM maps WHERE key = ? ORDER BY version", (key,)
        ).fetchall()
    con.close()
    assert len(rows) >= stored
    indices = [_whole(bytes(p)) for _, p in rows]
    assert None not in indices, "a version holds a torn payload"
    # every version is a put, whole, in the order sent, numbered without gaps
    assert indices == sorted(indices) and len(set(indices)) == len(indices)
    assert [v for v, _ in rows] == list(range(1, len(rows) + 1))

    mesh.store(db, "--keep", "1000")
    replies = [r for r in mesh.transport.get(key, timeout=10) if r.ok]
    assert replies and _whole(replies[0].payload) == indices[-1]


def _store_status(mesh):  # type: ignore[no-untyped-def]
    from dtem import wire as w

    replies = [r for r in mesh.transport.get(keys.stores_status_all(mesh.name), timeout=10) if r.ok]
    assert len(replies) == 1
    return w.decode(replies[0].payload, (w.StoreStatus,), max_size=None)


def test_store_disk_full_keeps_answering_and_keeps_whole_versions(mesh, tmp_path) -> None:
    """A store whose database may not pass 8 MB (``--max-mb``: SQLite's
    ``max_page_count``, which fails a write with SQLITE_FULL as a full disk
    does) takes a burst of 40 puts of 1 MB: the puts that do not fit fail
    whole, are logged and counted in its status; the store lives on, answers
    gets with the newest whole version byte for byte, and the database passes
    ``PRAGMA integrity_check``."""
    db = tmp_path / "maps.db"
    key = keys.stored_map(mesh.name, "chaos")
    store = mesh.store(db, "--keep", "1000", "--max-mb", "8")
    sent = 40
    for i in range(sent):
        mesh.transport.put(key, _payload(i))
    deadline = time.monotonic() + 60
    st = _store_status(mesh)
    while st.puts + sum(st.failed.values()) < sent and time.monotonic() < deadline:
        st = _store_status(mesh)  # answered from Zenoh's thread, not behind the writer
    assert st.puts + sum(st.failed.values()) == sent, st
    assert 0 < st.puts < sent and st.failed == {"disk_full": sent - st.puts}, st
    assert st.last_error is not None and "disk_full" in st.last_error
    assert store.poll() is None
    assert "not stored (disk_full)" in mesh.log_of(store)

    # the puts that fit are the first ones, each whole, numbered without gaps
    listing = msgpack.unpackb(
        next(r for r in mesh.transport.get(f"{key}?versions", timeout=10) if r.ok).payload
    )
    assert [v["version"] for v in listing] == list(range(st.puts, 0, -1))
    replies = [r for r in mesh.transport.get(key, timeout=10) if r.ok]
    assert len(replies) == 1 and replies[0].payload == _payload(st.puts - 1)
    replies = [r for r in mesh.transport.get(f"{key}?version=1", timeout=10) if r.ok]
    assert len(replies) == 1 and replies[0].payload == _payload(0)
    after = _store_status(mesh)
    assert after.queries >= 3 and after.failed == st.failed  # gets answered, no new failures

    with sqlite3.connect(db) as con:  # a second connection, the store still writing to it
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = con.execute("SELECT payload FROM maps WHERE key = ? ORDER BY version", (key,))
        assert [_whole(bytes(p)) for (p,) in rows] == list(range(st.puts))
    con.close()
    assert mesh.stop(store) == 0
    assert f"{st.puts} snapshot(s) stored this run, {sent - st.puts} not stored" in (
        mesh.log_of(store)
    )


def test_node_killed_while_it_writes_snapshots_restores_and_learns_on(
    mesh, freiburg_scans, params_file, tmp_path
) -> None:
    """A node writing a snapshot every 0.1 s is SIGKILLed at whatever point
    of its loop it is (encoding or putting, often: this does not aim at the
    put itself); the restarted node restores a whole version (a torn one
    would be counted as bad_snapshot and skipped) and keeps learning."""
    from dtem.tools.publish import split_scans

    from dtem import wire as w
    from dtem.mesh.feeder import Feeder

    mod = "laser_left"
    steps = list(split_scans(freiburg_scans[:300], [mod]))
    mesh.store(tmp_path / "maps.db", "--keep", "1000")
    node = mesh.node(mod, "--params", str(params_file), "--snapshot-every", "0.1")
    feeder = Feeder(mesh.transport, mesh.name, [mod], sync=False, rate=None)
    feeder.wait_ready(storage=True, timeout=60)
    feeder.feed(steps[:250])
    feeder.close()
    key = keys.stored_map(mesh.name, mod)
    deadline = time.monotonic() + 30
    versions = 0
    while versions < 5 and time.monotonic() < deadline:
        replies = [r for r in mesh.transport.get(f"{key}?versions", timeout=5) if r.ok]
        versions = len(msgpack.unpackb(replies[0].payload)) if replies else 0
    assert versions >= 5
    node.send_signal(signal.SIGKILL)
    assert node.wait(10) == -signal.SIGKILL

    node = mesh.node(mod, "--params", str(params_file), "--snapshot-every", "0")
    (reply,) = [r for r in mesh.transport.get(keys.status(mesh.name, mod), timeout=10) if r.ok]
    st = w.decode(reply.payload, (w.Status,), max_size=None)
    assert st.restored and 0 < st.samples <= 250
    restored = st.samples
    solo = Feeder(mesh.transport, mesh.name, [mod], sync=False, rate=None)
    solo.wait_ready(timeout=30)
    solo.feed(steps[250:300])
    solo.close()
    (reply,) = [r for r in mesh.transport.get(keys.status(mesh.name, mod), timeout=10) if r.ok]
    after = w.decode(reply.payload, (w.Status,), max_size=None)
    assert after.samples == restored + 50
    assert after.stats["receptors"] >= st.stats["receptors"]
    assert node.poll() is None


def test_time_going_backwards_or_jumping_hours_ahead(mesh, freiburg_scans, params_file) -> None:
    """Samples from the past are refused and counted; a jump of five hours is
    a pause (no edge spans it) the node maps across; its map stays one the
    snapshot checks accept."""
    import numpy as np
    from dtem.tools.publish import split_scans

    from dtem import wire as w
    from dtem.core import Learner
    from dtem.mesh.feeder import Feeder

    mod = "laser_left"
    steps = list(split_scans(freiburg_scans[:200], [mod]))
    node = mesh.node(mod, "--params", str(params_file), "--snapshot-every", "0")
    feeder = Feeder(mesh.transport, mesh.name, [mod], sync=False, rate=None)
    feeder.wait_ready(timeout=30)
    feeder.feed(steps[:100])
    t_last = steps[99][0]
    past = [
        (t_last - dt, s, p) for dt, (_, s, p) in zip((1.0, 60.0, 1e6), steps[100:103], strict=True)
    ]
    feeder.feed(past)
    jump = 5 * 3600.0
    feeder.feed([(t + jump, s, p) for t, s, p in steps[100:200]])
    feeder.close()

    (reply,) = [r for r in mesh.transport.get(keys.status(mesh.name, mod), timeout=10) if r.ok]
    st = w.decode(reply.payload, (w.Status,), max_size=None)
    assert st.rejected == {"time_backwards": 3}
    assert st.samples == 200 and st.last_sample_t == steps[199][0] + jump  # learned ones
    assert node.poll() is None
    (reply,) = [r for r in mesh.transport.get(keys.live_map(mesh.name, mod), timeout=10) if r.ok]
    lrn = Learner.from_bytes(w.decode(reply.payload, (w.Snapshot,), max_size=None).learner)
    assert lrn.samples == 200
    times = np.array([e["t"] for e in lrn.to_json()["receptors"]])
    assert times.max() > t_last + jump  # it learned after the jump


def _rss_kb(pid: int) -> int:
    return int(psutil.Process(pid).memory_info().rss) // 1024


def test_flood_of_garbage_and_huge_messages(mesh, freiburg_scans, params_file) -> None:
    """A peer floods a node with garbage on its activity key (as fast as one
    Python publisher goes) and with 50 MB messages on its samples key while a
    feeder sends real samples paced at 20x the log's clock (some 70 a second):
    every real sample is learned, every garbage message is counted, memory
    stays bounded."""
    from dtem.tools.publish import split_scans

    from dtem import wire as w
    from dtem.mesh.feeder import Feeder

    mod = "laser_left"
    steps = list(split_scans(freiburg_scans[:600], [mod]))
    node = mesh.node(mod, "--params", str(params_file), "--snapshot-every", "0")
    feeder = Feeder(mesh.transport, mesh.name, [mod], sync=False, rate=None)
    feeder.wait_ready(timeout=30)
    feeder.feed(steps[:100])  # warm: the kernels compiled, the map begun
    feeder.close()
    rss0 = _rss_kb(node.pid)
    stop = threading.Event()
    flood = {"garbage": 0, "huge": 0}

    def garbage() -> None:
        pub = mesh.transport.publisher(keys.activity(mesh.name, "evil"))
        while not stop.is_set():
            pub.put(b"\xc1garbage" * 4)
            flood["garbage"] += 1
        pub.close()

    def huge() -> None:
        big = b"\x00" * (50 * 1024 * 1024)
        for _ in range(5):
            mesh.transport.put(keys.samples(mesh.name, mod), big)
            flood["huge"] += 1

    threads = [threading.Thread(target=garbage), threading.Thread(target=huge)]
    for t in threads:
        t.start()
    paced = Feeder(mesh.transport, mesh.name, [mod], sync=False, rate=20.0)
    paced.wait_ready(timeout=30)
    started = time.monotonic()
    paced.feed(steps[100:600])
    fed_in = time.monotonic() - started
    paced.close()
    stop.set()
    for t in threads:
        t.join(60)
    want = {"decode_error": flood["garbage"], "too_large": flood["huge"]}
    deadline = time.monotonic() + 60
    st = None
    while time.monotonic() < deadline:
        replies = [r for r in mesh.transport.get(keys.status(mesh.name, mod), timeout=10) if r.ok]
        if not replies:  # the node still works through the flood's backlog: ask again
            continue
        st = w.decode(replies[0].payload, (w.Status,), max_size=None)
        if (
            st.rejected.get("decode_error", 0) + st.rejected.get("overload", 0)
            >= want["decode_error"]
        ):
            break
    rss1 = _rss_kb(node.pid)
    figures = f"{flood}, 500 samples in {fed_in:.1f} s, RSS {rss0 // 1024} -> {rss1 // 1024} MB"
    assert st is not None, f"the node answered no status request in 60 s: {figures}"
    assert st.samples == 600, figures  # every real sample learned
    assert st.rejected.get("decode_error", 0) == want["decode_error"]
    assert st.rejected.get("too_large", 0) == want["too_large"]
    assert flood["garbage"] > 10_000
    assert rss1 - rss0 < 200 * 1024, figures
    assert node.poll() is None
