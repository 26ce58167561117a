"""``dtem node``: one modality's mapper on a mesh (see docs/architecture.md)."""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from typing import Any

__all__ = ["register", "run"]

log = logging.getLogger("dtem.node")


def register(subparsers: Any) -> None:
    from dtem.mesh.session import add_zenoh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "node",
        help="run a mapper node of one modality on a mesh",
        description="Map one modality: subscribe to dtem/M/MOD/samples, publish events, "
        "activity lists and predictions, fuse the other modalities' activity lists, "
        "answer dtem/M/MOD/map and /status, put snapshots to dtem/M/maps/MOD.",
    )
    p.add_argument("--mesh", required=True, help="mesh name (a deployment)")
    p.add_argument("--modality", required=True, help="modality name, e.g. laser_left")
    p.add_argument("--params", metavar="FILE", help="learner parameters (JSON)")
    p.add_argument("--no-restore", action="store_true", help="start a new map")
    p.add_argument(
        "--snapshot-every",
        type=float,
        default=60.0,
        metavar="S",
        help="seconds between periodic snapshots, 0 for none (default 60)",
    )
    p.add_argument(
        "--clock",
        choices=("source", "receipt"),
        default="source",
        help="time of remote activity lists: the sender's (default) or receipt",
    )
    p.add_argument(
        "--restore-timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="how long to wait for a storage at start (default 2)",
    )
    p.add_argument(
        "--sync-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="how long a lock-step sample waits for its activity lists (default 10)",
    )
    p.add_argument("--reference", action="store_true", help="use the slow reference learner")
    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from dtem.core import Params
    from dtem.mesh import keys
    from dtem.mesh.node import LearnerLike, MapperNode, NodeConfig
    from dtem.mesh.session import open_session, options_from_args
    from dtem.mesh.transport import ZenohTransport

    # the learner thread and Zenoh's callback thread hand the GIL back and forth
    # per sample; the default 5 ms switch interval would dominate the latency
    sys.setswitchinterval(0.0005)
    params = Params.from_file(args.params) if args.params else None
    cfg = NodeConfig(
        mesh=args.mesh,
        modality=args.modality,
        clock=args.clock,
        restore=not args.no_restore,
        snapshot_every=args.snapshot_every or None,
        restore_timeout=args.restore_timeout,
        sync_timeout=args.sync_timeout,
    )
    factory = loader = None
    if args.reference:
        from dtem.core.reference import ReferenceLearner

        def factory(p: Any, m: str) -> LearnerLike:
            return ReferenceLearner(p, modality=m)

        def loader(data: bytes) -> LearnerLike:
            return ReferenceLearner.from_bytes(data)

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    options = options_from_args(args)
    transport = ZenohTransport(open_session(options))
    try:
        node = MapperNode(
            transport, cfg, params=params, learner_factory=factory, learner_loader=loader
        )
        node.start()
        print(
            f"dtem node: mesh {args.mesh}, modality {args.modality}, {endpoints(options)}, "
            f"zid {transport.zid}; " + _map_line(node, start=True),
            flush=True,
        )
        while not stop.wait(0.5):
            if not node.running:
                log.error("the learner thread ended")
                return 1
        log.info("stopping: final snapshot")
        node.stop()
        version = stored_version(transport, keys.stored_map(args.mesh, args.modality))
        where = "no storage confirmed it" if version is None else f"stored as version {version}"
        print(
            f"dtem node: stopped; final snapshot written ({_map_line(node, start=False)}), {where}",
            flush=True,
        )
    finally:
        transport.close()
    return 0


def _map_line(node: Any, *, start: bool) -> str:
    st = node.learner.stats()
    counts = f"{st['receptors']} receptors, {st['edges']} edges, {node.samples} samples"
    if not start:
        return counts
    return f"restored map: {counts}" if node.restored else "new map"


def endpoints(options: Any) -> str:
    """Where a session listens and connects, as the flags say, for a start line."""
    parts = []
    if options.config:
        parts.append(f"config {options.config}")
    if options.listen:
        parts.append("listen " + " ".join(options.listen))
    if options.connect:
        parts.append("connect " + " ".join(options.connect))
    return ", ".join(parts) or "embedded peer (default endpoints)"


def stored_version(transport: Any, key: str, timeout: float = 2.0) -> int | None:
    """The newest version a storage holds of ``key`` (``?meta``), or None."""
    import msgpack

    for r in transport.get(f"{key}?meta=1", timeout=timeout):
        if not r.ok:
            continue
        try:
            meta = msgpack.unpackb(r.payload)
        except Exception:  # zenohd's storage answers with the snapshot itself
            continue
        if isinstance(meta, dict) and isinstance(meta.get("version"), int):
            return int(meta["version"])
    return None


def main(argv: list[str] | None = None) -> int:
    """``python -m dtem.tools.node_cmd ARGS``: the command without the CLI tree."""
    return standalone(register, "node", argv)


def standalone(reg: Any, name: str, argv: list[str] | None) -> int:
    import sys

    from dtem.core.errors import DtemError

    parser = argparse.ArgumentParser(prog="dtem")
    parser.add_argument("-v", "--verbose", action="count", default=0)
    reg(parser.add_subparsers(dest="command", required=True))
    rest = list(sys.argv[1:] if argv is None else argv)
    verbose = [a for a in rest if a in ("-v", "-vv", "--verbose")]
    args = parser.parse_args([*verbose, name, *(a for a in rest if a not in verbose)])
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    try:
        return int(args.func(args))
    except DtemError as exc:
        print(f"dtem {name}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
