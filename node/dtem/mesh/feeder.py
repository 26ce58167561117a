"""Feeding a mesh: publish a stream of samples to its nodes, without loss.

A :class:`Feeder` publishes ``(t, {modality: sample}, pose)`` steps to
``dtem/<m>/<mod>/samples`` and reads the nodes' progress
(``dtem/<m>/<mod>/progress``) for flow control:

- **lock-step** (``sync=True``, the default): each step's samples carry
  ``sync``, the number of activity lists each fed modality (and each of
  ``sync_with``, modalities someone else feeds in lock-step too, such as a
  landmark client) had published when it finished the previous step, and
  the feeder waits until every node has processed the step. The nodes then compute exactly
  :func:`dtem.core.fusion.run_fused` (with ``--clock source``).
- **windowed** (``sync=False``): at most ``window`` samples per node in flight;
  fusion then follows arrival order, as with live sensors. Without ``rate``
  the samples go out in :class:`~dtem.wire.Samples` batches of up to
  ``batch`` (one Zenoh message, one hand-over to the learner thread and one
  decoding per batch instead of per sample); a batch is sent when full and
  whenever the feeder is about to wait.

``rate`` paces the steps at that multiple of the stream's own time (``None``:
as fast as the mesh takes them). :meth:`Feeder.statuses` reads the fed nodes'
status (their clock, what they accepted and rejected), before and after a feed.
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from dtem import wire as w
from dtem.core.errors import DtemError, InputError
from dtem.core.types import Pose

from . import keys
from .transport import Closeable, Incoming, Publisher, Transport

__all__ = ["FeedError", "Feeder"]

log = logging.getLogger("dtem.mesh.feeder")


class FeedError(DtemError):
    """The mesh did not get ready, or stopped taking samples, in time."""


class Feeder:
    def __init__(
        self,
        transport: Transport,
        mesh: str,
        modalities: Sequence[str],
        *,
        sync: bool = True,
        window: int = 4096,
        rate: float | None = None,
        timeout: float = 30.0,
        batch: int = 256,
        sync_with: Sequence[str] = (),
    ) -> None:
        if not modalities:
            raise FeedError("no modalities to feed")
        self.tp = transport
        self.mesh = keys.check_name(mesh, "mesh")
        self.modalities = sorted(keys.check_name(m, "modality") for m in modalities)
        self.sync = sync
        # modalities someone else feeds (a landmark client) whose lists each
        # lock-step sample also waits for, so that fusing them is deterministic too
        self.sync_with = sorted(keys.check_name(m, "modality") for m in sync_with)
        self.window = max(1, window)
        self.rate = rate
        self.timeout = timeout
        # batching only where nothing waits on single samples: lock-step needs each
        # step processed before the next, a paced (live) stream wants it sent now
        live = sync or rate is not None
        self.batch = 1 if live else max(1, min(batch, w.MAX_BATCH, self.window))
        self._buf: dict[str, list[tuple[float, np.ndarray[Any, Any], Pose | None, int]]] = {}
        self._pubs: dict[str, Publisher] = {
            m: transport.publisher(keys.samples(mesh, m)) for m in self.modalities
        }
        self._q: queue.SimpleQueue[Incoming] = queue.SimpleQueue()
        self._sub: Closeable | None = transport.subscribe(keys.progress_all(mesh), self._q.put)
        self.progress: dict[str, w.Progress] = {}
        self._seq: dict[str, int] = {}  # next seq per modality
        self.published = 0
        self.steps = 0
        self._t0: tuple[float, float] | None = None  # (stream t, wall) of the first step

    # ------------------------------------------------------------- progress
    def _take(self, timeout: float) -> bool:
        """Read one progress message (waiting up to ``timeout``); False if none came."""
        try:
            s = self._q.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return False
        self._note(s)
        return True

    def _note(self, s: Incoming) -> None:
        try:
            p = w.decode(s.payload, (w.Progress,))
        except InputError as exc:
            log.warning("bad progress on %s: %s", s.key, exc)
            return
        if p.modality in self._pubs or p.modality in self.sync_with:
            self.progress[p.modality] = p

    def _drain_queue(self) -> None:
        while True:
            try:
                self._note(self._q.get_nowait())
            except queue.Empty:
                return

    def _wait(self, ok: Any, what: str, timeout: float | None = None) -> None:
        self.flush()
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        self._drain_queue()
        while not ok():
            left = deadline - time.monotonic()
            if left <= 0:
                raise FeedError(f"timed out waiting for {what}")
            self._take(min(left, 0.5))

    def sync_counts(self) -> dict[str, int]:
        """The lists each fed modality and each of ``sync_with`` has published
        so far, as far as the feeder knows: what a lock-step input waits for."""
        mods = [*self.modalities, *(m for m in self.sync_with if m in self.progress)]
        return {m: self.progress[m].lists for m in mods}

    def wait_progress(self, modality: str, samples: int, timeout: float | None = None) -> None:
        """Wait until the node of ``modality`` (fed, or in ``sync_with``)
        reports ``samples`` inputs processed."""

        def done() -> bool:
            p = self.progress.get(modality)
            return p is not None and p.samples >= samples

        self._wait(done, f"{modality} to process {samples} inputs", timeout)

    def wait_ready(self, *, storage: bool = False, timeout: float | None = None) -> None:
        """Wait until every fed modality has a node that matches our publisher and
        sees the other fed modalities (and, with ``storage``, a storage)."""
        mods = set(self.modalities)

        def ready() -> bool:
            for m in self.modalities:
                p = self.progress.get(m)
                if p is None or p.final or not self._pubs[m].matching:
                    return False
                if not (mods - {m}) <= set(p.peers) or (storage and not p.storage):
                    return False
            return True

        self._wait(ready, f"nodes of {self.modalities} to see each other", timeout)
        for m in self.modalities:
            seq = self.progress[m].seq
            self._seq[m] = 0 if seq is None else seq + 1
        log.info("mesh %s ready: %s", self.mesh, {m: self.progress[m].zid for m in mods})

    def statuses(self, timeout: float = 5.0) -> list[w.Status]:
        """The status of every node of the fed modalities (``dtem/<m>/<mod>/status``),
        in modality order; a node that does not answer in ``timeout`` is missing.
        Asked after :meth:`drain`, it counts every sample fed: a node answers
        status from its learner thread, after the inputs queued before."""
        self.flush()
        out: list[w.Status] = []
        for m in self.modalities:
            for r in self.tp.get(keys.status(self.mesh, m), timeout=timeout):
                if not r.ok:
                    continue
                try:
                    out.append(w.decode(r.payload, (w.Status,), max_size=None))
                except InputError as exc:
                    log.warning("bad status on %s: %s", r.key, exc)
        return out

    def _done(self, m: str, seq: int) -> bool:
        p = self.progress.get(m)
        return p is not None and p.seq is not None and p.seq >= seq

    # ------------------------------------------------------------- publishing
    def _pace(self, t: float) -> None:
        if self.rate is None:
            return
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = (t, now)
            return
        due = self._t0[1] + (t - self._t0[0]) / self.rate
        if due > now:
            time.sleep(due - now)  # pacing to the stream's clock, not waiting for discovery

    def publish(
        self, t: float, samples: Mapping[str, np.ndarray[Any, Any]], pose: Pose | None = None
    ) -> None:
        """Publish one step; returns when flow control allows the next. When
        batching, the step may stay in the feeder until its batch is full or the
        feeder waits (:meth:`flush` sends it at once)."""
        if self.sync and len(self.progress) < len(self.modalities):
            raise FeedError("lock-step feeding needs wait_ready() first")
        for m in self.modalities:
            self._seq.setdefault(m, 0)
        self._pace(t)
        sync = self.sync_counts() if self.sync else None
        sent: list[tuple[str, int]] = []
        for m in self.modalities:
            x = samples.get(m)
            if x is None:
                continue
            seq = self._seq[m]
            self._seq[m] = seq + 1
            if self.batch > 1:
                self._add(m, t, x, pose, seq)
            else:
                msg = w.Sample(t=t, x=x, pose=pose, seq=seq, sync=sync)
                self._pubs[m].put(w.encode(msg))
            sent.append((m, seq))
            self.published += 1
        self.steps += 1
        if self.sync:
            self._wait(lambda: all(self._done(m, s) for m, s in sent), f"step t={t}")
        else:
            for m, seq in sent:
                if seq - self.window >= 0 and not self._done(m, seq - self.window):
                    self._wait(lambda m=m, s=seq - self.window: self._done(m, s), f"{m} window")

    def _add(self, m: str, t: float, x: np.ndarray[Any, Any], pose: Pose | None, seq: int) -> None:
        buf = self._buf.setdefault(m, [])
        if buf:
            x0, p0 = buf[0][1], buf[0][2]
            # a batch holds rows of one shape and dtype, all with or all without a pose
            if x.shape != x0.shape or x.dtype != x0.dtype or (pose is None) != (p0 is None):
                self._flush(m)
                buf = self._buf.setdefault(m, [])
        buf.append((t, x, pose, seq))
        if len(buf) >= self.batch:
            self._flush(m)

    def _flush(self, m: str) -> None:
        buf = self._buf.pop(m, None)
        if not buf:
            return
        if len(buf) == 1:
            t, x, pose, seq = buf[0]
            self._pubs[m].put(w.encode(w.Sample(t=t, x=x, pose=pose, seq=seq)))
            return
        poses = None if buf[0][2] is None else np.array([r[2] for r in buf], dtype=np.float64)
        msg = w.Samples(
            t=np.array([r[0] for r in buf], dtype=np.float64),
            x=np.stack([np.asarray(r[1]) for r in buf]),
            pose=poses,
            seq=buf[0][3],
        )
        self._pubs[m].put(w.encode(msg))

    def flush(self) -> None:
        """Send the samples batched so far."""
        for m in list(self._buf):
            self._flush(m)

    def feed(
        self,
        stream: Iterable[tuple[float, Mapping[str, np.ndarray[Any, Any]], Pose | None]],
        *,
        progress: Any = None,
    ) -> int:
        """Publish every step of ``stream``, then :meth:`drain`; returns steps fed.
        ``progress`` is called with no argument after each step (a progress bar)."""
        n = 0
        for t, samples, pose in stream:
            self.publish(t, samples, pose)
            n += 1
            if progress is not None:
                progress()
        self.drain()
        return n

    def drain(self, timeout: float | None = None) -> None:
        """Wait until every node has processed everything published to it."""
        last = {m: s - 1 for m, s in self._seq.items() if s > 0}
        self._wait(lambda: all(self._done(m, s) for m, s in last.items()), "the nodes", timeout)

    def close(self) -> None:
        self.flush()
        if self._sub is not None:
            self._sub.close()
            self._sub = None
        for p in self._pubs.values():
            p.close()
        self._pubs.clear()
