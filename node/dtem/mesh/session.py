"""Opening a Zenoh session for a mesh: one helper shared by every command.

The flags (``--config --connect --listen --mode --cfg``) follow zenoh-python's
examples (``examples/common/common.py``). Zenoh's own settings stay in Zenoh's
JSON5 (``router_config/``); without ``--config`` the embedded peer config
:data:`EMBEDDED_PEER_JSON5` (a copy of ``router_config/peer.json5``) is used.
When endpoints are given, multicast scouting is turned off, so a mesh is wired
only as asked.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from dtem.core.errors import DtemError

__all__ = [
    "EMBEDDED_PEER_JSON5",
    "SessionError",
    "ZenohOptions",
    "add_zenoh_args",
    "config_json",
    "loopback_options",
    "make_config",
    "open_session",
    "options_from_args",
]

EMBEDDED_PEER_JSON5 = """\
// The embedded default of every dtem command that joins a mesh (dtem node,
// dtem store, dtem replay --publish): a Zenoh peer that finds the others by
// multicast scouting on the LAN. Giving --connect or --listen turns multicast
// scouting off, so a mesh can be wired explicitly. The same text is built into
// dtem.mesh.session (EMBEDDED_PEER_JSON5); a test keeps the two equal.
{
  mode: "peer",
  scouting: {
    multicast: { enabled: true },
    gossip: { enabled: true },
  },
  // a lost peer is declared gone after this long without keep-alives (a killed
  // process on a live host closes its links at once and is noticed sooner)
  transport: { link: { tx: { lease: 3000, keep_alive: 4 } } },
}
"""


class SessionError(DtemError):
    """A Zenoh configuration is invalid or a session cannot be opened."""


@dataclass(frozen=True)
class ZenohOptions:
    """What the shared flags say."""

    config: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str | None = None
    cfg: tuple[str, ...] = field(default=())
    """``KEY:VALUE`` pairs, VALUE in JSON5, inserted last."""


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """Add the shared Zenoh flags to ``parser``."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--config", metavar="FILE.json5", help="Zenoh config (default: embedded peer)")
    g.add_argument(
        "--connect",
        "-e",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--listen",
        "-l",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint to listen on (repeatable)",
    )
    g.add_argument("--mode", "-m", choices=("peer", "client", "router"), help="Zenoh mode")
    g.add_argument(
        "--cfg",
        metavar="KEY:VALUE",
        action="append",
        default=[],
        help="a Zenoh config value in JSON5, e.g. 'scouting/multicast/enabled:false'",
    )


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    return ZenohOptions(
        config=args.config,
        connect=tuple(args.connect or ()),
        listen=tuple(args.listen or ()),
        mode=args.mode,
        cfg=tuple(args.cfg or ()),
    )


def make_config(opts: ZenohOptions | None = None) -> zenoh.Config:
    """The :class:`zenoh.Config` the options describe."""
    o = opts or ZenohOptions()
    try:
        if o.config:
            if not Path(o.config).is_file():
                raise SessionError(f"Zenoh config {o.config}: no such file")
            conf = zenoh.Config.from_file(o.config)
        else:
            conf = zenoh.Config.from_json5(EMBEDDED_PEER_JSON5)
        if o.mode:
            conf.insert_json5("mode", json.dumps(o.mode))
        if o.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(o.connect)))
        if o.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(o.listen)))
        if o.connect or o.listen:
            conf.insert_json5("scouting/multicast/enabled", "false")
        for kv in o.cfg:
            key, sep, value = kv.partition(":")
            if not sep:
                raise SessionError(f"--cfg {kv!r}: expected KEY:VALUE")
            conf.insert_json5(key, value)
    except zenoh.ZError as exc:
        raise SessionError(f"invalid Zenoh config: {exc}") from exc
    return conf


def open_session(opts: ZenohOptions | None = None) -> zenoh.Session:
    """Open a Zenoh session; raise :class:`SessionError` when it cannot be opened."""
    conf = make_config(opts)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise SessionError(f"cannot open a Zenoh session: {exc}") from exc


def loopback_options(port: int, *, listen: bool = False, extra: Sequence[str] = ()) -> ZenohOptions:
    """Options for a loopback mesh around ``tcp/127.0.0.1:port`` (tests, benchmarks)."""
    ep = f"tcp/127.0.0.1:{port}"
    return ZenohOptions(
        listen=(ep,) if listen else (), connect=() if listen else (ep,), cfg=tuple(extra)
    )


def config_json(conf: zenoh.Config, key: str) -> Any:
    """A value of ``conf`` as plain Python (for the effective-config dump)."""
    return json.loads(conf.get_json(key))
