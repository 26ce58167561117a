"""``dtem experiment``: the evaluation of the thesis (chapter 5), rebuilt and extended.

Each experiment is a module with ``NAME``, ``TITLE`` and
``run(full=False, out=None, *, backend=None) -> dict``; the result is printed
as JSON and its plots are written to ``--out``. Results are deterministic
(seeded simulation, fixed logs); only wall-clock figures (``wall_s``,
``events_per_s``) vary between runs. ``docs/experiments.md`` discusses them.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["EXPERIMENTS", "get", "register"]

#: experiment name -> (module, title), in the order of the issue
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "noise": ("e1_noise", "clean vs noisy input in simulation (thesis 5.2.1)"),
    "fusion-sim": ("e2_fusion", "one vs two vs three modalities in an aliased world (5.2.2)"),
    "laser": ("e3_laser", "one laser on the real CARMEN logs (5.5.1)"),
    "lasers-sonar": (
        "e4_lasers_sonar",
        "two internal lasers + a derived sonar ring; 24 sonars (5.5.2)",
    ),
    "landmarks": ("e5_landmarks", "laser + manual landmarks, naming them again (5.5.4, 5.5.5)"),
    "beyond": ("e6_beyond", "kidnap, speed and time warp, anticipation, long run"),
}


def get(name: str) -> Any:
    """The module of experiment ``name``."""
    return importlib.import_module(f"dtem.tools.experiments.{EXPERIMENTS[name][0]}")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "experiment",
        help="run one of the experiments (JSON on stdout, plots to --out)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("name", nargs="?", choices=sorted(EXPERIMENTS), metavar="NAME",
                   help=f"one of {', '.join(EXPERIMENTS)}")  # fmt: skip
    p.add_argument("--list", action="store_true", help="name the experiments and exit")
    p.add_argument("--full", action="store_true", help="the long version (longer runs, more logs)")
    p.add_argument("--out", default="experiments-out", metavar="DIR",
                   help="directory for the plots (default experiments-out)")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.list or not args.name:
        for name, (_, title) in EXPERIMENTS.items():
            print(f"{name:<14} {title}")
        return 0
    from .common import round_floats

    t0 = time.perf_counter()
    result = get(args.name).run(full=args.full, out=Path(args.out))
    result = {"experiment": args.name, "full": args.full, **result,
              "wall_s": round(time.perf_counter() - t0, 1)}  # fmt: skip
    json.dump(round_floats(result), sys.stdout, indent=1)
    print()
    return 0
