"""``dtem replay``: run a real robot log through learners in this process, or
publish it to a mesh (``--publish``).

A ROS bag (rosbag2 ``.mcap`` / ``.db3`` or ROS 1 ``.bag``) is read as a log:
its LaserScans are the scans, Odometry or /tf the poses (``--scan-topic``,
``--odom-topic``; docs/ros2.md).

In process, the log's scans are split into modalities (default: the whole
scan as one modality, ``laser``; a sonar CSV is ``sonar``), fed with the fused
semantics of :func:`dtem.core.fusion.run_fused`, and each event is written as
one JSON line (``--out``) in the format ``dtem eval`` reads. ``--snapshot``
writes the learned map(s) atomically; ``--map`` continues a saved map, the
log's times shifted to start more than max_delay after the map's clock
(``--time-offset``, default auto), so a log replayed again is a new run.

With ``--publish`` the same offset continues the running nodes' clock (read
from their status); after the feed each node's status tells what it accepted
and rejected, and the exit code is 1 if it rejected anything (docs/tools.md,
"A mesh by hand").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from dtem.core.errors import DtemError
from dtem.core.types import Update

__all__ = [
    "MapClockError",
    "event_json",
    "first_time",
    "hypothesis_json",
    "load_maps",
    "map_offset",
    "register",
    "replay",
    "write_atomic",
]


def hypothesis_json(h: Any) -> dict[str, Any]:
    """One hypothesis (a :class:`~dtem.core.types.Hypothesis`) as in the events file."""
    return {
        "id": h.id,
        "seq_id": h.seq_id,
        "activity": h.activity,
        "confidence": h.confidence,
        "verified": h.verified,
        "offset": None if h.offset is None else list(h.offset),
        "pose": None if h.pose is None else list(h.pose),
        "sensors": h.sensors,
    }


def event_json(modality: str, u: Update) -> dict[str, Any]:
    """One event as the JSON object of ``--out`` (the format ``dtem eval`` reads)."""
    return {
        "t": u.t,
        "modality": modality,
        "cls": u.cls,
        "similarity": u.similarity,
        "pose": None if u.pose is None else list(u.pose),
        "hypotheses": [hypothesis_json(h) for h in u.hypotheses],
        "continuity": u.continuity,
        "receptors": u.receptors,
        "edges": u.edges,
    }


def write_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename, so a
    reader never sees half a map."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def default_modalities(log: str | Path) -> list[str]:
    from dtem.tools.logs import detect_format

    return ["sonar"] if detect_format(log) == "sonar-csv" else ["laser"]


def _progress(steps: Iterable[Any], total: int | None, desc: str) -> Iterator[Any]:
    from tqdm import tqdm

    yield from tqdm(
        steps, total=total, desc=desc, unit="scan", file=sys.stderr, disable=None, mininterval=0.5
    )


def replay(
    log: str | Path,
    *,
    modalities: Sequence[str] | None = None,
    params: Any = None,
    learners: dict[str, Any] | None = None,
    time_offset: float = 0.0,
    start: int = 0,
    limit: int | None = None,
    progress: bool = False,
) -> tuple[dict[str, Any], dict[str, list[Update]]]:
    """Run ``log`` through one learner per modality, fused; return the learners
    and their updates (each modality's, in time order). ``learners`` (modality
    -> learner) continues those maps instead of new ones; ``time_offset`` is
    added to every time (see :func:`map_offset`)."""
    from dtem.tools.logs import count_scans
    from dtem.tools.publish import log_steps, shifted

    from dtem.core import Learner, Params
    from dtem.core.fusion import run_fused

    mods = list(modalities) if modalities else default_modalities(log)
    p = params or Params()
    given = learners or {}
    lrns = {}
    for name in (m.partition("=")[0] for m in mods):
        lrn = given.get(name)
        lrns[name] = Learner(p, modality=name) if lrn is None else lrn
    steps: Iterable[Any] = shifted(log_steps(log, mods, start=start, limit=limit), time_offset)
    if progress:
        total = max(0, count_scans(log) - start)
        steps = _progress(steps, total if limit is None else min(total, limit), Path(log).name)
    return lrns, run_fused(lrns, steps)


class MapClockError(DtemError):
    """A log would go back in time on the map it continues."""


def first_time(log: str | Path, start: int = 0) -> float | None:
    """The time of scan ``start`` of ``log`` (None if it has none)."""
    from dtem.tools.publish import log_steps

    steps = log_steps(log, ["laser"], start=start, limit=1)
    try:
        first = next(steps, None)
    finally:
        steps.close()
    return None if first is None else first[0]


def map_offset(
    learners: dict[str, Any], first_t: float | None, time_offset: float | None
) -> tuple[float, float | None]:
    """``(offset, clock)`` for a log starting at ``first_t`` fed to ``learners``:
    ``time_offset``, or with None the one that continues their clock (their latest
    input) more than their ``max_delay`` later. Raises :class:`MapClockError` if
    the log would then start before the clock."""
    from dtem.tools.publish import continue_offset

    clocks = [lrn.last_time for lrn in learners.values() if lrn.last_time is not None]
    clock = max(clocks) if clocks else None
    if time_offset is None:
        delay = max((lrn.params.max_delay for lrn in learners.values()), default=0.0)
        return continue_offset(first_t, clock, delay), clock
    if clock is not None and first_t is not None and first_t + time_offset < clock:
        raise MapClockError(
            f"the log starts at {first_t + time_offset:.1f} s with --time-offset "
            f"{time_offset:g}, before the map's clock at {clock:.1f} s: time would go "
            "backwards; use --time-offset auto"
        )
    return time_offset, clock


def load_maps(base: str, modalities: Sequence[str]) -> dict[str, Any]:
    """The saved maps ``--map`` names, one per modality."""
    from dtem.core import Learner

    names = [m.partition("=")[0] for m in modalities]
    out = {}
    for m in names:
        path = _snapshot_path(base, m, len(names) > 1)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise MapClockError(f"--map {path}: {exc.strerror}") from None
        lrn = Learner.from_bytes(data)
        if lrn.modality != m:
            raise MapClockError(f"--map {path}: a map of {lrn.modality!r}, not {m!r}")
        out[m] = lrn
    return out


def register(sub: Any) -> None:
    p = sub.add_parser(
        "replay",
        help="run a real log through the learner (or publish it to a mesh)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "log",
        help="CARMEN log / g2o file / sonar CSV (gzip or zip read as is), or a ROS bag "
        "(rosbag2 directory, .mcap, .db3, ROS 1 .bag)",
    )
    p.add_argument("--out", metavar="FILE", help="write one JSON line per event")
    p.add_argument(
        "--snapshot",
        metavar="FILE",
        help="write the map (with several modalities: FILE with the modality before its suffix)",
    )
    p.add_argument(
        "--map",
        metavar="FILE",
        help="continue this saved map (as --snapshot writes it; with several modalities "
        "FILE with the modality before its suffix) instead of starting a new one",
    )
    p.add_argument("--params", metavar="FILE", help="learner parameters (JSON); see Params")
    p.add_argument("--start", type=int, default=0, metavar="N", help="first scan (default 0)")
    p.add_argument("--limit", type=int, metavar="N", help="scans to replay (default all)")
    from dtem.tools.publish import add_publish_args, time_offset_arg

    p.add_argument(
        "--time-offset",
        type=time_offset_arg,
        default=None,
        metavar="auto|0|S",
        help="seconds added to the log's times; auto (default): a log that starts before "
        "the map's clock (the nodes' with --publish, --map's in process) is shifted to "
        "start more than max_delay after it; 0 keeps the log's times",
    )
    p.add_argument("--publish", action="store_true", help="publish the log to a mesh instead")
    from dtem.tools.bags import add_topic_args

    add_topic_args(p)

    add_publish_args(p)
    # in process the default split depends on the log; --publish keeps its own
    p.set_defaults(func=run, modalities=None)


def _snapshot_path(base: str, modality: str, several: bool) -> Path:
    path = Path(base)
    return path.with_name(f"{path.stem}.{modality}{path.suffix}") if several else path


def run(args: argparse.Namespace) -> int:
    from dtem.tools.bags import log_source

    # a bag with chosen topics travels as a BagLog, a path every reader takes
    args.log = log_source(args.log, args.scan_topic, args.odom_topic)
    if args.publish:
        from dtem.tools.publish import run_publish

        # mypy cannot follow the editable dtem.tools mapping: the import is Any to it
        return int(run_publish(args))
    from dtem.core import Params

    params = Params.from_file(args.params) if args.params else None
    mods = [m for m in args.modalities.split(",") if m] if args.modalities else None
    maps: dict[str, Any] = {}
    offset = 0.0 if args.time_offset is None else args.time_offset
    if args.map:
        if params is not None:
            raise MapClockError("--map keeps the map's own parameters: drop --params")
        mods = mods or default_modalities(args.log)
        maps = load_maps(args.map, mods)
        offset, clock = map_offset(maps, first_time(args.log, args.start), args.time_offset)
        if clock is not None:
            how = "--time-offset" if args.time_offset is not None else "continuing the map"
            print(f"time offset {offset:+.1f} s ({how}; its clock is at {clock:.1f} s)")
    t0 = time.perf_counter()
    learners, updates = replay(
        args.log,
        modalities=mods,
        params=params,
        learners=maps,
        time_offset=offset,
        start=args.start,
        limit=args.limit,
        progress=True,
    )
    wall = time.perf_counter() - t0
    out: IO[str] | None = None
    if args.out:
        events = sorted(
            ((u.t, m, u) for m, us in updates.items() for u in us), key=lambda e: (e[0], e[1])
        )
        tmp = Path(args.out).with_name(f".{Path(args.out).name}.tmp")
        with open(tmp, "w", encoding="utf-8") as out:
            for _, m, u in events:
                out.write(json.dumps(event_json(m, u)) + "\n")
        os.replace(tmp, args.out)
    if args.snapshot:
        for m, lrn in learners.items():
            write_atomic(_snapshot_path(args.snapshot, m, len(learners) > 1), lrn.to_bytes())
    for m, lrn in learners.items():
        st = lrn.stats()
        # a view change (docs/algorithm.md change 8) answers without an event
        views = [u for u in updates[m] if u.similarity == 0.0 and u.created is None]
        us = [u for u in updates[m] if not (u.similarity == 0.0 and u.created is None)]
        again = sum(u.created is None for u in us)
        cont = sum(u.continuity for u in us) / len(us) if us else 0.0
        print(
            f"{m}: {st['samples']} samples, {st['events']} events, {st['clusters']} clusters, "
            f"{st['receptors']} receptors, {st['edges']} edges, {st['cross_edges']} cross edges; "
            f"this run: {len(us)} events, {again} without a new receptor, "
            f"mean continuity {cont:.3f}" + (f"; {len(views)} view changes" if views else "")
        )
    print(f"wall time {wall:.1f} s" + (f"; events in {args.out}" if args.out else ""))
    return 0
