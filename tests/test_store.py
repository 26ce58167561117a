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
