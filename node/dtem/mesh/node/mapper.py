"""A mapper node: one modality's learner on the mesh.

Threads: transport callbacks only enqueue into one queue (or count a drop);
the peers' activity lists wait in a transport inbox instead (no callback per
list). One learner thread owns the learner and every counter, takes the
lists, and does all decoding, learning, publishing and replying. Nothing else touches that
state, so there are no locks around it; the counts the input callback keeps
(samples dropped under overload, samples lost in transit: :mod:`.intake`)
have their own lock.

This module holds the node's life and its loop; the concerns it calls are
apart: :mod:`.config` (flags, the learner protocol), :mod:`.sync` (lock-step
fusion as pure functions), :mod:`.landmarks`, :mod:`.outputs` (what it
publishes), :mod:`.reports` (its status and progress), :mod:`.snapshots`
(put, restore, confirm) and :mod:`.queryables` (map and status queries).

Inputs (``dtem/<m>/<mod>/samples``): samples, pre-computed events, landmarks.
Landmarks (ALGORITHM §6): a landmark input's label is mapped to a class
(:attr:`MapperNode.labels`, kept in the snapshot) and learned as an event of
similarity 1; the node's lists then carry each receptor's ``label``. Every node
remembers the labels other modalities' lists carry (:attr:`MapperNode.remote_labels`,
also kept in the snapshot) and annotates its own hypotheses with the strongest
label associated through cross edges (``landmark``, :meth:`MapperNode.landmark_of`).

Fusion: the other modalities' activity lists (``dtem/<m>/*/activity``) are
buffered and applied just before the next own input. A sample carrying
``sync`` (a lock-step feeder, see docs/architecture.md) waits until the named
numbers of lists have arrived, and exactly those are applied, in the order of
``(t, modality)``; with ``clock="source"`` each with its own time. That makes
the mesh compute :func:`dtem.core.fusion.run_fused`.
"""

from __future__ import annotations

import enum
import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from dtem import wire as w
from dtem.core import Learner, Params
from dtem.core.errors import InputError, SnapshotError, TimeOrderError
from dtem.core.types import Prediction, Update

from .. import keys
from ..transport import Closeable, Inbox, Incoming, IncomingQuery, Publisher, Transport
from . import landmarks, outputs, queryables, reports, snapshots, sync
from .config import LearnerLike, NodeConfig
from .intake import Intake

__all__ = ["MapperNode"]

log = logging.getLogger("dtem.mesh.node")


class _Kind(enum.IntEnum):
    INPUT = 0
    LIVE = 1
    MAP = 2
    STATUS = 3
    STOP = 4


LIST_POLL = 0.005
"""Seconds a node on the receipt clock with live peers waits at most before it
looks for their lists (they are stamped with the time it takes them)."""
LISTS_A_TURN = 1024
"""Most lists the learner thread takes from its inbox between two inputs."""
LIST_INBOX = 16_384
"""Lists the inbox holds (some 3 s of a peer's at 10 000 samples/s); when it is
full the link waits, as for any slow reader: a peer flooding its activity key
is slowed down (tests/test_chaos.py) instead of filling this node's memory."""


_Input = w.Sample | w.Samples | w.Event | w.Landmark
_INPUT_TYPES: tuple[type[_Input], ...] = (w.Sample, w.Samples, w.Event, w.Landmark)


class _Batch(NamedTuple):
    """A ``Samples`` message whose rows are in time order and none before the
    inputs ahead of it: learned in one call (:meth:`dtem.core.Learner.feed_samples`).
    Its rows share their arrival, so the peers' lists that go before one go
    before all: learning them one by one would fuse exactly the same."""

    t: float
    """Its newest row's time: what the next input is checked against."""
    msg: w.Samples
    sync: None = None


_Pending = w.Sample | w.SampleRow | w.Event | w.Landmark | _Batch


class MapperNode:
    """One modality's mapper on a mesh.

    ``start()`` restores (unless told not to), declares everything and starts
    the learner thread; ``stop()`` writes a final snapshot and leaves.
    """

    def __init__(
        self,
        transport: Transport,
        config: NodeConfig,
        *,
        params: Params | None = None,
        learner_factory: Callable[[Params | None, str], LearnerLike] | None = None,
        learner_loader: Callable[[bytes], LearnerLike] | None = None,
    ) -> None:
        keys.check_name(config.mesh, "mesh")
        keys.check_name(config.modality, "modality")
        self.tp = transport
        self.cfg = config
        self.params = params
        self._factory = learner_factory or (lambda p, m: Learner(p, modality=m))
        self._loader = learner_loader or Learner.from_bytes
        m, mod = config.mesh, config.modality
        self.zid = transport.zid
        self._q: queue.SimpleQueue[tuple[_Kind, Any]] = queue.SimpleQueue()
        self._handles: list[Closeable] = []
        self._lists: Inbox | None = None
        self._more_lists = False  # the last take left lists in the inbox
        self._lists_after = -math.inf  # the lists taken next arrived after this
        self._pubs: dict[str, Publisher] = {}
        self._key_maps = keys.stored_map(m, mod)
        self._thread: threading.Thread | None = None
        self._stopped = threading.Event()
        # counted by the input callback, on the transport's threads
        self._intake = Intake(config.max_payload)
        # ---- state owned by the learner thread
        self.learner: LearnerLike = self._factory(params, mod)
        self.restored = False
        self.labels: dict[str, int] = {}
        """Landmark label -> event class (a landmark node); persisted with snapshots."""
        self.remote_labels: landmarks.RemoteLabels = {}
        """Remote modality -> {receptor id: landmark label}, from their lists."""
        self._rec_label: dict[int, str] = {}  # own receptor id -> its landmark label
        self._last_list: dict[str, Any] | None = None  # fields of the last list published
        self.samples = 0
        self.events = 0
        self.lists_out = 0
        self.lists_in = 0
        self.predictions = 0
        self.snapshots = 0
        self.rejected: dict[str, int] = {}
        self.peers: dict[str, set[str]] = {}
        self.peers_seen: set[str] = set()
        self.last_event_t: float | None = None
        self.last_t: float | None = None  # last processed input time
        self._last_mono = time.monotonic()
        self._seq: int | None = None
        # (input, when the learner took it, when it arrived: monotonic)
        self._pending: deque[tuple[_Pending, float, float]] = deque()
        self._remote: dict[str, deque[sync.Remote]] = {}
        self._recv: sync.Received = {}
        self._synced: set[str] = set()  # modalities the last lock-step input named
        self._snap_mono: float | None = None
        self._start_mono = time.monotonic()
        self._rate: deque[tuple[float, int, int]] = deque(maxlen=16)
        self._since_progress = 0
        self._dirty = False

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Restore, declare publishers, subscribers, queryables and the liveliness
        token, then start the learner thread."""
        m, mod = self.cfg.mesh, self.cfg.modality
        if self.cfg.restore:
            self._restore()
        for name, key in (
            ("events", keys.events(m, mod)),
            ("activity", keys.activity(m, mod)),
            ("prediction", keys.prediction(m, mod)),
            ("progress", keys.progress(m, mod)),
            ("maps", self._key_maps),
        ):
            # activity lists are what other nodes wait for: never dropped (a peer
            # fuses them; dropped, 4-5 % went missing at 10 000 samples/s), but not
            # express either: Zenoh batches a list only while the link is busy, and
            # an express put is a write of its own, ~25 µs of this thread's time
            # with two subscribers, against ~2 µs (docs/reliability.md, "The
            # soak"). Progress stays express: it is what a lock-step feeder waits
            # for between steps. What only watchers read is droppable: one that
            # stops reading then loses some, rather than block this thread and
            # have Zenoh close the transport to it, with the samples in flight
            # on it if it is the feeder (docs/reliability.md, "Samples lost in
            # transit"). Snapshots must get through.
            self._pubs[name] = self.tp.publisher(
                key,
                express=name in ("progress",),
                droppable=name in ("events", "prediction", "progress"),
            )
        enq = self._q.put
        limit = self.cfg.max_queued

        intake = self._intake

        def on_input(s: Incoming) -> None:
            full = self._q.qsize() >= limit
            intake.arrived(s.payload, dropped=full)
            if not full:
                enq((_Kind.INPUT, (s, time.monotonic())))

        # the peers' lists are taken by the learner thread itself (_take_lists), not
        # handed over by a callback on a Zenoh thread: one list per event of each
        # peer (5 000/s at 10 000 samples/s), and a callback costs ~7 µs of CPU
        # a message; a list is applied only before the node's next input anyway
        self._lists = self.tp.inbox(keys.activity_all(m), LIST_INBOX)
        self._handles += [
            self._lists,
            self.tp.subscribe(keys.samples(m, mod), on_input),
            self.tp.serve(keys.live_map(m, mod), lambda q: enq((_Kind.MAP, q))),
            self.tp.serve(keys.status(m, mod), lambda q: enq((_Kind.STATUS, q))),
            self.tp.watch(keys.nodes_all(m), lambda k, a: enq((_Kind.LIVE, (k, a)))),
        ]
        self._handles.append(self.tp.token(keys.node_token(m, mod, self.zid)))
        self._thread = threading.Thread(target=self._loop, name=f"dtem-{mod}", daemon=True)
        self._thread.start()
        log.info("node %s/%s up (zid %s, clock %s)", m, mod, self.zid, self.cfg.clock)

    def stop(self, *, timeout: float = 30.0) -> None:
        """Write a final snapshot, undeclare everything and join the learner thread."""
        if self._thread is None:
            return
        self._q.put((_Kind.STOP, None))
        self._thread.join(timeout)
        self._thread = None
        for h in reversed(self._handles):
            h.close()
        self._handles.clear()
        for p in self._pubs.values():
            p.close()
        self._pubs.clear()

    @property
    def running(self) -> bool:
        return self._thread is not None and not self._stopped.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the learner thread has ended (after :meth:`stop`)."""
        return self._stopped.wait(timeout)

    # ----------------------------------------------------------------- restore
    def _restore(self) -> None:
        """The newest snapshot that loads; a bad one (damaged, hostile, of
        another modality) is logged and counted (``rejected["bad_snapshot"]``)
        and the versions before it are tried, newest first, so that one bad put
        to the maps key cannot keep a node from starting. None good: a new map."""
        key = self._key_maps
        if not self.tp.wait_queryable(key, self.cfg.restore_timeout):
            log.info("no storage answers %s: starting a new map", key)
            return
        if self._restore_from(key) or not self.rejected.get("bad_snapshot"):
            return
        for version in snapshots.older_versions(self.tp, key, self.cfg.restore_timeout):
            if self._restore_from(f"{key}?version={version}"):
                log.warning("restored %s from version %d, the newest good one", key, version)
                return
        log.error("no snapshot at %s could be restored: starting a new map", key)

    def _restore_from(self, selector: str) -> bool:
        for r in self.tp.get(selector, timeout=self.cfg.restore_timeout):
            if not r.ok:
                continue
            try:
                snap, lrn = snapshots.load(r.payload, self.cfg.modality, self._loader)
            except Exception as exc:  # typed errors expected; a loader's bug must not loop
                self.rejected["bad_snapshot"] = self.rejected.get("bad_snapshot", 0) + 1
                typed = isinstance(exc, InputError | SnapshotError)
                log.warning(
                    "bad snapshot at %s not restored (%s): %s",
                    selector,
                    "bad_snapshot" if typed else type(exc).__name__,
                    exc,
                    exc_info=not typed,
                )
                continue
            self.learner = lrn
            self.labels = dict(snap.header.labels)
            self.remote_labels = {
                mod: {int(i): lab for i, lab in ids.items()}
                for mod, ids in snap.header.remote_labels.items()
            }
            self._rec_label = landmarks.receptor_labels(lrn, self.labels)
            self.samples = snap.header.samples
            self.last_t = snap.header.t
            self.events = int(snap.header.counts.get("events", 0))
            self.restored = True
            log.info("restored %s: %s", selector, lrn.stats())
            return True
        return False

    def landmark_of(self, receptor: int) -> tuple[str, float] | None:
        """The landmark label of own receptor ``receptor`` and its weight ω
        (:func:`.landmarks.landmark_of`); None if none."""
        return landmarks.landmark_of(
            self.learner, self.remote_labels, receptor, self.cfg.landmark_reach
        )

    # ----------------------------------------------------------------- the loop
    def _loop(self) -> None:
        try:
            while True:
                try:
                    kind, item = self._q.get(timeout=self._wake_in())
                except queue.Empty:
                    kind, item = None, None
                if kind is _Kind.STOP:
                    break
                self._take_lists()  # before the input: lists that came first go first
                if kind is not None:
                    self._handle(kind, item)
                self._advance()
                if self._q.empty():
                    if self._dirty:
                        self._publish_progress()
                    self._timers()
                elif self._since_progress >= self.cfg.progress_every:
                    self._publish_progress()
            self._take_lists()
            self._advance(force=True)
            self._final()
        except Exception:  # the thread must not die silently
            log.exception("learner thread failed")
            raise
        finally:
            self._stopped.set()

    def _wake_in(self) -> float:
        if self._more_lists:
            return 0.0
        now = time.monotonic()
        wake = self.cfg.heartbeat
        # lists wake nothing (_take_lists): an input waiting for lists (lock-step)
        # looks for them every ms, a receipt clock node every LIST_POLL seconds
        if self._pending:
            wake = min(wake, 0.001)
        if self.cfg.clock == "receipt":
            if self.peers:
                wake = min(wake, LIST_POLL)
            na = self.learner.next_anticipation
            if na is not None and self.last_t is not None:
                wake = min(wake, max(0.0, (na - self.last_t) - (now - self._last_mono)))
        return max(wake, 0.0005)

    def _handle(self, kind: _Kind, item: Any) -> None:
        if kind is _Kind.INPUT:
            self._on_input(*item)
        elif kind is _Kind.LIVE:
            self._on_live(*item)
        elif kind is _Kind.MAP:
            queryables.answer(item, self._on_map)
        elif kind is _Kind.STATUS:
            # the node's own key, not the query's: `dtem/M/*/status` gets one reply a node
            key = keys.status(self.cfg.mesh, self.cfg.modality)
            queryables.answer(item, lambda q: q.reply(key, w.encode(self.status())))

    # ----------------------------------------------------------------- inputs
    def _reject(self, reason: str, detail: str, key: str) -> None:
        n = self.rejected.get(reason, 0) + 1
        self.rejected[reason] = n
        if n <= 10 or n % 1000 == 0:
            log.warning("rejected input on %s (%s, #%d): %s", key, reason, n, detail)
        self._dirty = True

    def _on_input(self, s: Incoming, arrived: float) -> None:
        if s.delete:
            return
        try:
            msg = w.decode_input(s.payload, _INPUT_TYPES, max_size=self.cfg.max_payload)
        except InputError as exc:
            self._reject(exc.reason, str(exc), s.key)
            self._done_input(None)
            return
        now = time.monotonic()
        if not isinstance(msg, w.Samples):
            self._queue_input(msg, now, arrived, s.key)
            return
        last = self._pending[-1][0].t if self._pending else self.last_t
        t = msg.t
        if (
            self.cfg.clock == "source"  # receipt: anticipation runs after each row
            and (last is None or t[0] >= last)
            and bool(np.all(t[1:] >= t[:-1]))
        ):
            self._pending.append((_Batch(float(t[-1]), msg), now, arrived))
            return
        for row in _rows(msg):
            self._queue_input(row, now, arrived, s.key)

    def _queue_input(self, msg: _Pending, now: float, arrived: float, key: str) -> None:
        # against the newest input that may still be learned (a queued one, or the
        # last one the learner took): a rejected input never moves this clock
        last = self._pending[-1][0].t if self._pending else self.last_t
        if last is not None and msg.t < last:
            why = f"time went backwards: {msg.t!r} after {last!r}"
            self._reject(TimeOrderError.reason, why, key)
            self._done_input(getattr(msg, "seq", None))
            return
        self._pending.append((msg, now, arrived))

    def _take_lists(self) -> None:
        """Handle the lists that came, at most :data:`LISTS_A_TURN`; more waiting
        make the loop turn again at once (a flood of lists must not starve the
        inputs, nor the inputs the lists)."""
        if self._lists is None:
            return
        own = keys.activity(self.cfg.mesh, self.cfg.modality)
        before = time.monotonic()
        got = self._lists.take(LISTS_A_TURN)
        after = self._lists_after
        for s in got:
            if s.key != own:
                self._on_remote(s, after)
        self._more_lists = len(got) == LISTS_A_TURN
        if not self._more_lists:  # the inbox was empty at some moment after `before`
            self._lists_after = before

    def _on_remote(self, s: Incoming, after: float) -> None:
        if s.delete:
            return
        try:
            msg = w.decode_list(s.payload, max_size=self.cfg.max_payload)
            if (
                msg.modality == self.cfg.modality
                or keys.activity(self.cfg.mesh, msg.modality) != s.key
            ):
                raise w.MessageError(f"list of {msg.modality!r} published on {s.key}")
        except InputError as exc:
            self._reject(exc.reason, str(exc), s.key)
            return
        n = sync.count_list(self._recv, msg.modality, msg.zid, msg.seq)
        if msg.seq != n:
            log.warning("list %s#%d from %s after %d lists", msg.modality, msg.seq, msg.zid, n)
        landmarks.note_remote_labels(self.remote_labels, msg)
        self.lists_in += 1
        self.peers_seen.add(msg.modality)
        remote = sync.Remote(msg, self._stream_now(), after)
        self._remote.setdefault(msg.modality, deque()).append(remote)

    def _stream_now(self) -> float | None:
        if self.last_t is None:
            return None
        return self.last_t + (time.monotonic() - self._last_mono)

    def _ready(self, msg: _Pending) -> bool:
        return sync.ready(getattr(msg, "sync", None), self.cfg.modality, self._recv)

    def _advance(self, *, force: bool = False) -> None:
        """Process the pending inputs that may go (all of them with ``force``)."""
        while self._pending:
            msg, since, arrived = self._pending[0]
            if not (force or self._ready(msg)):
                if time.monotonic() - since < self.cfg.sync_timeout:
                    break
                self._reject("sync_timeout", f"lists {msg.sync} not all arrived", "sync")
            self._pending.popleft()
            self._apply_remote(getattr(msg, "sync", None), arrived=arrived)
            self._process(msg)
        # with the source clock a list may wait for the next own input (it carries
        # its own time); applying it earlier could put it before an input of its
        # own time, which the fused semantics forbid
        if not self._pending and self._remote and self.cfg.clock == "receipt":
            self._apply_remote(None, idle=True)

    def _apply_remote(
        self, counts: dict[str, int] | None, *, idle: bool = False, arrived: float | None = None
    ) -> None:
        """Feed the buffered lists :func:`.sync.take_lists` picks for an input
        carrying ``counts`` (None: not lock-step) that ``arrived`` then, in
        ``(t, modality)`` order."""
        batch, self._synced = sync.take_lists(
            self._remote, counts, self._synced, idle=idle, arrived=arrived
        )
        for r in batch:
            t = r.msg.t if self.cfg.clock == "source" else r.t_receipt
            try:
                self.learner.feed_remote(r.msg.modality, r.msg.hypotheses, t)
            except InputError as exc:
                self._reject(exc.reason, str(exc), keys.activity(self.cfg.mesh, r.msg.modality))

    def _process(self, msg: _Pending) -> None:
        if isinstance(msg, _Batch):
            self._process_batch(msg.msg)
            return
        lrn = self.learner
        try:
            if isinstance(msg, w.Sample | w.SampleRow):
                u = lrn.feed_sample(msg.t, msg.x, msg.pose)
            elif isinstance(msg, w.Event):
                u = lrn.feed_event(msg.t, msg.cls, msg.similarity, msg.pose)
            else:
                cls = self.labels.get(msg.label, len(self.labels))
                u = lrn.feed_event(msg.t, cls, 1.0, msg.pose)
                self.labels.setdefault(msg.label, cls)  # only once the learner took it
                if u.created is not None:
                    self._rec_label[u.created] = msg.label
                u = landmarks.led_by_label(lrn, u, msg.label, self._rec_label)
        except InputError as exc:
            self._reject(exc.reason, str(exc), keys.samples(self.cfg.mesh, self.cfg.modality))
            self._done_input(getattr(msg, "seq", None))
            return
        self.samples += 1
        self.last_t = msg.t
        self._last_mono = time.monotonic()
        if u is not None:
            self._publish_update(u)
        self._done_input(getattr(msg, "seq", None))
        if self.cfg.clock == "receipt":
            self._anticipate()

    def _process_batch(self, b: w.Samples) -> None:
        try:
            updates = self.learner.feed_samples(b.t, b.x, b.pose)
        except InputError:  # it changed nothing: each row alone, the bad ones rejected
            for row in _rows(b):
                self._process(row)
            return
        n = b.t.size
        self.samples += n
        self.last_t = float(b.t[-1])
        self._last_mono = time.monotonic()
        for u in updates:
            self._publish_update(u)
        self._done_input(None if b.seq is None else b.seq + n - 1, n)

    def _done_input(self, seq: int | None, inputs: int = 1) -> None:
        if seq is not None:
            self._seq = seq if self._seq is None else max(self._seq, seq)
        self._since_progress += inputs
        self._dirty = True

    def _publish_update(self, u: Update) -> None:
        # the event goes first: consumers (the dashboard) pair each list with the
        # event before it, and Zenoh keeps the order (same priority; the express
        # list flushes the event)
        m = self.cfg.modality
        self.events += 1
        self.last_event_t = u.t
        lst = outputs.list_fields(u, m, self.zid, self.lists_out, self._rec_label, self.landmark_of)
        self._pubs["events"].put(w.pack(w.Event, outputs.event_fields(u, m, self.events)))
        self._pubs["activity"].put(w.pack(w.ActivityList, lst))
        self._last_list = lst
        self.lists_out += 1
        for p in u.imagined:
            self._publish_prediction(p)

    @property
    def last_list(self) -> w.ActivityList | None:
        """The last activity list this node published."""
        if self._last_list is None:
            return None
        return w.ActivityList.model_validate(self._last_list)

    def _publish_prediction(self, p: Prediction) -> None:
        self.predictions += 1
        fields = outputs.prediction_fields(p, self.cfg.modality)
        self._pubs["prediction"].put(w.pack(w.Prediction, fields))

    def _anticipate(self) -> None:
        now = self._stream_now()
        if now is None:
            return
        while (p := self.learner.anticipate(now)) is not None:
            self._publish_prediction(p)

    # ----------------------------------------------------------------- discovery
    def _on_live(self, key: str, alive: bool) -> None:
        node = keys.node_of(key)
        if node is None:
            return
        mod, zid = node
        if zid == self.zid:
            return
        zs = self.peers.setdefault(mod, set())
        if alive:
            if zid not in zs:
                log.info("peer %s (%s) is up", mod, zid)
            zs.add(zid)
            self.peers_seen.add(mod)
        else:
            zs.discard(zid)
            log.info("peer %s (%s) is gone", mod, zid)
            if not zs:
                del self.peers[mod]
                self._synced.discard(mod)
        self._publish_progress()

    # ----------------------------------------------------------------- outputs
    def _publish_progress(self, *, final: bool = False) -> None:
        self._dirty = False
        self._since_progress = 0
        pub = self._pubs.get("progress")
        if pub is None:
            return
        progress = reports.progress(
            self,
            seq=self._seq,
            intake=self._intake.counts(),
            queued=len(self._pending),
            storage=self._pubs["maps"].matching,
            final=final,
        )
        pub.put(w.encode(progress))

    def _timers(self) -> None:
        now = time.monotonic()
        if self.cfg.clock == "receipt":
            self._anticipate()
        if not self._rate or now - self._rate[-1][0] >= self.cfg.heartbeat:
            self._rate.append((now, self.samples, self.events))
            self._publish_progress()
        every = self.cfg.snapshot_every
        if every is not None:
            last = self._snap_mono if self._snap_mono is not None else self._start_mono
            if now - last >= every:
                self.put_snapshot()

    def snapshot(self) -> w.Snapshot:
        """The learner's snapshot, with the landmark maps in its header."""
        return snapshots.snapshot_message(
            self.cfg.mesh,
            self.cfg.modality,
            self.learner,
            t=self.last_t,
            samples=self.samples,
            labels=self.labels,
            remote_labels=self.remote_labels,
        )

    def put_snapshot(self) -> w.Snapshot:
        t0 = time.perf_counter()
        snap = self.snapshot()
        payload = w.encode(snap)
        t1 = time.perf_counter()
        self._pubs["maps"].put(payload)
        self.snapshots += 1
        self._snap_mono = time.monotonic()
        # the learner thread waits for both: what a sample arriving now waits
        log.info(
            "snapshot put to %s (%s; %.1f MB, encoded in %.0f ms, put in %.0f ms)",
            self._key_maps, snap.header.counts, len(payload) / 1e6,
            (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3,
        )  # fmt: skip
        return snap

    def _final(self) -> None:
        snap = self.put_snapshot()
        self._publish_progress(final=True)
        # make sure a storage has it before the session goes away
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            for r in self.tp.get(f"{self._key_maps}?meta=1", timeout=1.0):
                if not r.ok:
                    continue
                if snapshots.confirms(r.payload, snap.header.created):
                    log.info("final snapshot stored")
                    return
            if not self._pubs["maps"].matching:
                break
        log.warning("final snapshot of %s not confirmed by a storage", self._key_maps)

    def status(self) -> w.Status:
        """What the status queryable answers (:func:`.reports.status`)."""
        return reports.status(
            self,
            rate=self._rate,
            intake=self._intake.counts(),
            uptime=time.monotonic() - self._start_mono,
            snapshot_age=None if self._snap_mono is None else time.monotonic() - self._snap_mono,
            queued=len(self._pending),
        )

    def _on_map(self, q: IncomingQuery) -> None:
        queryables.answer_map(
            q,
            keys.live_map(self.cfg.mesh, self.cfg.modality),
            self.learner,
            modality=self.cfg.modality,
            t=self.last_t,
            snapshot=self.snapshot,
            put_snapshot=self.put_snapshot,
        )


def _rows(msg: w.Samples) -> list[w.SampleRow]:
    """A batch's rows as single samples."""
    poses: list[Any] = [None] * msg.t.size if msg.pose is None else msg.pose.tolist()
    s0 = msg.seq
    return [
        w.SampleRow(
            t, msg.x[i], None if p is None else (p[0], p[1], p[2]), None if s0 is None else s0 + i
        )
        for i, (t, p) in enumerate(zip(msg.t.tolist(), poses, strict=True))
    ]
