"""Faults with real processes over real Zenoh (issue 15): the store killed
with SIGKILL in the middle of a burst of snapshot puts."""

from __future__ import annotations

import hashlib
import signal
import sqlite3
import threading
import time

import msgpack
import pytest

from dtem.mesh import keys

pytestmark = [pytest.mark.mesh, pytest.mark.timeout(240)]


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
    key = keys.maps(mesh.name, "chaos")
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
