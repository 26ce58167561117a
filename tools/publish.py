"""Publishing a real log to a mesh: ``dtem replay LOG --publish --mesh M``.

:func:`publish_log` splits each scan into the configured modalities and feeds
them through a :class:`dtem.mesh.feeder.Feeder` (lock-step by default, so the
nodes compute exactly :func:`dtem.core.fusion.run_fused`). The ``replay``
command wires :func:`add_publish_args` and :func:`run_publish` into its
``--publish`` mode.

Modality specs (``--modalities``): ``laser`` or ``sonar`` (the whole scan or
ring), ``laser_right``
(the first half of the beams, bearings −90°…0°), ``laser_left`` (the second
half), or ``NAME=START:STOP`` for a beam range. The default is
``laser_left,laser_right``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dtem.core.errors import DtemError
from dtem.core.types import Pose

__all__ = [
    "DEFAULT_MODALITIES",
    "SplitError",
    "add_publish_args",
    "publish_log",
    "run_publish",
    "split_scans",
    "splitter",
]

DEFAULT_MODALITIES = ("laser_left", "laser_right")

Step = tuple[float, dict[str, np.ndarray], Pose | None]


class SplitError(DtemError, ValueError):
    """A modality spec cannot be understood."""


def splitter(spec: str) -> tuple[str, Callable[[np.ndarray], np.ndarray]]:
    """``(name, function of the ranges)`` for one modality spec."""
    name, sep, rng = spec.partition("=")
    if sep:
        a, colon, b = rng.partition(":")
        try:
            lo, hi = int(a or 0), (int(b) if b else None)
        except ValueError:
            raise SplitError(f"modality {spec!r}: expected NAME=START:STOP") from None
        if not colon:
            raise SplitError(f"modality {spec!r}: expected NAME=START:STOP")
        return name, lambda r: r[lo:hi]
    if name in ("laser", "sonar"):
        return name, lambda r: r  # the whole scan / the whole sonar ring
    if name == "laser_right":
        return name, lambda r: r[: r.size // 2]
    if name == "laser_left":
        return name, lambda r: r[r.size // 2 :]
    raise SplitError(f"modality {spec!r}: laser, sonar, laser_left, laser_right or NAME=START:STOP")


def split_scans(
    scans: Iterable[Any], modalities: Sequence[str] = DEFAULT_MODALITIES
) -> Iterator[Step]:
    """``(t, {modality: sample}, pose)`` for each scan (anything with ``t``,
    ``ranges``, ``pose``), float32 samples in C order."""
    parts = [splitter(s) for s in modalities]
    for s in scans:
        r = np.asarray(s.ranges)
        yield (
            float(s.t),
            {name: np.ascontiguousarray(f(r), dtype=np.float32) for name, f in parts},
            s.pose,
        )


def log_steps(
    path: str | Path,
    modalities: Sequence[str] = DEFAULT_MODALITIES,
    *,
    start: int = 0,
    limit: int | None = None,
) -> Iterator[Step]:
    """The steps of a log: scans ``start`` to ``start + limit``, split."""
    from dtem.tools.logs import read_scans

    scans = read_scans(path)
    try:
        stop = None if limit is None else start + limit
        yield from split_scans(itertools.islice(scans, start, stop), modalities)
    finally:
        close = getattr(scans, "close", None)
        if close is not None:  # the reader's file, now, not when collected
            close()


def publish_log(
    path: str | Path,
    mesh: str,
    *,
    transport: Any = None,
    zenoh_options: Any = None,
    modalities: Sequence[str] = DEFAULT_MODALITIES,
    rate: float | None = 1.0,
    sync: bool = True,
    start: int = 0,
    limit: int | None = None,
    storage: bool = False,
    ready_timeout: float = 30.0,
    progress: bool = True,
) -> int:
    """Publish a log to mesh ``mesh``; returns the number of scans published.

    ``transport`` (a :class:`dtem.mesh.transport.Transport`) or ``zenoh_options``
    (a :class:`dtem.mesh.session.ZenohOptions`; a session is opened and closed
    here). ``rate``: a multiple of the log's own time, None as fast as the mesh
    takes it. ``storage``: wait for the nodes to see a storage too. A tqdm bar
    on stderr with ``progress``.
    """
    from dtem.mesh.feeder import Feeder

    names = [splitter(s)[0] for s in modalities]
    own = transport is None
    if own:
        from dtem.mesh.session import open_session
        from dtem.mesh.transport import ZenohTransport

        transport = ZenohTransport(open_session(zenoh_options))
    try:
        feeder = Feeder(transport, mesh, names, sync=sync, rate=rate)
        try:
            feeder.wait_ready(storage=storage, timeout=ready_timeout)
            steps = log_steps(path, modalities, start=start, limit=limit)
            if progress:
                from tqdm import tqdm

                with tqdm(total=limit, unit="scan", file=sys.stderr, desc=f"dtem/{mesh}") as bar:
                    return feeder.feed(steps, progress=bar.update)
            return feeder.feed(steps)
        finally:
            feeder.close()
    finally:
        if own:
            transport.close()


def _rate(text: str) -> float | None:
    if text == "max":
        return None
    try:
        r = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"rate {text!r}: a number or 'max'") from None
    if not r > 0:
        raise argparse.ArgumentTypeError("rate must be positive")
    return r


def add_publish_args(parser: argparse.ArgumentParser) -> None:
    """The flags of ``replay --publish`` (``--mesh`` and the Zenoh flags included)."""
    from dtem.mesh.session import add_zenoh_args

    g = parser.add_argument_group("publishing to a mesh (--publish)")
    g.add_argument("--mesh", help="mesh name to publish to")
    g.add_argument(
        "--rate",
        type=_rate,
        default=1.0,
        metavar="R|max",
        help="multiple of the log's own time, or max (default 1.0)",
    )
    g.add_argument(
        "--modalities",
        default=",".join(DEFAULT_MODALITIES),
        metavar="SPEC,...",
        help="laser, laser_left, laser_right or NAME=START:STOP (default laser_left,laser_right)",
    )
    g.add_argument(
        "--no-sync",
        action="store_true",
        help="windowed instead of lock-step feeding (faster; fusion follows arrival order)",
    )
    g.add_argument("--start", type=int, default=0, metavar="N", help="first scan (default 0)")
    g.add_argument("--limit", type=int, metavar="N", help="scans to publish (default all)")
    g.add_argument("--wait-storage", action="store_true", help="wait for a storage too")
    add_zenoh_args(parser)


def run_publish(args: argparse.Namespace) -> int:
    from dtem.mesh.session import options_from_args

    if not args.mesh:
        raise SplitError("--publish needs --mesh")
    publish_log(
        args.log,
        args.mesh,
        zenoh_options=options_from_args(args),
        modalities=[m for m in args.modalities.split(",") if m],
        rate=args.rate,
        sync=not args.no_sync,
        start=args.start,
        limit=args.limit,
        storage=args.wait_storage,
    )
    return 0
