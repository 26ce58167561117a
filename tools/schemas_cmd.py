"""``dtem schemas``: write (or check) the JSON Schemas of the wire messages."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["register", "run"]


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "schemas",
        help="generate the JSON Schemas of the wire messages into schemas/",
    )
    p.add_argument("--out", default="schemas", metavar="DIR", help="directory (default schemas)")
    p.add_argument("--check", action="store_true", help="only report drift (exit 1 if any)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dtem.wire import check_json_schemas, write_json_schemas

    if args.check:
        drift = check_json_schemas(args.out)
        for name in drift:
            print(f"{args.out}/{name} differs from dtem.wire", file=sys.stderr)
        return 1 if drift else 0
    for path in write_json_schemas(args.out):
        print(path)
    return 0
