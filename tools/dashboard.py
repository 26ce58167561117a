"""``dtem dashboard``: watch a mesh in Rerun.

Subscribes to ``dtem/M/**`` and logs, on the stream's clock (timeline ``t``,
seconds) and on each modality's event counter (``event``):

===============================  ==========================================================
entity                           what
===============================  ==========================================================
``/<mod>/graph``                 the map: receptors (at their creation pose when known,
                                 labelled with landmark names) and edges, fetched from the
                                 node's ``map`` queryable every ``--graph-every`` seconds
``/<mod>/graph/top``             the top hypothesis, highlighted
``/<mod>/activity/top1..3``      activity of the top hypotheses after each event
``/<mod>/continuity``            continuity after each event
``/<mod>/counts/*``              receptors, edges, cross edges (from the node's status)
``/trajectory/path``             the robot's poses, when samples carry them
``/trajectory/<mod>/recognised`` the creation pose of the top hypothesis, and a line to it
``/trajectory/landmarks``        where landmarks were given
``/log``                         landmark inputs, recognitions, attached labels,
                                 predictions, bad messages
===============================  ==========================================================

with a default blueprint laying it out. ``--save FILE.rrd`` writes a recording;
``--serve`` starts Rerun's web viewer bound to 127.0.0.1 and streams to it;
``--spawn`` starts the native viewer (also on 127.0.0.1). The dashboard only
listens and asks: a bad message is counted and skipped, and whatever fails in
the dashboard never touches a node.
"""

from __future__ import annotations

import argparse
import logging
import queue
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dtem.tools.replay import hypothesis_json

__all__ = ["Dashboard", "blueprint", "register", "start_viewer"]

log = logging.getLogger("dtem.dashboard")

SCALE = 20.0
"""Graph view units per metre of pose (the graph view draws in points)."""

GREY = (150, 150, 160)
ORANGE = (255, 140, 0)
GREEN = (40, 200, 90)
MODS_COLOURS = [(70, 130, 230), (230, 80, 80), (60, 180, 120), (200, 120, 230), (230, 190, 60)]


def blueprint(modalities: list[str]) -> Any:
    """The default layout: maps in tabs, trajectory and time series, the text log."""
    import rerun.blueprint as rrb

    graphs = [rrb.GraphView(origin=f"/{m}/graph", name=f"{m} map") for m in modalities]
    series = rrb.TimeSeriesView(
        origin="/",
        contents=[f"/{m}/activity/**" for m in modalities]
        + [f"/{m}/continuity" for m in modalities],
        name="activity & continuity",
    )
    counts = rrb.TimeSeriesView(
        origin="/", contents=[f"/{m}/counts/**" for m in modalities], name="counts"
    )
    maps: Any = rrb.Tabs(*graphs) if graphs else rrb.GraphView(origin="/", name="maps")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                maps,
                rrb.TextLogView(origin="/log", name="landmarks & predictions"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/trajectory", name="trajectory"),
                series,
                counts,
                row_shares=[2, 1, 1],
            ),
            column_shares=[1, 1],
        ),
        collapse_panels=True,
    )


@dataclass
class _ModState:
    colour: tuple[int, int, int]
    events: deque[Any] = field(default_factory=deque)
    lists: int = 0
    predictions: int = 0
    landmark: str | None = None
    graph_logged: float = -1e9
    positions: dict[int, tuple[float, float]] = field(default_factory=dict)
    names: dict[int, str] = field(default_factory=dict)  # receptor -> landmark label
    records: list[dict[str, Any]] = field(default_factory=list)


class Dashboard:
    """Logs what a mesh publishes to a Rerun recording.

    ``transport`` is a :class:`dtem.mesh.transport.Transport` (its callbacks only
    enqueue; one worker thread decodes and logs). ``rec`` a
    ``rerun.RecordingStream`` with its sinks set. ``keep_events``: keep each
    event, with its activity list, as ``dtem replay --out`` writes it
    (:attr:`records`), for evaluation.
    """

    def __init__(
        self,
        transport: Any,
        mesh: str,
        rec: Any,
        *,
        modalities: list[str] | None = None,
        poll: float = 1.0,
        graph_every: float = 2.0,
        keep_events: bool = False,
    ) -> None:
        from dtem.mesh import keys

        self.tp = transport
        self.mesh = keys.check_name(mesh, "mesh")
        self.rec = rec
        self.poll = poll
        self.graph_every = graph_every
        self.keep_events = keep_events
        self.mods: dict[str, _ModState] = {}
        self.bad: dict[str, int] = {}
        self.errors = 0
        self.messages = 0
        self.landmarks = 0
        self.texts = 0
        self.lists = 0
        self._bp_mods: list[str] = list(modalities or [])  # the caller's order
        self._q: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._sub: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._path: list[tuple[float, float, float]] = []  # (t, x, y)
        self._path_logged = 0
        self._lm_points: list[tuple[float, float, str]] = []
        self._seen_progress: set[str] = set()
        self._seen_cond = threading.Condition()
        for m in self._bp_mods:
            self._mod(m)

    # ------------------------------------------------------------- lifecycle
    def start(self) -> None:
        self.rec.send_blueprint(blueprint(self._bp_mods))
        self._sub = self.tp.subscribe(f"dtem/{self.mesh}/**", self._q.put)
        self._thread = threading.Thread(target=self._loop, name="dtem-dashboard", daemon=True)
        self._thread.start()

    def wait_seen(self, modalities: list[str], timeout: float) -> bool:
        """Wait until a progress heartbeat of each modality has reached the dashboard
        (so those nodes know its subscription)."""
        with self._seen_cond:
            return self._seen_cond.wait_for(lambda: set(modalities) <= self._seen_progress, timeout)

    def wait_for(self, pred: Any, timeout: float) -> bool:
        """Wait until ``pred(self)`` holds, re-checked after each message handled."""
        with self._seen_cond:
            return bool(self._seen_cond.wait_for(lambda: pred(self), timeout))

    def stop(self) -> None:
        """Log what is still queued, a last graph and counts, and flush."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(60)
        self._thread = None
        if self._sub is not None:
            self._sub.close()
            self._sub = None
        self._drain()
        self._safe(self._poll_all, force=True)
        self._safe(self._log_path)
        self.rec.flush()

    def _loop(self) -> None:
        last_poll = time.monotonic()
        while not self._stop.is_set():
            try:
                item = self._q.get(timeout=0.1)
            except queue.Empty:
                item = None
            if item is not None:
                self._safe(self._handle, item)
                with self._seen_cond:
                    self._seen_cond.notify_all()
            now = time.monotonic()
            if now - last_poll >= self.poll:
                last_poll = now
                self._safe(self._poll_all, force=False)
                self._safe(self._log_path)

    def _drain(self) -> None:
        while True:
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                return
            self._safe(self._handle, item)

    def _safe(self, fn: Any, *args: Any, **kw: Any) -> None:
        try:
            fn(*args, **kw)
        except Exception:  # the dashboard keeps going, whatever one message did
            self.errors += 1
            if self.errors <= 10:
                log.exception("dashboard error")

    # ------------------------------------------------------------- messages
    def _mod(self, m: str) -> _ModState:
        st = self.mods.get(m)
        if st is None:
            st = self.mods[m] = _ModState(MODS_COLOURS[len(self.mods) % len(MODS_COLOURS)])
            if m not in self._bp_mods and self._thread is not None:
                self._bp_mods = [*self._bp_mods, m]
                self.rec.send_blueprint(blueprint(self._bp_mods))
        return st

    def _bad(self, reason: str, key: str, detail: str) -> None:
        n = self.bad.get(reason, 0) + 1
        self.bad[reason] = n
        if n <= 10:
            log.warning("bad message on %s (%s): %s", key, reason, detail)
            self._text(f"bad message on {key} ({reason}): {detail}", "WARN")

    def _text(self, text: str, level: str = "INFO") -> None:
        import rerun as rr

        self.rec.log("log", rr.TextLog(text, level=level))
        self.texts += 1

    def _handle(self, s: Any) -> None:
        from dtem import schemas as w
        from dtem.core.errors import InputError

        if s.delete:
            return
        parts = s.key.split("/")
        if len(parts) != 4 or parts[2] == "maps":
            return  # snapshots and anything else that is not a node's output
        mod, kind = parts[2], parts[3]
        self.messages += 1
        expect: dict[str, tuple[type[w.Message], ...]] = {
            "events": (w.Event,),
            "activity": (w.ActivityList,),
            "prediction": (w.Prediction,),
            "progress": (w.Progress,),
            "samples": (w.Landmark,),
        }
        types = expect.get(kind)
        if types is None:
            return
        if kind == "samples" and b"landmark" not in bytes(s.payload[:48]):
            return  # raw sensor samples: not shown (cheap test before decoding)
        try:
            msg = w.decode(s.payload, types, max_size=None)
        except InputError as exc:
            self._bad(exc.reason, s.key, str(exc))
            return
        if isinstance(msg, w.Progress):
            with self._seen_cond:
                self._seen_progress.add(msg.modality)
                self._seen_cond.notify_all()
        elif isinstance(msg, w.Event):
            self._on_event(mod, msg)
        elif isinstance(msg, w.ActivityList):
            self._on_list(mod, msg)
        elif isinstance(msg, w.Prediction):
            self._on_prediction(mod, msg)
        elif isinstance(msg, w.Landmark):
            self._on_landmark(mod, msg)

    def _on_event(self, mod: str, ev: Any) -> None:
        st = self._mod(mod)
        st.events.append(ev)
        if ev.pose is not None:
            self._path.append((ev.t, ev.pose[0], ev.pose[1]))
            if ev.created is not None:
                st.positions[ev.created] = (ev.pose[0] * SCALE, -ev.pose[1] * SCALE)

    def _on_list(self, mod: str, lst: Any) -> None:
        import rerun as rr

        st = self._mod(mod)
        ev = None
        while st.events and st.events[0].t <= lst.t:
            cand = st.events.popleft()
            if cand.t == lst.t:
                ev = cand
        st.lists += 1
        self.lists += 1
        rec = self.rec
        rec.set_time("t", duration=lst.t)
        rec.set_time("event", sequence=st.lists)
        rec.log(f"{mod}/continuity", rr.Scalars([lst.continuity]))
        for k, h in enumerate(lst.hypotheses[:3]):
            rec.log(f"{mod}/activity/top{k + 1}", rr.Scalars([h.activity]))
        for h in lst.hypotheses:
            if h.label or h.landmark:
                st.names[h.id] = h.label or h.landmark
        top = lst.hypotheses[0] if lst.hypotheses else None
        if top is not None:
            pos = st.positions.get(top.id)
            if pos is None and top.pose is not None:
                pos = (top.pose[0] * SCALE, -top.pose[1] * SCALE)
            rec.log(
                f"{mod}/graph/top",
                rr.GraphNodes(
                    [f"r{top.id}"],
                    positions=None if pos is None else [pos],
                    colors=[ORANGE],
                    radii=[8.0],
                    labels=[top.label or top.landmark or f"r{top.id}"],
                    show_labels=True,
                ),
            )
        here = None if ev is None else ev.pose
        if top is not None and top.pose is not None:
            rec.log(
                f"trajectory/{mod}/recognised",
                rr.Points2D([top.pose[:2]], colors=[st.colour], radii=[0.4]),
            )
            if here is not None:
                rec.log(
                    f"trajectory/{mod}/link",
                    rr.LineStrips2D([[here[:2], top.pose[:2]]], colors=[st.colour], radii=[0.05]),
                )
        if top is not None and top.label is not None:
            self._text(f"{mod}: landmark {top.label!r} recognised (activity {top.activity:.2f})")
        landmark = None if top is None else top.landmark
        if landmark != st.landmark:
            st.landmark = landmark
            if landmark is not None:
                self._text(
                    f"{mod}: top hypothesis r{top.id} is at landmark {landmark!r} "  # type: ignore[union-attr]
                    f"(ω {top.landmark_weight or 0:.2f})"  # type: ignore[union-attr]
                )
        if self.keep_events and ev is not None:
            st.records.append(_record(mod, ev, lst))

    def _on_prediction(self, mod: str, p: Any) -> None:
        import rerun as rr

        st = self._mod(mod)
        st.predictions += 1
        self.rec.set_time("t", duration=p.t)
        self.rec.log(
            "log",
            rr.TextLog(
                f"{mod}: predicts r{p.id} (class {p.cls}) activity {p.activity:.2f}"
                + ("" if p.kept else " (dropped)"),
                level="DEBUG",
            ),
        )
        self.texts += 1

    def _on_landmark(self, mod: str, lm: Any) -> None:
        import rerun as rr

        self.landmarks += 1
        self.rec.set_time("t", duration=lm.t)
        where = "" if lm.pose is None else f" at ({lm.pose[0]:.1f}, {lm.pose[1]:.1f})"
        self._text(f"landmark input {lm.label!r} for {mod}{where}")
        if lm.pose is not None:
            self._lm_points.append((lm.pose[0], lm.pose[1], lm.label))
            xs = [(x, y) for x, y, _ in self._lm_points]
            self.rec.log(
                "trajectory/landmarks",
                rr.Points2D(
                    xs,
                    labels=[lab for _, _, lab in self._lm_points],
                    colors=[GREEN] * len(xs),
                    radii=[0.5] * len(xs),
                    show_labels=True,
                ),
            )

    # ------------------------------------------------------------- polling
    def _poll_all(self, *, force: bool) -> None:
        for mod in sorted(self.mods):
            self._safe(self._poll_counts, mod)
            st = self.mods[mod]
            now = time.monotonic()
            if force or now - st.graph_logged >= self.graph_every:
                st.graph_logged = now
                self._safe(self._poll_graph, mod)

    def _poll_counts(self, mod: str) -> None:
        import rerun as rr

        from dtem import schemas as w
        from dtem.mesh import keys

        for r in self.tp.get(keys.status(self.mesh, mod), timeout=2.0):
            if not r.ok:
                continue
            st = w.decode(r.payload, (w.Status,), max_size=None)
            if st.last_sample_t is not None:
                self.rec.set_time("t", duration=st.last_sample_t)
            for name in ("receptors", "edges", "cross_edges"):
                if name in st.stats:
                    self.rec.log(f"{mod}/counts/{name}", rr.Scalars([float(st.stats[name])]))

    def _poll_graph(self, mod: str) -> None:
        import json

        import rerun as rr

        from dtem.mesh import keys

        st = self._mod(mod)
        for r in self.tp.get(keys.live_map(self.mesh, mod) + "?format=json", timeout=5.0):
            if not r.ok:
                continue
            doc = json.loads(r.payload)
            recs = doc["receptors"]
            if not recs:
                return
            ids, pos, labels = [], [], []
            have_pos = all(x.get("pose") is not None for x in recs)
            for x in recs:
                ids.append(f"r{x['id']}")
                if have_pos:
                    pos.append((x["pose"][0] * SCALE, -x["pose"][1] * SCALE))
                labels.append(st.names.get(int(x["id"]), ""))
            local = set(ids)
            edges = [(e["src"], e["dst"]) for e in doc["edges"] if e["src"] in local]
            self.rec.log(
                f"{mod}/graph",
                rr.GraphNodes(
                    ids,
                    positions=pos if have_pos else None,
                    colors=[GREY] * len(ids),
                    radii=[3.0] * len(ids),
                    labels=labels,
                    show_labels=any(labels),
                ),
                rr.GraphEdges(edges, graph_type="directed"),
            )
            return

    def _log_path(self) -> None:
        import rerun as rr

        if len(self._path) == self._path_logged or not self._path:
            return
        self._path.sort()
        self._path_logged = len(self._path)
        t, x, y = self._path[-1]
        self.rec.set_time("t", duration=t)
        self.rec.log(
            "trajectory/path",
            rr.LineStrips2D([[(px, py) for _, px, py in self._path]], colors=[GREY], radii=[0.05]),
        )
        self.rec.log("trajectory/robot", rr.Points2D([(x, y)], colors=[ORANGE], radii=[0.3]))

    @property
    def records(self) -> list[dict[str, Any]]:
        """Every kept event of every modality, in time order (``dtem replay --out``)."""
        out = [r for st in self.mods.values() for r in st.records]
        return sorted(out, key=lambda r: (r["t"], r["modality"]))


def _record(mod: str, ev: Any, lst: Any) -> dict[str, Any]:
    return {
        "t": ev.t,
        "modality": mod,
        "cls": ev.cls,
        "similarity": ev.similarity,
        "pose": None if ev.pose is None else list(ev.pose),
        "hypotheses": [hypothesis_json(h) for h in lst.hypotheses],
        "continuity": lst.continuity,
        "receptors": lst.receptors,
    }


# ----------------------------------------------------------------- viewers


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_port(port: int, proc: subprocess.Popen[bytes], timeout: float) -> None:
    from dtem.tools.meshtool import ToolError

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ToolError(f"the Rerun viewer exited at start (code {proc.returncode})")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)  # polling a local port until it listens, not discovery
    raise ToolError(f"the Rerun viewer did not listen on 127.0.0.1:{port} in {timeout:g} s")


def rerun_binary() -> str:
    """The ``rerun`` executable the SDK ships. Run directly, not through ``python -m
    rerun``, whose wrapper process would leave the viewer running when ended."""
    import os

    from dtem.tools.meshtool import ToolError

    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli
    except ImportError:
        raise ToolError("the Rerun viewer is not installed (pip install rerun-sdk)") from None
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.is_file():
        raise ToolError(f"the Rerun viewer is missing: {exe}")
    return str(exe)


def start_viewer(*, web: bool) -> tuple[subprocess.Popen[bytes], str, str | None]:
    """Start ``rerun`` bound to 127.0.0.1: the web viewer (``web``) or the native one.
    Returns the process, the gRPC URL to stream to and the web viewer's URL."""
    grpc = _free_port()
    cmd = [rerun_binary(), "--bind", "127.0.0.1", "--port", str(grpc)]
    http = None
    if web:
        http = _free_port()
        cmd += ["--serve-web", "--web-viewer-port", str(http)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_port(grpc, proc, 30.0)
        if http is not None:  # the page URL is handed out: it must answer already
            _wait_port(http, proc, 30.0)
    except BaseException:
        proc.terminate()
        proc.wait(10)
        raise
    url = f"rerun+http://127.0.0.1:{grpc}/proxy"
    page = None if http is None else f"http://127.0.0.1:{http}/?url={url}"
    return proc, url, page


def recording(
    mesh: str,
    *,
    save: str | Path | None = None,
    grpc_url: str | None = None,
    modalities: list[str] | None = None,
) -> Any:
    """A ``rerun.RecordingStream`` for ``mesh`` writing to ``save`` and/or ``grpc_url``
    (a memory sink when neither is given)."""
    import rerun as rr

    rec = rr.RecordingStream(f"dtem-{mesh}", recording_id=f"dtem-{mesh}-{int(time.time())}")
    sinks: list[Any] = []
    if save is not None:
        sinks.append(rr.FileSink(str(save)))
    if grpc_url is not None:
        sinks.append(rr.GrpcSink(grpc_url))
    if sinks:
        rec.set_sinks(*sinks, default_blueprint=blueprint(list(modalities or [])))
    else:
        rec.memory_recording()
    return rec


# ----------------------------------------------------------------- command


def register(subparsers: Any) -> None:
    from dtem.mesh.session import add_zenoh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "dashboard",
        help="watch a mesh in Rerun (maps, activity, trajectory, landmarks)",
        description=__doc__,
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
