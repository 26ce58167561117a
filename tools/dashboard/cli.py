"""``dtem dashboard``: its parser, and a mesh watched until stopped or for a duration."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import Any

from .app import Dashboard
from .rerun_log import recording
from .viewer import start_viewer

__all__ = [
    "register",
]


def register(subparsers: Any) -> None:
    from dtem.tools import dashboard  # its docstring, the entities logged, is the description

    from dtem.mesh.session import add_zenoh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "dashboard",
        help="watch a mesh in Rerun (maps, activity, trajectory, landmarks)",
        description=dashboard.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--mesh", required=True, help="mesh name")
    p.add_argument("--save", metavar="FILE.rrd", help="write the recording here")
    p.add_argument("--serve", action="store_true", help="web viewer on 127.0.0.1")
    p.add_argument("--spawn", action="store_true", help="native viewer")
    p.add_argument(
        "--modalities", metavar="MOD,...", help="modalities to lay out at once (others: as seen)"
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument(
        "--graph-every", type=float, default=2.0, metavar="S", help="map fetch period (2)"
    )
    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import signal

    from dtem.tools.meshtool import ToolError, open_transport

    if not (args.save or args.serve or args.spawn):
        raise ToolError("nowhere to show it: give --save FILE.rrd, --serve or --spawn")
    if args.save and not Path(args.save).resolve().parent.is_dir():
        raise ToolError(f"--save {args.save}: no such directory")
    viewer = None
    url = None
    if args.serve or args.spawn:
        viewer, url, page = start_viewer(web=args.serve)
        print(page or f"native viewer on {url}", file=sys.stderr)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    mods = [m for m in (args.modalities or "").split(",") if m]
    try:
        tp = open_transport(args)
        try:
            rec = recording(args.mesh, save=args.save, grpc_url=url, modalities=mods)
            dash = Dashboard(tp, args.mesh, rec, modalities=mods, graph_every=args.graph_every)
            dash.start()
            stop.wait(args.duration)
            dash.stop()
            rec.disconnect()
            bad = sum(dash.bad.values())
            print(
                f"dashboard: {dash.messages} messages, {dash.lists} activity lists, "
                f"{dash.landmarks} landmarks, {bad} bad messages skipped, {dash.errors} errors",
                file=sys.stderr,
            )
        finally:
            tp.close()
    finally:
        if viewer is not None and args.serve:
            viewer.terminate()
            viewer.wait(10)
    return 0
