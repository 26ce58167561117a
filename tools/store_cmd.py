"""``dtem store``: the embedded Zenoh storage of maps, persisted in SQLite."""

from __future__ import annotations

import argparse
import signal
import threading
from typing import Any

__all__ = ["register", "run"]


def register(subparsers: Any) -> None:
    from dtem.mesh.session import add_zenoh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "store",
        help="keep the mesh's map snapshots (dtem/M/maps/**) in SQLite",
        description="A Zenoh storage of dtem/M/maps/**: answers gets with the newest "
        "snapshot of each key (?version=N for an older one, ?versions to list them). "
        "Its status (puts stored, puts failed by reason such as disk_full, the last "
        "error) answers on dtem/M/@stores/ZID/status.",
    )
    p.add_argument("--mesh", required=True, help="mesh name")
    p.add_argument("--db", required=True, metavar="PATH", help="SQLite database file")
    p.add_argument(
        "--keep", type=int, default=5, metavar="N", help="versions kept per key (default 5)"
    )
    p.add_argument(
        "--max-mb",
        type=float,
        default=None,
        metavar="MB",
        help="cap the database at this size (SQLite max_page_count): a put past it is "
        "refused whole, logged and counted as disk_full, as on a full disk (default no cap)",
    )
    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dtem.mesh.session import open_session, options_from_args
    from dtem.mesh.store import MapStore
    from dtem.mesh.transport import ZenohTransport

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    from dtem.tools.node_cmd import endpoints

    options = options_from_args(args)
    held = _held(args.db)  # before the store creates the file
    transport = ZenohTransport(open_session(options))
    try:
        max_bytes = None if args.max_mb is None else int(args.max_mb * 1024 * 1024)
        store = MapStore(transport, args.db, mesh=args.mesh, keep=args.keep, max_bytes=max_bytes)
        store.start()
        print(
            f"dtem store: mesh {args.mesh}, {endpoints(options)}, zid {transport.zid}; "
            f"{args.db}: {held}",
            flush=True,
        )
        stop.wait()
        store.stop()
        st = store.status()
        failed = sum(st.failed.values())
        not_stored = f", {failed} not stored {st.failed}" if failed else ""
        print(
            f"dtem store: stopped; {st.puts} snapshot(s) stored this run{not_stored}, "
            f"{args.db}: {_held(args.db)}",
            flush=True,
        )
    finally:
        transport.close()
    return 0


def _held(db: str) -> str:
    """What the database holds: maps and their newest versions, or "new database"."""
    import sqlite3
    from pathlib import Path

    if not Path(db).is_file():
        return "new database"
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = con.execute(
            "SELECT key, MAX(version) FROM maps GROUP BY key ORDER BY key"
        ).fetchall()
    except sqlite3.Error:
        return "new database"
    finally:
        con.close()
    if not rows:
        return "no maps yet"
    return f"{len(rows)} map(s): " + ", ".join(f"{k} v{v}" for k, v in rows)


def main(argv: list[str] | None = None) -> int:
    """``python -m dtem.tools.store_cmd ARGS``: the command without the CLI tree."""
    from dtem.tools.node_cmd import standalone

    # mypy cannot follow the editable dtem.tools mapping: the import is Any to it
    return int(standalone(register, "store", argv))


if __name__ == "__main__":
    raise SystemExit(main())
