"""``dtem replay``: run a real robot log through learners in this process, or
publish it to a mesh (``--publish``).

A ROS bag (rosbag2 ``.mcap`` / ``.db3`` or ROS 1 ``.bag``) is read as a log:
its LaserScans are the scans, Odometry or /tf the poses (``--scan-topic``,
``--odom-topic``; docs/ros2.md).

In process, the log's scans are split into modalities (default: the whole
scan as one modality, ``laser``; a sonar CSV is ``sonar``), fed with the fused
semantics of :func:`dtem.core.fusion.run_fused`, and each event is written as
one JSON line (``--out``) in the format ``dtem eval`` reads. ``--snapshot``
writes the learned map(s) atomically.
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

from dtem.core.types import Update

__all__ = ["event_json", "hypothesis_json", "register", "replay", "write_atomic"]


def hypothesis_json(h: Any) -> dict[str, Any]:
    """One hypothesis (anything with ``id, seq_id, activity, pose, sensors``) as
    in the events file."""
    return {
        "id": h.id,
        "seq_id": h.seq_id,
        "activity": h.activity,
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
    start: int = 0,
    limit: int | None = None,
    progress: bool = False,
) -> tuple[dict[str, Any], dict[str, list[Update]]]:
    """Run ``log`` through one learner per modality, fused; return the learners
    and their updates (each modality's, in time order)."""
    from dtem.tools.logs import count_scans
    from dtem.tools.publish import log_steps

    from dtem.core import Learner, Params
    from dtem.core.fusion import run_fused

    mods = list(modalities) if modalities else default_modalities(log)
    p = params or Params()
    learners = {m.partition("=")[0]: Learner(p, modality=m.partition("=")[0]) for m in mods}
    steps: Iterable[Any] = log_steps(log, mods, start=start, limit=limit)
    if progress:
        total = max(0, count_scans(log) - start)
        steps = _progress(steps, total if limit is None else min(total, limit), Path(log).name)
    return learners, run_fused(learners, steps)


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
    p.add_argument("--params", metavar="FILE", help="learner parameters (JSON); see Params")
    p.add_argument("--publish", action="store_true", help="publish the log to a mesh instead")
    from dtem.tools.bags import add_topic_args

    add_topic_args(p)
    from dtem.tools.publish import add_publish_args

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
        from dtem.tools.publish import DEFAULT_MODALITIES, run_publish

        args.modalities = args.modalities or ",".join(DEFAULT_MODALITIES)
        # mypy cannot follow the editable dtem.tools mapping: the import is Any to it
        return int(run_publish(args))
    from dtem.core import Params

    params = Params.from_file(args.params) if args.params else None
    mods = [m for m in args.modalities.split(",") if m] if args.modalities else None
    t0 = time.perf_counter()
    learners, updates = replay(
        args.log,
        modalities=mods,
        params=params,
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
        print(
            f"{m}: {st['samples']} samples, {st['events']} events, {st['clusters']} clusters, "
            f"{st['receptors']} receptors, {st['edges']} edges, {st['cross_edges']} cross edges"
        )
    print(f"wall time {wall:.1f} s" + (f"; events in {args.out}" if args.out else ""))
    return 0
