"""What the mesh tools (``landmark``, ``locate``, ``map``, ``dashboard``) share:
a typed error, opening a transport from the shared Zenoh flags, and waiting for
a queryable or a subscriber before talking to it (never a sleep)."""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any

from dtem.core.errors import DtemError

__all__ = ["ToolError", "add_mesh_args", "open_transport", "wait_subscriber"]


class ToolError(DtemError):
    """A tool cannot do what it was asked (no node, no storage, bad argument)."""


def add_mesh_args(p: argparse.ArgumentParser, *, timeout: float = 5.0) -> None:
    """``--mesh``, ``--timeout`` and the shared Zenoh flags."""
    from dtem.mesh.session import add_zenoh_args

    p.add_argument("--mesh", required=True, help="mesh name")
    p.add_argument(
        "--timeout",
        type=float,
        default=timeout,
        metavar="S",
        help=f"how long to wait for the mesh to answer (default {timeout:g})",
    )
    add_zenoh_args(p)


def open_transport(args: argparse.Namespace) -> Any:
    """A :class:`dtem.mesh.transport.ZenohTransport` on the flags in ``args``."""
    from dtem.mesh import keys
    from dtem.mesh.session import open_session, options_from_args
    from dtem.mesh.transport import ZenohTransport

    keys.check_name(args.mesh, "mesh")
    return ZenohTransport(open_session(options_from_args(args)))


def wait_subscriber(session: Any, key: str, timeout: float) -> Any:
    """A publisher on ``key`` once a subscriber matches it, or None after ``timeout``
    (the publisher is undeclared then)."""
    import zenoh

    pub: Any = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    found = threading.Event()

    def on_status(st: Any) -> None:
        if st.matching:
            found.set()

    listener: Any = pub.declare_matching_listener(on_status)
    try:
        ok = bool(getattr(pub.matching_status, "matching", False)) or found.wait(timeout)
    finally:
        listener.undeclare()
    if not ok:
        pub.undeclare()
        return None
    return pub


SETTLE = 0.3
"""Seconds without a new token after which :func:`live_nodes` takes the mesh
as known: a peer's declarations can come a moment after another's."""


def live_nodes(transport: Any, mesh: str, timeout: float) -> dict[str, set[str]]:
    """Modality -> Zenoh ids of the live nodes of ``mesh`` (their liveliness tokens).

    A session that has just opened learns the mesh's declarations a moment later:
    this waits (up to ``timeout``) for the first token, asks for all of them,
    and keeps watching until no new one has come for :data:`SETTLE` seconds.
    The watch's tokens count as well as the query's replies: either was seen to
    come back without some live node (under zenohd, and in a mesh of peers,
    where which peers a new session reaches first varies).
    """
    from dtem.mesh import keys

    seen, changed = threading.Event(), threading.Event()
    alive_keys: dict[str, bool] = {}  # set from Zenoh's thread, read after

    def on_token(key: str, alive: bool) -> None:
        alive_keys[key] = alive
        seen.set()
        changed.set()

    handle = transport.watch(keys.nodes_all(mesh), on_token)
    try:
        if not seen.wait(timeout):
            return {}
        session: Any = transport.session
        found = [
            str(r.ok.key_expr)
            for r in session.liveliness().get(keys.nodes_all(mesh), timeout=timeout)
            if r.ok is not None
        ]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            changed.clear()
            if not changed.wait(SETTLE):
                break
    finally:
        handle.close()
    out: dict[str, set[str]] = {}
    for key in [*found, *(k for k, alive in list(alive_keys.items()) if alive)]:
        node = keys.node_of(key)
        if node is not None:
            out.setdefault(node[0], set()).add(node[1])
    return out
