"""``dtem sim``: its parser, and a drive written, published to a mesh, summarised."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from .config import SimConfig
from .run import simulate
from .world import WorldError, builtin_worlds

__all__ = [
    "register",
]


def register(sub: Any) -> None:
    from dtem.tools import sim  # its docstring, the world format, is the description

    p = sub.add_parser(
        "sim",
        help="simulate a robot in a 2D world (laser, sonar, odometry, landmarks)",
        description=sim.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--world",
        default="office",
        metavar="NAME|FILE",
        help="a built-in world (office, aliased, loop) or a world file (default office)",
    )
    p.add_argument("--list-worlds", action="store_true", help="name the built-in worlds")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration", type=float, default=600.0, help="seconds (default 600)")
    p.add_argument("--rate", type=float, default=4.0, help="samples per second (default 4)")
    p.add_argument("--laser-noise", type=float, default=0.01, metavar="M", help="range σ, m")
    p.add_argument("--laser-dropout", type=float, default=0.0, metavar="P", help="per beam")
    p.add_argument("--out", metavar="FILE.npz", help="write the run's arrays")
    p.add_argument(
        "--sim-modalities",
        default="laser,sonar,odometry",
        metavar="SPEC,...",
        help="modalities to feed: laser, laser_left, laser_right, NAME=START:STOP, sonar, "
        "odometry, landmarks (default laser,sonar,odometry)",
    )
    p.add_argument(
        "--publish", action="store_true", help="publish the steps to a mesh (lock-step feeder)"
    )
    g = p.add_argument_group("publishing to a mesh (--publish)")
    g.add_argument("--mesh", help="mesh name to publish to")
    g.add_argument(
        "--rate-factor",
        type=float,
        default=None,
        metavar="R",
        help="pace at R times the simulated clock (default: as fast as the mesh takes it)",
    )
    g.add_argument("--no-sync", action="store_true", help="windowed instead of lock-step")
    from dtem.mesh.session import add_zenoh_args

    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.list_worlds:
        for name in builtin_worlds():
            print(name)
        return 0
    cfg = SimConfig(
        duration=args.duration,
        rate=args.rate,
        laser_noise=args.laser_noise,
        laser_dropout=args.laser_dropout,
    )
    sim = simulate(args.world, cfg, seed=args.seed)
    mods = [m for m in args.sim_modalities.split(",") if m]
    if args.out:
        sim.save(args.out)
    if args.publish:
        if not args.mesh:
            raise WorldError("--publish needs --mesh")
        from tqdm import tqdm

        from dtem.mesh.feeder import Feeder
        from dtem.mesh.session import open_session, options_from_args
        from dtem.mesh.transport import ZenohTransport

        names = [m.partition("=")[0] for m in mods]
        tp = ZenohTransport(open_session(options_from_args(args)))
        try:
            feeder = Feeder(tp, args.mesh, names, sync=not args.no_sync, rate=args.rate_factor)
            try:
                feeder.wait_ready()
                with tqdm(total=len(sim), unit="step", file=sys.stderr, desc=args.mesh) as bar:
                    feeder.feed(sim.steps(mods), progress=bar.update)
            finally:
                feeder.close()
        finally:
            tp.close()
    dist = float(np.hypot(*np.diff(sim.poses[:, :2], axis=0).T).sum())
    print(
        json.dumps(
            {
                "world": sim.world.name,
                "seed": sim.seed,
                "steps": len(sim),
                "duration_s": float(sim.t[-1]) if len(sim) else 0.0,
                "path_m": round(dist, 1),
                "landmark_inputs": int((sim.landmarks >= 0).sum()),
                "out": args.out,
                "published": bool(args.publish),
            }
        )
    )
    return 0
