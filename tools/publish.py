"""Publishing a real log to a mesh: ``dtem replay LOG --publish --mesh M``.

:func:`publish_log` splits each scan into the configured modalities and feeds
them through a :class:`dtem.mesh.feeder.Feeder` (lock-step by default, so the
nodes compute exactly :func:`dtem.core.fusion.run_fused`). The ``replay``
command wires :func:`add_publish_args` and :func:`run_publish` into its
``--publish`` mode.

Modality specs (``--modalities``): ``laser`` or ``sonar`` (the whole scan or
ring), ``laser_right``
(the first half of the beams, bearings −90°…0°), ``laser_left`` (the second
half), ``NAME=START:STOP`` for a beam range, or ``motion`` (forward speed and
turn rate from each scan's pose and the one before: the thesis' odometry; the
shared corrected logs carry no raw odometry, so these are the corrected
trajectory's increments). By default the feed goes to
the modalities of :data:`FEEDABLE` that have a live node on the mesh.

A running mesh has a clock: its nodes' latest sample time. A learner takes no
input older than that, so a log fed again (or any log older than the map)
would be rejected whole. By default a log that starts before that clock is
shifted to start more than ``max_delay`` after it (:func:`continue_offset`):
the replay is a new run, and no edge spans the pause; a log that starts after
the clock keeps its times. After the feed every fed node's status
tells what it accepted and rejected (:class:`PublishReport`).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dtem.core.errors import DtemError, InputError
from dtem.core.types import Pose

__all__ = [
    "DEFAULT_MODALITIES",
    "FEEDABLE",
    "MOTION",
    "NodeReport",
    "Plan",
    "PublishReport",
    "SplitError",
    "add_publish_args",
    "choose_modalities",
    "continue_offset",
    "motion_sample",
    "publish_log",
    "rejection_lines",
    "run_publish",
    "shifted",
    "split_scans",
    "splitter",
    "time_offset_arg",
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
    if name == MOTION:
        raise SplitError("motion is made from the scans' poses, not their ranges")
    if name in ("laser", "sonar"):
        return name, lambda r: r  # the whole scan / the whole sonar ring
    if name == "laser_right":
        return name, lambda r: r[: r.size // 2]
    if name == "laser_left":
        return name, lambda r: r[r.size // 2 :]
    raise SplitError(
        f"modality {spec!r}: laser, sonar, laser_left, laser_right, motion or NAME=START:STOP"
    )


MOTION = "motion"
"""The modality of the robot's motion: ``[forward speed, turn rate]`` (m/s,
rad/s) between a scan's pose and the one before (the thesis' odometry)."""


def split_scans(
    scans: Iterable[Any], modalities: Sequence[str] = DEFAULT_MODALITIES
) -> Iterator[Step]:
    """``(t, {modality: sample}, pose)`` for each scan (anything with ``t``,
    ``ranges``, ``pose``), float32 samples in C order. ``motion`` has a sample
    where a scan and the one before both have a pose and time has passed."""
    motion = MOTION in modalities
    parts = [splitter(s) for s in modalities if s != MOTION]
    last: tuple[float, Pose] | None = None
    for s in scans:
        r = np.asarray(s.ranges)
        t = float(s.t)
        samples = {name: np.ascontiguousarray(f(r), dtype=np.float32) for name, f in parts}
        if motion and s.pose is not None:
            if last is not None and t > last[0]:
                samples[MOTION] = motion_sample(last[1], s.pose, t - last[0])
            last = (t, s.pose)
        yield t, samples, s.pose


def motion_sample(before: Pose, after: Pose, dt: float) -> np.ndarray:
    """Forward speed and turn rate from pose ``before`` to ``after``, ``dt`` apart."""
    dx, dy = after[0] - before[0], after[1] - before[1]
    forward = dx * math.cos(before[2]) + dy * math.sin(before[2])
    turn = math.remainder(after[2] - before[2], math.tau)
    return np.array([forward / dt, turn / dt], dtype=np.float32)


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


FEEDABLE = ("laser", "laser_left", "laser_right", "sonar", MOTION)
"""Modalities a scan splits into without a ``NAME=START:STOP`` spec: the ones a
replay feeds by default when their nodes are live."""

REASONS: dict[str, tuple[str, str]] = {
    "time_backwards": ("time went backwards", "use --time-offset auto"),
    "overload": (
        "the node's input queue was full",
        "feed slower (--rate) or lock-step (drop --no-sync)",
    ),
    "lost_in_transit": (
        "samples never arrived (gaps in their seq: a Zenoh transport closed with them in flight)",
        "feed slower (--rate) or lock-step (drop --no-sync); see the nodes' logs for closed links",
    ),
    "sync_timeout": (
        "lock-step lists of the other nodes did not arrive in time",
        "check every fed modality has a running node, or raise the node's --sync-timeout",
    ),
    "invalid_sample": (
        "invalid samples (NaN, inf, or not the dimension of the node's map)",
        "check --modalities splits the scans as the map was learned",
    ),
    "too_large": ("messages too large", "publish fewer beams per sample"),
}
"""Reason of a rejection (node status) -> (what happened, the fix)."""


@dataclass(frozen=True)
class Plan:
    """What a feed will do, known once the nodes are ready."""

    modalities: list[str]
    """the modality specs fed"""
    live: dict[str, set[str]] | None
    """modality -> Zenoh ids of the live nodes, when the modalities were chosen by them"""
    skipped: list[str]
    """live modalities not fed (no scan split of that name: give it in --modalities)"""
    clock: float | None
    """the fed nodes' clock before the feed (their latest sample time), None if new"""
    max_delay: float
    first_t: float | None
    """the log's first time, before the offset"""
    offset: float
    auto: bool
    """whether the offset was chosen to continue the clock"""


@dataclass(frozen=True)
class NodeReport:
    """What one node did with a feed (its status before and after)."""

    modality: str
    zid: str
    accepted: int
    rejected: dict[str, int]
    clock: float | None
    events: int
    """events the node derived from the feed"""
    new_receptors: int
    """receptors those events created (the rest went to receptors it had: recognition)"""


@dataclass(frozen=True)
class PublishReport:
    scans: int
    plan: Plan
    nodes: list[NodeReport]
    silent: list[str]
    """fed modalities none of whose nodes answered status after the feed"""
    continuity: dict[str, float]
    """modality -> mean continuity of the events it published during the feed
    (read from ``dtem/<m>/<mod>/events``)"""
    feed_s: float = 0.0
    """seconds the feed took: the log read, every scan sent and taken by the nodes"""

    @property
    def rejected(self) -> int:
        return sum(sum(n.rejected.values()) for n in self.nodes)

    @property
    def ok(self) -> bool:
        return self.rejected == 0 and not self.silent


def continue_offset(first_t: float | None, clock: float | None, max_delay: float) -> float:
    """The shift that puts a stream starting at ``first_t`` just after a map whose
    clock is at ``clock``, by more than ``max_delay`` (so no edge spans the pause).
    0 when the stream starts after the clock already: the next part of the log
    the map learned (``--start``), or a later log, go on where the map stopped.
    A whole number of seconds, to read well in the events and logs."""
    if first_t is None or clock is None or first_t > clock:
        return 0.0
    return float(math.ceil(clock + max_delay + 1.0 - first_t))


def choose_modalities(live: Iterable[str]) -> tuple[list[str], list[str]]:
    """``(fed, skipped)``: the live modalities a scan splits into, and the others."""
    mods = sorted(set(live))
    return [m for m in mods if m in FEEDABLE], [m for m in mods if m not in FEEDABLE]


def rejection_lines(report: PublishReport) -> list[str]:
    """One line per node and reason of a rejection, naming the fix; one per
    modality that did not answer."""
    out = []
    for n in report.nodes:
        for reason, k in sorted(n.rejected.items()):
            what, fix = REASONS.get(reason, (reason.replace("_", " "), "see the node's log"))
            if reason == "time_backwards" and n.clock is not None:
                what += f", the node's clock is at {n.clock:.1f} s"
            lists = reason in ("invalid_remote", "unknown_receptor")
            noun = "activity lists" if lists else "samples"
            out.append(f"{n.modality} rejected {k} {noun}: {what}; {fix}")
    for m in report.silent:
        out.append(f"{m}: no node answered status after the feed; what it took is unknown")
    return out


def _peek(steps: Iterator[Step]) -> tuple[float | None, Iterator[Step]]:
    first = next(steps, None)
    if first is None:
        return None, steps
    return first[0], itertools.chain([first], steps)


def shifted(steps: Iterable[Step], offset: float) -> Iterator[Step]:
    """``steps`` with ``offset`` added to every time."""
    if offset == 0.0:
        yield from steps
        return
    for t, x, pose in steps:
        yield t + offset, x, pose


def publish_log(
    path: str | Path,
    mesh: str,
    *,
    transport: Any = None,
    zenoh_options: Any = None,
    modalities: Sequence[str] | None = None,
    time_offset: float | None = None,
    max_delay: float | None = None,
    rate: float | None = 1.0,
    sync: bool = True,
    start: int = 0,
    limit: int | None = None,
    storage: bool = False,
    ready_timeout: float = 30.0,
    progress: bool = True,
    on_plan: Callable[[Plan], None] | None = None,
) -> PublishReport:
    """Publish a log to mesh ``mesh``; returns what each fed node accepted and
    rejected.

    ``transport`` (a :class:`dtem.mesh.transport.Transport`) or ``zenoh_options``
    (a :class:`dtem.mesh.session.ZenohOptions`; a session is opened and closed
    here). ``modalities``: the specs to feed; None feeds the modalities with a
    live node that a scan splits into (:data:`FEEDABLE`). ``time_offset``: added
    to every time; None continues the nodes' clock (:func:`continue_offset`, with
    the nodes' ``max_delay``, else ``max_delay``, else the default parameters').
    ``rate``: a multiple of the log's own time, None as fast as the mesh takes
    it. ``storage``: wait for the nodes to see a storage too. A tqdm bar on
    stderr with ``progress``; ``on_plan`` is called once the nodes are ready,
    before the first sample.
    """
    from dtem import wire as w
    from dtem.mesh import keys
    from dtem.mesh.feeder import Feeder, FeedError

    own = transport is None
    if own:
        from dtem.mesh.session import open_session
        from dtem.mesh.transport import ZenohTransport

        transport = ZenohTransport(open_session(zenoh_options))
    try:
        live: dict[str, set[str]] | None = None
        skipped: list[str] = []
        if modalities is None:
            from dtem.tools.meshtool import live_nodes

            live = live_nodes(transport, mesh, ready_timeout)
            if not live:
                raise FeedError(f"no node is live on mesh {mesh!r} (give --modalities to wait)")
            modalities, skipped = choose_modalities(live)
            if not modalities:
                raise FeedError(
                    f"the live modalities of mesh {mesh!r} ({', '.join(skipped)}) are none "
                    f"of {', '.join(FEEDABLE)}: give --modalities NAME=START:STOP"
                )
        specs = list(modalities)
        names = [s if s == MOTION else splitter(s)[0] for s in specs]
        tally: dict[str, list[float]] = {m: [] for m in names}

        def on_event(s: Any) -> None:
            try:
                ev = w.decode(s.payload, (w.Event,))
            except InputError:
                return
            if ev.modality in tally and ev.continuity is not None:
                tally[ev.modality].append(ev.continuity)  # list.append: GIL-atomic

        # declared before the nodes are awaited, so it reaches them before the feed
        subs = [transport.subscribe(keys.events(mesh, m), on_event) for m in names]
        feeder = Feeder(transport, mesh, names, sync=sync, rate=rate)
        try:
            feeder.wait_ready(storage=storage, timeout=ready_timeout)
            before = {st.zid: st for st in feeder.statuses()}
            clocks = [st.last_sample_t for st in before.values() if st.last_sample_t is not None]
            # a node that did not answer still told its clock in its progress
            clocks += [p.t for p in feeder.progress.values() if p.t is not None]
            delays = [st.max_delay for st in before.values() if st.max_delay is not None]
            if not delays:
                if max_delay is None:
                    from dtem.core import Params

                    max_delay = Params().max_delay
                delays = [max_delay]
            clock = max(clocks) if clocks else None
            steps = log_steps(path, specs, start=start, limit=limit)
            first_t, steps = _peek(steps)
            auto = time_offset is None
            if time_offset is None:
                offset = continue_offset(first_t, clock, max(delays))
            else:
                offset = float(time_offset)
            plan = Plan(specs, live, skipped, clock, max(delays), first_t, offset, auto)
            if on_plan is not None:
                on_plan(plan)
            steps = shifted(steps, offset)
            t_feed = time.monotonic()
            if progress:
                from tqdm import tqdm

                with tqdm(total=limit, unit="scan", file=sys.stderr, desc=f"dtem/{mesh}") as bar:
                    n = feeder.feed(steps, progress=bar.update)
            else:
                n = feeder.feed(steps)
            feed_s = time.monotonic() - t_feed
            after = feeder.statuses()
        finally:
            feeder.close()
            for h in subs:
                h.close()
    finally:
        if own:
            transport.close()
    nodes = []
    for st in after:
        b = before.get(st.zid)
        rej = {
            r: k - (0 if b is None else b.rejected.get(r, 0))
            for r, k in st.rejected.items()
            if k > (0 if b is None else b.rejected.get(r, 0))
        }
        accepted = st.samples - (0 if b is None else b.samples)
        events = st.events - (0 if b is None else b.events)
        created = int(st.stats.get("receptors", 0)) - (
            0 if b is None else int(b.stats.get("receptors", 0))
        )
        nodes.append(
            NodeReport(st.modality, st.zid, accepted, rej, st.last_sample_t, events, created)
        )
    silent = sorted(set(names) - {st.modality for st in after})
    continuity = {m: sum(c) / len(c) for m, c in tally.items() if c}
    return PublishReport(n, plan, nodes, silent, continuity, feed_s)


def describe_plan(plan: Plan) -> list[str]:
    """The lines ``dtem replay --publish`` prints before feeding."""
    out = []
    if plan.live is not None:
        line = f"feeding the modalities live on the mesh: {', '.join(plan.modalities)}"
        if plan.skipped:
            line += f" (not {', '.join(plan.skipped)}: no scan split of that name)"
        out.append(line)
    if plan.auto:
        if plan.clock is None:
            why = "new map: the log's own times"
        elif plan.offset == 0.0:
            why = f"the log starts after the nodes' clock at {plan.clock:.1f} s"
        else:
            why = (
                f"continuing the nodes' clock at {plan.clock:.1f} s, "
                f"more than max_delay {plan.max_delay:g} s later"
            )
        out.append(f"time offset {plan.offset:+.1f} s ({why})")
    else:
        out.append(f"time offset {plan.offset:+.1f} s (--time-offset)")
    return out


def describe_report(report: PublishReport) -> list[str]:
    """The lines ``dtem replay --publish`` prints after feeding, one per node."""
    out = [f"{report.scans} scans published"]
    if report.scans and report.feed_s > 0.0:
        out[0] += f" in {report.feed_s:.1f} s ({report.scans / report.feed_s:.0f} a second)"
    for n in report.nodes:
        rej = sum(n.rejected.values())
        line = f"{n.modality} ({n.zid[:8]}): {n.accepted} accepted, {rej} rejected"
        if rej:
            line += " (" + ", ".join(f"{r} {k}" for r, k in sorted(n.rejected.items())) + ")"
        if n.events:
            known = n.events - n.new_receptors
            line += f"; {n.events} events, {known} ({known / n.events:.0%}) without a new receptor"
            c = report.continuity.get(n.modality)
            if c is not None:
                line += f", mean continuity {c:.2f}"
        if n.clock is not None:
            line += f"; clock at {n.clock:.1f} s"
        out.append(line)
    return out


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


def time_offset_arg(text: str) -> float | None:
    """``--time-offset``: ``auto`` (None), or seconds added to every time."""
    if text == "auto":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"time offset {text!r}: auto or seconds") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError("time offset must be finite")
    return v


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
        metavar="SPEC,...",
        help="laser, sonar, laser_left, laser_right, NAME=START:STOP, or motion (speed and "
        "turn rate from the scans' poses) (default: with "
        "--publish those of them with a live node on the mesh, in process laser, or "
        "sonar for a sonar CSV)",
    )
    g.add_argument(
        "--no-sync",
        action="store_true",
        help="windowed instead of lock-step feeding (faster; fusion follows arrival order)",
    )
    g.add_argument("--wait-storage", action="store_true", help="wait for a storage too")
    g.add_argument(
        "--ready-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="how long to wait for the nodes (default 30)",
    )
    add_zenoh_args(parser)


def run_publish(args: argparse.Namespace) -> int:
    """``dtem replay LOG --publish``: 0 when every fed node took every sample, 1
    when some were rejected (one line each on stderr, with the fix)."""
    from dtem.mesh.session import options_from_args

    if not args.mesh:
        raise SplitError("--publish needs --mesh")
    max_delay = None
    if args.params:
        from dtem.core import Params

        max_delay = Params.from_file(args.params).max_delay

    def on_plan(plan: Plan) -> None:
        for line in describe_plan(plan):
            print(line, flush=True)

    report = publish_log(
        args.log,
        args.mesh,
        zenoh_options=options_from_args(args),
        modalities=[m for m in args.modalities.split(",") if m] if args.modalities else None,
        time_offset=args.time_offset,
        max_delay=max_delay,
        rate=args.rate,
        sync=not args.no_sync,
        start=args.start,
        limit=args.limit,
        storage=args.wait_storage,
        ready_timeout=args.ready_timeout,
        on_plan=on_plan,
    )
    for line in describe_report(report):
        print(line)
    if report.ok:
        return 0
    for line in rejection_lines(report):
        print(f"dtem replay: {line}", file=sys.stderr)
    return 1
