"""The ``dtem`` command: one argparse tree, one sub-command per tool module.

Each module named in ``COMMANDS`` exposes ``register(subparsers)``, which adds
its parser and sets ``func`` to a callable ``(args) -> int``. Modules import
their heavy dependencies (numba, pydantic, rerun, rosbags, the learner, the
node) inside that callable, so no ``--help`` imports them
(tests/test_cli.py checks it; tools/bench/cli.py times it). Library code
raises typed exceptions; only this module turns them into one line on stderr
and an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from dtem import __version__
from dtem.core.errors import DtemError

COMMANDS: tuple[str, ...] = (
    "dtem.tools.replay",
    "dtem.tools.params_cmd",
    "dtem.tools.node_cmd",
    "dtem.tools.store_cmd",
    "dtem.tools.schemas_cmd",
    "dtem.tools.evaluate",
    "dtem.tools.landmark",
    "dtem.tools.locate",
    "dtem.tools.maps",
    "dtem.tools.dashboard",
    "dtem.tools.demo",
    "dtem.tools.sim",
    "dtem.tools.experiments",
    "dtem.tools.ros2",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dtem",
        description="Distributed Temporal Event Mapping: learn topological maps of a "
        "robot's world in sensor space, localise in them, fuse modalities over Zenoh.",
    )
    parser.add_argument("--version", action="version", version=f"dtem {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    try:
        return int(args.func(args))
    except DtemError as exc:
        print(f"dtem {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dtem {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
