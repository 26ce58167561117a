"""``dtem landmark``: give a landmark to a mesh's landmark node (ALGORITHM §6).

``dtem landmark --mesh M LABEL [--pose x,y,θ]`` publishes one
:class:`dtem.wire.Landmark` to ``dtem/M/landmarks/samples`` and reports what
the landmark node made of it (a new landmark, or recognised with which
activity); ``--interactive`` reads one label a line from stdin (an empty line
repeats the last). The landmark node is a normal ``dtem node --modality
landmarks``: it maps labels to classes and publishes activity lists whose
entries carry their label, from which the other nodes attach labels to their
own receptors (``dtem locate``).

Time of a landmark (``--time``): ``mesh`` (default) the mesh's current time,
the newest sample time any node reports in its status (so a landmark given
during a log replay sits in the log's clock, where the laser nodes run),
falling back to the wall clock when no node has seen a sample; ``now`` the
wall clock; or a number.
"""

from __future__ import annotations

import argparse
import math
import queue
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from dtem.tools.meshtool import ToolError

__all__ = ["GiveResult", "LandmarkClient", "parse_pose", "register"]

MODALITY = "landmarks"


def parse_pose(text: str) -> tuple[float, float, float]:
    """``"x,y,θ"`` as three finite floats; :class:`ToolError` otherwise."""
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ToolError(f"--pose {text!r}: expected x,y,theta (three numbers)")
    return vals[0], vals[1], vals[2]


def _time_arg(text: str) -> str | float:
    if text in ("mesh", "now"):
        return text
    try:
        t = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--time {text!r}: mesh, now or a number") from None
    if not math.isfinite(t):
        raise argparse.ArgumentTypeError("--time must be finite")
    return t


@dataclass(frozen=True)
class GiveResult:
    label: str
    t: float
    processed: bool
    """The landmark node took it in (its progress counted it) before the timeout."""
    rejected: dict[str, int]
    """Reasons it was rejected for, if it was."""
    recognised: bool
    activity: float | None
    """Activity of the landmark node's top hypothesis of this label, if any."""

    def line(self) -> str:
        if not self.processed:
            return f"landmark {self.label!r} at t={self.t:.3f}: sent, no reply from the node"
        if self.rejected:
            why = ", ".join(f"{k} ({v})" for k, v in sorted(self.rejected.items()))
            return f"landmark {self.label!r} at t={self.t:.3f}: rejected: {why}"
        if self.recognised:
            return (
                f"landmark {self.label!r} at t={self.t:.3f}: recognised "
                f"(activity {self.activity:.3f})"
            )
        return f"landmark {self.label!r} at t={self.t:.3f}: learned (not recognised yet)"


class LandmarkClient:
    """Gives landmarks to the landmark node of a mesh over ``transport`` (a
    :class:`dtem.mesh.transport.ZenohTransport`)."""

    def __init__(
        self, transport: Any, mesh: str, *, modality: str = MODALITY, timeout: float = 5.0
    ) -> None:
        from dtem.tools.meshtool import wait_subscriber

        from dtem.mesh import keys

        self.tp = transport
        self.mesh = keys.check_name(mesh, "mesh")
        self.modality = keys.check_name(modality, "modality")
        self.timeout = timeout
        self._q: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._subs = [
            transport.subscribe(keys.progress_all(mesh), self._q.put),
            transport.subscribe(keys.activity(mesh, modality), self._q.put),
        ]
        self.times: dict[str, float] = {}  # modality -> newest stream time reported
        self.samples: int | None = None  # inputs the landmark node has processed
        self.rejected = 0
        self.lists: list[Any] = []
        self._pub = wait_subscriber(transport.session, keys.samples(mesh, modality), timeout)
        if self._pub is None:
            self.close()
            raise ToolError(
                f"no {modality} node on mesh {mesh!r} (start one with "
                f"`dtem node --mesh {mesh} --modality {modality}`)"
            )
        self._pump(until=lambda: self.samples is not None, timeout=timeout)

    def _pump(self, until: Any, timeout: float) -> bool:
        from dtem import wire as w
        from dtem.core.errors import InputError

        deadline = time.monotonic() + timeout
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                s = self._q.get(timeout=left)
            except queue.Empty:
                return False
            try:
                msg = w.decode(s.payload, (w.Progress, w.ActivityList))
            except InputError:
                continue  # not ours to judge
            if isinstance(msg, w.Progress):
                if msg.t is not None:
                    self.times[msg.modality] = max(msg.t, self.times.get(msg.modality, msg.t))
                if msg.modality == self.modality:
                    self.samples, self.rejected = msg.samples, msg.rejected
            else:
                self.lists.append(msg)
        return True

    def mesh_time(self) -> float | None:
        """The mesh's current time: the newest sample time any node reports, in
        its status (asked now, so no heartbeat is waited for) or its progress.

        During a log replay that is the log's clock, so a landmark lands among
        the samples it belongs to; None when no node has seen a sample yet.
        """
        self._pump(until=self._q.empty, timeout=0.05)  # what came meanwhile
        times = list(self.times.values())
        for st in self._statuses("*"):
            times += [t for t in (st.last_sample_t, st.t) if t is not None]
        return max(times) if times else None

    def known_labels(self) -> set[str]:
        """The labels the landmark node has learned (its status, asked now)."""
        return {label for st in self._statuses(self.modality) for label in st.labels}

    def _statuses(self, modality: str) -> list[Any]:
        """The status of every node of ``modality`` (``*``: all), asked now;
        replies that do not decode are skipped."""
        from dtem import wire as w
        from dtem.core.errors import InputError
        from dtem.mesh import keys

        out = []
        for r in self.tp.get(keys.status(self.mesh, modality), timeout=self.timeout):
            if not r.ok:
                continue
            try:
                out.append(w.decode(r.payload, (w.Status,), max_size=None))
            except InputError:
                continue
        return out

    def give(
        self,
        label: str,
        pose: tuple[float, float, float] | None = None,
        t: float | str = "mesh",
        *,
        wait: bool = True,
        sync: dict[str, int] | None = None,
    ) -> GiveResult:
        """Publish one landmark; with ``wait``, until the node has processed it.
        ``sync`` (a lock-step replay): the lists of other modalities the node
        applies first, as a sample's."""
        from dtem import wire as w

        w.check_label(label)
        if t == "mesh":
            tm = self.mesh_time()
            tf = tm if tm is not None else time.time()
        elif t == "now":
            tf = time.time()
        else:
            tf = float(t)
        known = wait and label in self.known_labels()
        before, rej_before = self.samples or 0, self.rejected
        self.lists.clear()
        self._pub.put(w.encode(w.Landmark(t=tf, label=label, pose=pose, sync=sync)))
        if not wait:
            return GiveResult(label, tf, False, {}, False, None)
        done = self._pump(until=lambda: (self.samples or 0) > before, timeout=self.timeout)
        if not done:
            return GiveResult(label, tf, False, {}, False, None)
        rejected: dict[str, int] = {}
        if self.rejected > rej_before:
            rejected = self._rejection_reasons()
        act = None
        for lst in self.lists:
            if lst.t == tf:
                acts = [h.activity for h in lst.hypotheses if h.label == label]
                act = max(acts) if acts else None
        # recognised: a label the node knew, one of whose receptors is active
        # enough to fire (the list after an input always leads with its label)
        recognised = known and act is not None and act >= 0.5
        return GiveResult(label, tf, True, rejected, recognised, act)

    def _rejection_reasons(self) -> dict[str, int]:
        from dtem import wire as w
        from dtem.mesh import keys

        for r in self.tp.get(keys.status(self.mesh, self.modality), timeout=self.timeout):
            if r.ok:
                st = w.decode(r.payload, (w.Status,), max_size=None)
                return dict(st.rejected) or {"rejected": 1}
        return {"rejected": 1}

    def close(self) -> None:
        for h in self._subs:
            h.close()
        self._subs.clear()
        if getattr(self, "_pub", None) is not None:
            self._pub.undeclare()
            self._pub = None


def register(subparsers: Any) -> None:
    from dtem.tools.meshtool import add_mesh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "landmark",
        help="give a landmark label to the mesh's landmark node",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("label", nargs="?", help="the landmark's label (e.g. 'kitchen door')")
    p.add_argument("--pose", metavar="x,y,θ", help="where it is (evaluation and display only)")
    p.add_argument(
        "--interactive", "-i", action="store_true", help="read labels from stdin, one a line"
    )
    p.add_argument(
        "--time",
        type=_time_arg,
        default="mesh",
        metavar="mesh|now|T",
        help="time of the landmark (default mesh: the nodes' newest stream time)",
    )
    p.add_argument(
        "--modality", default=MODALITY, help=f"the landmark node's modality (default {MODALITY})"
    )
    add_mesh_args(p)
    p.set_defaults(func=run)


def _lines(stream: Iterable[str]) -> Iterable[str]:
    for raw in stream:
        yield raw.rstrip("\r\n")


def run(args: argparse.Namespace) -> int:
    from dtem.tools.meshtool import open_transport

    from dtem import wire as w
    from dtem.core.errors import InputError

    if args.interactive == (args.label is not None):
        raise ToolError("give a LABEL or --interactive (not both)")
    pose = parse_pose(args.pose) if args.pose else None
    if args.label is not None:
        w.check_label(args.label)  # a clear error before joining the mesh
    tp = open_transport(args)
    try:
        client = LandmarkClient(tp, args.mesh, modality=args.modality, timeout=args.timeout)
        try:
            if not args.interactive:
                res = client.give(args.label, pose, args.time)
                print(res.line())
                return 0 if res.processed and not res.rejected else 1
            failures = 0
            last: str | None = None
            if sys.stdin.isatty():
                print("a label per line; Enter repeats the last; Ctrl-D ends", file=sys.stderr)
            for line in _lines(sys.stdin):
                label = line if line.strip() else last
                if label is None:
                    print("no label yet to repeat", file=sys.stderr)
                    failures += 1
                    continue
                try:
                    res = client.give(label, pose, args.time)
                except InputError as exc:
                    print(f"dtem landmark: {exc}", file=sys.stderr)
                    failures += 1
                    continue
                last = label
                print(res.line(), flush=True)
                failures += not res.processed or bool(res.rejected)
            return 1 if failures else 0
        finally:
            client.close()
    finally:
        tp.close()
