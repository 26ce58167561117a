"""The embedded storage: ``dtem/<m>/maps/**`` kept in SQLite.

A subscriber and a queryable on the maps keys, both only enqueueing; one
writer thread owns the database (WAL journal, ``synchronous=FULL``, one
transaction per put) and answers queries in the order things arrived. It keeps
the last ``keep`` versions of each key and answers a get with the newest, or
with an older one by selector parameter:

- ``?version=N``: version ``N`` (numbered from 1 per key); ``N <= 0`` counts
  back from the newest (``0`` newest, ``-1`` the one before);
- ``?versions``: a msgpack list of ``{version, created, size}``, newest first;
- ``?meta``: a msgpack map ``{key, version, created, size}`` of the newest,
  where ``created`` is read from a snapshot header (nodes use it to confirm
  their final snapshot).

A put the database cannot take (disk full, or past ``max_bytes``; an I/O
error) is rolled back whole, logged and counted by reason; the versions
before it stay as they were and gets keep being answered. The store's status
(:class:`dtem.wire.StoreStatus`, counts of puts stored and failed, the last
error) answers on ``dtem/<m>/@stores/<zid>/status`` from Zenoh's thread, so
it answers even while the writer is behind a burst.

Nothing here is specific to dtem's payloads except ``?meta``; deployments use
zenohd's storage manager instead, and nodes do not depend on which answers.
"""

from __future__ import annotations

import logging
import queue
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from dtem import wire as w
from dtem.core.errors import DtemError

from . import keys
from .transport import Closeable, Incoming, IncomingQuery, Transport

__all__ = ["MapStore", "StoreError"]

log = logging.getLogger("dtem.mesh.store")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS maps (
    key TEXT NOT NULL,
    version INTEGER NOT NULL,
    created REAL NOT NULL,
    stored REAL NOT NULL,
    payload BLOB NOT NULL,
    PRIMARY KEY (key, version)
);
"""


class StoreError(DtemError):
    """The database cannot be opened or is not a dtem store."""


@dataclass(frozen=True)
class _Stop:
    pass


def _created(payload: bytes) -> float | None:
    """The snapshot header's ``created`` field, if ``payload`` is a dtem snapshot."""
    try:
        doc = msgpack.unpackb(payload, raw=False)
        c = doc["header"]["created"]
        return float(c) if isinstance(c, int | float) else None
    except Exception:  # any payload may be stored
        return None


class MapStore:
    """A Zenoh storage of ``dtem/<mesh>/maps/**`` (or ``dtem/**/maps/**`` with
    ``mesh=None``) persisted to SQLite at ``db``."""

    def __init__(
        self,
        transport: Transport,
        db: str | Path,
        *,
        mesh: str | None,
        keep: int = 5,
        max_bytes: int | None = None,
    ) -> None:
        if keep < 1:
            raise StoreError(f"keep must be at least 1, got {keep}")
        if max_bytes is not None and max_bytes < 1:
            raise StoreError(f"max_bytes must be positive, got {max_bytes}")
        self.tp = transport
        self.mesh = mesh
        self.keep = keep
        self.key_expr = keys.stored_maps_all(mesh) if mesh is not None else "dtem/*/maps/**"
        self.path = Path(db)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
            if max_bytes is not None:
                # per connection, not kept in the file: a database that holds
                # more already keeps what it has and takes no more
                (page,) = self._db.execute("PRAGMA page_size").fetchone()
                self._db.execute(f"PRAGMA max_page_count = {max(1, max_bytes // int(page))}")
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: {exc}") from exc
        self.max_bytes = max_bytes
        self._q: queue.SimpleQueue[Incoming | IncomingQuery | _Stop] = queue.SimpleQueue()
        self._handles: list[Closeable] = []
        self._thread: threading.Thread | None = None
        self._started = time.monotonic()
        self._lock = threading.Lock()  # the counters, read from Zenoh's thread
        self.puts = 0
        self.queries = 0
        self.failed: dict[str, int] = {}
        self.last_error: str | None = None
        self.last_error_at: float | None = None

    # ------------------------------------------------------------- lifecycle
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="dtem-store", daemon=True)
        self._thread.start()
        self._handles.append(self.tp.subscribe(self.key_expr, self._q.put))
        self._handles.append(self.tp.serve(self.key_expr, self._q.put, complete=True))
        token_mesh = self.mesh if self.mesh is not None else "_"
        self._handles.append(self.tp.token(keys.store_token(token_mesh, self.tp.zid)))
        self._status_key = keys.store_status(token_mesh, self.tp.zid)
        self._handles.append(self.tp.serve(self._status_key, self._on_status))
        log.info("store of %s in %s", self.key_expr, self.path)

    def stop(self) -> None:
        for h in reversed(self._handles):
            h.close()
        self._handles.clear()
        if self._thread is not None:
            self._q.put(_Stop())
            self._thread.join(30)
            self._thread = None
        self._db.close()

    # ------------------------------------------------------------- the writer thread
    def _loop(self) -> None:
        while True:
            item = self._q.get()
            if isinstance(item, _Stop):
                return
            try:
                if isinstance(item, Incoming):
                    self._on_sample(item)
                else:
                    self._on_query(item)
                    with self._lock:
                        self.queries += 1
            except sqlite3.Error as exc:  # the transaction was rolled back whole
                self._failed(item, exc, _reason(exc))
            except Exception as exc:  # keep serving
                log.exception("store failed on an input")
                self._failed(item, exc, "error")

    def _failed(self, item: Incoming | IncomingQuery, exc: Exception, reason: str) -> None:
        if not isinstance(item, Incoming):
            log.error("get %s not answered (%s): %s", item.key, reason, exc)
            return
        what = f"{'delete' if item.delete else 'put'} {item.key} ({len(item.payload)} bytes)"
        log.error("%s not stored (%s): %s", what, reason, exc)
        with self._lock:
            self.failed[reason] = self.failed.get(reason, 0) + 1
            self.last_error = f"{what}: {reason}: {exc}"
            self.last_error_at = time.time()

    def status(self) -> w.StoreStatus:
        with self._lock:
            return w.StoreStatus(
                mesh=self.mesh,
                zid=self.tp.zid,
                db=str(self.path),
                uptime=time.monotonic() - self._started,
                keep=self.keep,
                max_bytes=self.max_bytes,
                puts=self.puts,
                failed=dict(self.failed),
                last_error=self.last_error,
                last_error_at=self.last_error_at,
                queries=self.queries,
                queued=self._q.qsize(),
            )

    def _on_status(self, q: IncomingQuery) -> None:
        try:
            q.reply(self._status_key, w.encode(self.status()))
        finally:
            q.finish()

    def _on_sample(self, s: Incoming) -> None:
        with self._db:  # one transaction
            self._db.execute("BEGIN IMMEDIATE")
            if s.delete:
                self._db.execute("DELETE FROM maps WHERE key = ?", (s.key,))
                return
            (last,) = self._db.execute(
                "SELECT COALESCE(MAX(version), 0) FROM maps WHERE key = ?", (s.key,)
            ).fetchone()
            now = time.time()
            created = _created(s.payload)
            # the oldest version goes first, so that the new one may take its
            # pages; a put that fails still rolls both back
            self._db.execute(
                "DELETE FROM maps WHERE key = ? AND version <= ?", (s.key, last + 1 - self.keep)
            )
            self._db.execute(
                "INSERT INTO maps (key, version, created, stored, payload) VALUES (?, ?, ?, ?, ?)",
                (s.key, last + 1, created if created is not None else now, now, s.payload),
            )
        with self._lock:
            self.puts += 1
        log.debug("stored %s version %d (%d bytes)", s.key, last + 1, len(s.payload))

    def _keys_matching(self, key_expr: str) -> list[str]:
        ke = zenoh.KeyExpr(key_expr)
        rows = self._db.execute("SELECT DISTINCT key FROM maps ORDER BY key").fetchall()
        return [k for (k,) in rows if ke.intersects(zenoh.KeyExpr(k))]

    def _on_query(self, q: IncomingQuery) -> None:
        try:
            params = q.params
            for key in self._keys_matching(q.key):
                rows = self._db.execute(
                    "SELECT version, created, length(payload) FROM maps WHERE key = ? "
                    "ORDER BY version DESC",
                    (key,),
                ).fetchall()
                if not rows:
                    continue
                if "versions" in params:
                    listing = [{"version": v, "created": c, "size": n} for v, c, n in rows]
                    q.reply(key, msgpack.packb(listing))
                    continue
                if "meta" in params:
                    v, c, n = rows[0]
                    q.reply(key, msgpack.packb({"key": key, "version": v, "created": c, "size": n}))
                    continue
                version = self._pick(rows, params.get("version"))
                if version is None:
                    continue
                (payload,) = self._db.execute(
                    "SELECT payload FROM maps WHERE key = ? AND version = ?", (key, version)
                ).fetchone()
                q.reply(key, bytes(payload))
        except ValueError as exc:
            q.reply_err(str(exc).encode())
        finally:
            q.finish()

    @staticmethod
    def _pick(rows: list[Any], wanted: str | None) -> int | None:
        versions = [int(r[0]) for r in rows]  # newest first
        if wanted is None or wanted == "":
            return versions[0]
        try:
            n = int(wanted)
        except ValueError:
            raise ValueError(f"version={wanted!r}: not an integer") from None
        if n <= 0:
            return versions[-n] if -n < len(versions) else None
        return n if n in versions else None


def _reason(exc: sqlite3.Error) -> str:
    """A status reason for a failed write: ``disk_full`` (SQLITE_FULL: the disk,
    or ``max_page_count``), ``io_error``, ``busy``, or ``sqlite_error``."""
    name = str(getattr(exc, "sqlite_errorname", ""))
    if name == "SQLITE_FULL":
        return "disk_full"
    if name.startswith("SQLITE_IOERR"):
        return "io_error"
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")):
        return "busy"
    return "sqlite_error"
