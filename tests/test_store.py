"""The embedded SQLite storage, in process (the Zenoh path is in test_mesh_zenoh)."""

from __future__ import annotations

import sqlite3

import msgpack
import pytest

from dtem.mesh.store import MapStore, StoreError
from dtem.mesh.transport import MemoryBus


def _store(tmp_path, bus, keep=3):
    s = MapStore(bus.transport(), tmp_path / "maps.db", mesh="m", keep=keep)
    s.start()
    return s


def _get(tp, sel):
    return [(r.key, r.payload) for r in tp.get(sel, timeout=5) if r.ok]


def _put_and_wait(tp, store, key, payload):
    n = store.puts
    tp.put(key, payload)
    # the writer thread is behind the put; a query is answered after it in order
    assert _get(tp, f"{key}?meta")
    assert store.puts == n + 1


def test_latest_versions_kept_and_selectable(tmp_path):
    bus = MemoryBus()
    store = _store(tmp_path, bus)
    tp = bus.transport()
    for i in range(5):
        _put_and_wait(tp, store, "dtem/m/maps/a", f"a{i}".encode())
    _put_and_wait(tp, store, "dtem/m/maps/b", b"b0")
    assert _get(tp, "dtem/m/maps/a") == [("dtem/m/maps/a", b"a4")]
    assert sorted(_get(tp, "dtem/m/maps/**")) == [
        ("dtem/m/maps/a", b"a4"),
        ("dtem/m/maps/b", b"b0"),
    ]
    listing = msgpack.unpackb(_get(tp, "dtem/m/maps/a?versions")[0][1])
    assert [v["version"] for v in listing] == [5, 4, 3]  # the last 3 kept
    assert _get(tp, "dtem/m/maps/a?version=4") == [("dtem/m/maps/a", b"a3")]
    assert _get(tp, "dtem/m/maps/a?version=-2") == [("dtem/m/maps/a", b"a2")]
    assert _get(tp, "dtem/m/maps/a?version=1") == []  # dropped
    store.stop()


def test_survives_restart(tmp_path):
    bus = MemoryBus()
    store = _store(tmp_path, bus)
    tp = bus.transport()
    _put_and_wait(tp, store, "dtem/m/maps/a", b"x" * 100_000)
    store.stop()
    store = _store(tmp_path, bus)
    assert _get(tp, "dtem/m/maps/a") == [("dtem/m/maps/a", b"x" * 100_000)]
    with sqlite3.connect(tmp_path / "maps.db") as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    store.stop()


def test_bad_selector_is_an_error_reply(tmp_path):
    bus = MemoryBus()
    store = _store(tmp_path, bus)
    tp = bus.transport()
    _put_and_wait(tp, store, "dtem/m/maps/a", b"a")
    replies = tp.get("dtem/m/maps/a?version=x", timeout=5)
    assert replies and not replies[0].ok
    store.stop()


def test_keep_must_be_positive(tmp_path):
    with pytest.raises(StoreError):
        MapStore(MemoryBus().transport(), tmp_path / "x.db", mesh="m", keep=0)


def _status(tp):
    from dtem import wire as w

    (payload,) = [p for _, p in _get(tp, "dtem/m/@stores/*/status")]
    return w.decode(payload, (w.StoreStatus,), max_size=None)


def test_disk_full_puts_are_counted_and_older_versions_kept(tmp_path):
    """A database capped at 1 MB (SQLite max_page_count): puts past the cap
    fail whole, are counted as disk_full, and the versions before stay."""
    bus = MemoryBus()
    s = MapStore(bus.transport(), tmp_path / "maps.db", mesh="m", keep=100, max_bytes=1 << 20)
    s.start()
    tp = bus.transport()
    payloads = [bytes([i]) * 200_000 for i in range(8)]
    for p in payloads:
        tp.put("dtem/m/maps/a", p)
    listing = msgpack.unpackb(_get(tp, "dtem/m/maps/a?versions")[0][1])  # after the puts
    st = _status(tp)
    assert st.puts == len(listing) and 0 < st.puts < 8
    assert st.failed == {"disk_full": 8 - st.puts}
    assert st.last_error is not None and "disk_full" in st.last_error
    assert _get(tp, "dtem/m/maps/a") == [("dtem/m/maps/a", payloads[st.puts - 1])]
    s.stop()
    with sqlite3.connect(tmp_path / "maps.db") as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    db.close()


def test_a_full_database_keeps_taking_puts_that_replace_the_oldest(tmp_path):
    """At ``keep`` versions, a new put frees the oldest version's pages first:
    a database capped near ``keep`` versions keeps storing."""
    bus = MemoryBus()
    s = MapStore(bus.transport(), tmp_path / "maps.db", mesh="m", keep=3, max_bytes=1 << 20)
    s.start()
    tp = bus.transport()
    for i in range(10):
        tp.put("dtem/m/maps/a", bytes([i]) * 300_000)  # 3 fit in 1 MB, 4 do not
    assert _get(tp, "dtem/m/maps/a") == [("dtem/m/maps/a", bytes([9]) * 300_000)]
    assert _status(tp).failed == {}
    s.stop()
