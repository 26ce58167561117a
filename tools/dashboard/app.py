"""The dashboard: what a mesh publishes, decoded on one worker thread and logged to Rerun."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from dtem.tools.replay import hypothesis_json

from .rerun_log import GREEN, GREY, MODS_COLOURS, ORANGE, SCALE, blueprint

__all__ = [
    "Dashboard",
]


log = logging.getLogger("dtem.dashboard")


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
    counts: dict[str, int] = field(default_factory=dict)  # the last status polled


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
                # handled under the lock: a waiter's predicate never sees a
                # message half applied (a list counted, its landmark not yet set)
                with self._seen_cond:
                    self._safe(self._handle, item)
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
            with self._seen_cond:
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
        from dtem import wire as w
        from dtem.core.errors import InputError
        from dtem.mesh import keys

        if s.delete:
            return
        out = keys.output_of(s.key)
        if out is None:
            return  # snapshots and anything else that is not a node's output
        mod, kind = out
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
            if h.confidence is not None:  # a verifying modality: what to act on
                rec.log(f"{mod}/confidence/top{k + 1}", rr.Scalars([h.confidence]))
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

        from dtem import wire as w
        from dtem.mesh import keys

        for r in self.tp.get(keys.status(self.mesh, mod), timeout=2.0):
            if not r.ok:
                continue
            st = w.decode(r.payload, (w.Status,), max_size=None)
            if st.last_sample_t is not None:
                self.rec.set_time("t", duration=st.last_sample_t)
            for name in ("receptors", "edges", "cross_edges"):
                if name in st.stats:
                    self.mods[mod].counts[name] = int(st.stats[name])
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
