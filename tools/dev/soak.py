"""A soak of the mesh: store, two nodes and a feeder as real processes (a developer tool).

    python tools/dev/soak.py [--minutes 10] [--rate 10000] [--log LOG] [--modalities A,B]

Starts ``dtem store`` and one ``dtem node`` per modality as processes of
their own, and a feeder process, all over Zenoh on loopback (multicast
scouting off, one free port). The feeder loops a real log at a fixed rate
(samples per second to each node: each step of the log is one sample per
modality), shifting its clock by the log's length on every pass so that time
never goes back, for ``--minutes``; then it waits until the nodes have
processed what it sent. While it runs, this process samples every process's
RSS and CPU time and the nodes' status every ``--every`` seconds.

It prints one JSON document on stdout (progress on stderr):

- per process (store, each node, the feeder): RSS at the start of the feed
  and at its end, and the RSS slope (MB/min, least squares over the samples
  after ``--warmup``, which is at least the first pass of the log), CPU
  seconds used;
- per node: samples sent and learned, lost (sent - learned), inputs rejected
  by reason (bad messages counted; ``overload`` and ``lost_in_transit`` in
  samples), unaccounted (lost but counted under no reason: the target is 0),
  snapshots written, the map's size over time (a looped log should stop
  adding places after its first pass);
- the store's status (puts stored, puts failed by reason);
- per modality and minute: p50 / p99 / max latency from a sample's due time
  to the activity list its event caused (the feeder subscribes to the nodes'
  activity keys and matches a list to its sample by the stream time ``t``,
  unique per sample; its receipt time is taken in the feeder's own Zenoh
  callback, so it carries at most the feeder's own sending burst of GIL
  wait), and how many samples caused a list;
- the feeder's achieved rate and how far it fell behind its schedule, and
  the load average of the machine at the start and the end.

At 10 000 samples/s the feeder sends ``samples`` batches of ``--batch`` (50:
200 messages/s a node, as a driver of a fast sensor would); ``--batch 1``
sends every sample as a message of its own. A sample's latency is counted
from its due time (when a sensor at ``--rate`` took it), so it includes the
wait for its batch and any lag of the feeder.

Laser nodes run scan verification (``dtem.core.recognition``) and handle some
170 scans/s; ``--recognition off`` (the default here) runs them on the same
parameters without it: the only way a node comes near 10 000 samples/s (what
it reaches on a given machine is what the report shows).
Give ``--recognition on`` with a rate a verifying node sustains (e.g. 100).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from array import array
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import psutil

__all__ = ["cpu_seconds", "main", "run_soak", "slope_mb_per_min"]

DEFAULT_LOG = (
    Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "carmen"
    / "freiburg-079-corrected.log.gz"
)  # fmt: skip


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rss_mb(pid: int) -> float | None:
    try:
        return float(psutil.Process(pid).memory_info().rss) / 2**20
    except psutil.Error:  # gone
        return None


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of every thread of ``pid``."""
    try:
        t = psutil.Process(pid).cpu_times()
    except psutil.Error:
        return None
    return float(t.user + t.system)


def slope_mb_per_min(samples: list[tuple[float, float]], after: float) -> float | None:
    """Least-squares slope (MB/min) of ``(seconds, MB)`` samples taken at or after ``after``."""
    import numpy as np

    pts = [(t, mb) for t, mb in samples if t >= after]
    if len(pts) < 3:
        return None
    t, mb = np.array(pts).T
    return float(np.polyfit(t / 60.0, mb, 1)[0])


def _percentiles(values: Sequence[float]) -> dict[str, Any]:
    import numpy as np

    if not values:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    a = np.array(values) * 1000.0
    return {
        "n": len(values),
        "p50_ms": round(float(np.percentile(a, 50)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
        "max_ms": round(float(a.max()), 3),
    }


# ----------------------------------------------------------------- the feeder process


def _feeder(cfg: dict[str, Any]) -> int:
    """The feeder child: loop the log at ``rate`` steps/s for ``seconds``, time
    every sample's activity list, wait for the nodes, print a JSON report."""
    import msgpack
    import numpy as np
    from dtem.tools.publish import log_steps

    from dtem import wire as w
    from dtem.mesh import keys
    from dtem.mesh.feeder import Feeder
    from dtem.mesh.session import loopback_options, open_session
    from dtem.mesh.transport import Incoming, ZenohTransport

    sys.setswitchinterval(0.0005)  # the activity callback waits less for the GIL
    mesh, mods, rate = cfg["mesh"], list(cfg["modalities"]), float(cfg["rate"])
    batch = max(1, min(int(cfg.get("batch", 1)), w.MAX_BATCH))
    steps = [(t, xs) for t, xs, _ in log_steps(cfg["log"], mods)]
    ts = np.array([t for t, _ in steps])
    gap = float(np.median(np.diff(ts))) if len(ts) > 1 else 1.0
    period = float(ts[-1] - ts[0]) + gap  # a pass of the log, in its own time
    # each sample once in wire form: the hot loop only packs t and seq around it
    wire = [{m: w.Sample(t=t, x=xs[m]).model_dump()["x"] for m in mods} for t, xs in steps]
    n = len(steps)

    def message(m: str, k: int, c: int) -> bytes:
        """Samples ``k .. k+c-1`` of modality ``m``: a ``sample``, or a ``samples`` batch."""
        rows = [((k + i) % n, (k + i) // n) for i in range(c)]
        if c == 1:
            j, lap = rows[0]
            return bytes(
                msgpack.packb(
                    {"v": w.SCHEMA_VERSION, "type": "sample", "t": steps[j][0] + lap * period,
                     "x": wire[j][m], "seq": k}
                )
            )  # fmt: skip
        t = np.array([steps[j][0] + lap * period for j, lap in rows], dtype="<f8")
        x0 = wire[rows[0][0]][m]
        x = {
            "dtype": x0["dtype"],
            "shape": [c, *x0["shape"]],
            "data": b"".join(wire[j][m]["data"] for j, _ in rows),
        }
        t_wire = {"dtype": "<f8", "shape": [c], "data": t.tobytes()}
        return bytes(
            msgpack.packb({"v": w.SCHEMA_VERSION, "type": "samples", "t": t_wire, "x": x, "seq": k})
        )

    tp = ZenohTransport(open_session(loopback_options(int(cfg["port"]))))
    ready = Feeder(tp, mesh, mods, sync=False)
    ready.wait_ready(storage=True, timeout=120)
    ready.close()
    pubs = {m: tp.publisher(keys.samples(mesh, m)) for m in mods}
    lists: queue.SimpleQueue[tuple[bytes, float]] = queue.SimpleQueue()
    subs: list[Any] = [
        tp.subscribe(keys.activity(mesh, m), lambda s: lists.put((s.payload, time.monotonic())))
        for m in mods
    ]
    progress: dict[str, int] = {}
    accounted: dict[str, int] = {}  # samples learned or counted as rejected or lost

    def on_progress(s: Incoming) -> None:
        try:
            p = msgpack.unpackb(s.payload)
            m = p.get("modality")
            if m in pubs and p.get("seq") is not None:
                progress[m] = max(progress.get(m, -1), int(p["seq"]))
            if m in pubs:
                accounted[m] = max(accounted.get(m, 0), int(p["samples"]) + int(p["rejected"]))
        except Exception:  # a bad message is no progress
            pass

    subs.append(tp.subscribe(keys.progress_all(mesh), on_progress))

    # a sample's due time (when a sensor at `rate` would have taken it) by its t
    due_at: dict[float, float] = {}
    order: deque[tuple[float, float]] = deque()  # (due time, t) to forget old samples
    # latencies of the minutes still open, as compact arrays; a minute is summed
    # up and let go once its last list is due (30 s after it ends), so the
    # feeder's memory stays bounded however long it runs
    lat: dict[str, dict[int, array[float]]] = {m: {} for m in mods}
    done: dict[str, dict[int, dict[str, Any]]] = {m: {} for m in mods}
    unmatched = dict.fromkeys(mods, 0)

    def close_minutes(before: int) -> None:
        for m in mods:
            for minute in [i for i in lat[m] if i < before]:
                done[m][minute] = _percentiles(lat[m].pop(minute))

    def take_lists(t0: float) -> None:
        while True:
            try:
                payload, at = lists.get_nowait()
            except queue.Empty:
                return
            raw = msgpack.unpackb(payload)
            m, t = raw.get("modality"), raw.get("t")
            due = due_at.get(t) if isinstance(t, float) else None
            if m not in lat:
                continue
            if due is None:
                unmatched[m] += 1
                continue
            lat[m].setdefault(int((due - t0) // 60), array("d")).append(at - due)

    print(json.dumps({"ready": time.time()}), flush=True)
    cpu0 = time.process_time()
    seconds = float(cfg["seconds"])
    total = int(seconds * rate)
    t0 = time.monotonic()
    k = 0
    behind = 0.0
    while k < total:
        now = time.monotonic()
        due = min(total, int((now - t0) * rate) + 1)  # samples taken by now
        while due - k >= batch or (due == total and k < total):
            c = min(batch, total - k)
            for i in range(c):
                j, lap = (k + i) % n, (k + i) // n
                t = steps[j][0] + lap * period
                due_at[t] = t0 + (k + i) / rate
                order.append((due_at[t], t))
            for m in mods:
                pubs[m].put(message(m, k, c))
            k += c
        behind = max(behind, time.monotonic() - (t0 + k / rate))
        while order and order[0][0] < now - 30.0:  # a list 30 s late is no match
            due_at.pop(order.popleft()[1], None)
        take_lists(t0)
        close_minutes(int((now - t0 - 30.0) // 60))
        pause = t0 + (k + batch) / rate - time.monotonic()  # the next batch is full then
        if pause > 0:
            time.sleep(min(pause, 0.002))
    elapsed = time.monotonic() - t0
    # the nodes' queues: wait until each has processed the last sample sent, or
    # has learned or counted as many as were sent (the last batch may be dropped)
    deadline = time.monotonic() + float(cfg.get("drain", 120))

    def drained() -> bool:
        return all(progress.get(m, -1) >= total - 1 or accounted.get(m, 0) >= total for m in mods)

    while time.monotonic() < deadline and not drained():
        take_lists(t0)
        time.sleep(0.01)
    drain_s = time.monotonic() - t0 - elapsed
    time.sleep(0.5)  # the lists of the last samples
    take_lists(t0)
    close_minutes(1 << 30)
    for h in subs:
        h.close()
    for p in pubs.values():
        p.close()
    tp.close()
    report = {
        "sent": dict.fromkeys(mods, total),
        "steps_per_pass": n,
        "pass_seconds_of_log": round(period, 3),
        "batch": batch,
        "seconds": round(elapsed, 3),
        "rate_achieved": round(total / elapsed, 1),
        "behind_max_s": round(behind, 3),
        "drained": drained(),
        "drain_s": round(drain_s, 3),
        "latency": {m: {str(i): v for i, v in sorted(done[m].items())} for m in mods},
        "lists_unmatched": unmatched,
        "cpu_s": round(time.process_time() - cpu0, 1),
    }
    print(json.dumps({"report": report}), flush=True)
    return 0


# ----------------------------------------------------------------- the soak


class _Procs:
    """Child processes with their logs, ended by PID (SIGTERM, then SIGKILL)."""

    def __init__(self, logdir: Path, endpoint: str) -> None:
        self.logdir = logdir
        self.endpoint = endpoint
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[Any] = []

    def spawn(self, name: str, module: str, args: list[str], *, stdout_pipe: bool = False) -> Any:
        logf = open(self.logdir / f"{name}.log", "wb")  # noqa: SIM115 (closed in stop)
        self._logs.append(logf)
        p = subprocess.Popen(
            [sys.executable, "-m", module, *args],
            stdout=subprocess.PIPE if stdout_pipe else logf,
            stderr=logf if stdout_pipe else subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            start_new_session=True,
        )
        self.procs[name] = p
        return p

    def tail(self, name: str) -> str:
        p = self.logdir / f"{name}.log"
        return p.read_text(errors="replace")[-1500:] if p.is_file() else ""

    def check(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None and name != "feeder":
                raise RuntimeError(f"{name} exited (code {p.returncode}): {self.tail(name)}")

    def stop(self) -> dict[str, int | None]:
        """Stop the store last, so that it stores the nodes' final snapshots."""
        codes: dict[str, int | None] = {}
        last = [n for n in self.procs if n == "store"]
        for group in ([n for n in self.procs if n != "store"], last):
            for n in group:
                if self.procs[n].poll() is None:
                    self.procs[n].send_signal(signal.SIGTERM)
            for n in group:
                try:
                    codes[n] = self.procs[n].wait(60)
                except subprocess.TimeoutExpired:
                    self.procs[n].kill()
                    codes[n] = self.procs[n].wait(10)
        for f in self._logs:
            f.close()
        return codes


def run_soak(
    *,
    log: Path,
    modalities: list[str],
    rate: float,
    batch: int = 1,
    minutes: float,
    recognition: bool,
    every: float = 10.0,
    warmup: float = 60.0,
    snapshot_every: float = 30.0,
    drain: float = 900.0,
    workdir: Path,
    say: Callable[[str], None] = lambda _: None,
) -> dict[str, Any]:
    """Run the soak (see the module docstring); return its report."""
    from dtem.tools.publish import splitter

    from dtem import wire as w
    from dtem.core import Params
    from dtem.mesh import keys
    from dtem.mesh.session import loopback_options, open_session
    from dtem.mesh.transport import ZenohTransport

    names = [splitter(s)[0] for s in modalities]
    mesh = f"soak{os.getpid()}"
    port = _free_port()
    ep = f"tcp/127.0.0.1:{port}"
    base = Params()
    params = {
        "modalities": {
            m: base.modality(m).model_dump(mode="json")
            | ({} if recognition else {"recognition": None})
            for m in names
        }
    }
    params_file = workdir / "params.json"
    params_file.write_text(json.dumps(params), encoding="utf-8")
    load_start = os.getloadavg()

    tp = ZenohTransport(open_session(loopback_options(port, listen=True)))
    procs = _Procs(workdir, ep)
    up: set[str] = set()
    cond = threading.Condition()

    def on_live(key: str, alive: bool) -> None:
        with cond:
            (up.add if alive else up.discard)("store" if "@stores" in key else key.split("/")[3])
            cond.notify_all()

    watches = [tp.watch(keys.nodes_all(mesh), on_live), tp.watch(keys.stores_all(mesh), on_live)]
    done_in: dict[str, int] = {}  # inputs each node has processed, from its progress

    def on_progress(s: Any) -> None:
        with contextlib.suppress(Exception):  # a bad message is no progress
            p = w.decode(s.payload, (w.Progress,))
            done_in[p.modality] = max(done_in.get(p.modality, 0), p.samples)

    watches.append(tp.subscribe(keys.progress_all(mesh), on_progress))
    z = ["--connect", ep]
    try:
        db = str(workdir / "maps.db")
        procs.spawn("store", "dtem.tools.store_cmd", ["--mesh", mesh, "--db", db, *z])
        for m in names:
            procs.spawn(
                m,
                "dtem.tools.node_cmd",
                ["--mesh", mesh, "--modality", m, "--no-restore", "--params", str(params_file),
                 "--snapshot-every", str(snapshot_every), *z],
            )  # fmt: skip
        deadline = time.monotonic() + 180
        with cond:
            while not {"store", *names} <= up:
                procs.check()
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the mesh did not come up: {sorted(up)}")
                cond.wait(0.5)
        say(f"mesh {mesh} up on {ep}: store, nodes {names}")
        feeder_cfg = {
            "mesh": mesh, "port": port, "log": str(log), "modalities": modalities,
            "rate": rate, "batch": batch, "seconds": minutes * 60.0, "drain": drain,
        }  # fmt: skip
        feeder = procs.spawn(
            "feeder", "dtem.tools.dev.soak", ["--feeder", json.dumps(feeder_cfg)], stdout_pipe=True
        )
        lines: queue.SimpleQueue[dict[str, Any] | None] = queue.SimpleQueue()

        def read_feeder() -> None:
            assert feeder.stdout is not None
            for line in feeder.stdout:
                with contextlib.suppress(ValueError):  # a line of its own logging
                    lines.put(json.loads(line))
            lines.put(None)

        threading.Thread(target=read_feeder, daemon=True).start()
        first = lines.get(timeout=300)
        if first is None or "ready" not in first:
            raise RuntimeError(f"the feeder did not start: {procs.tail('feeder')}")
        say(f"feeding {rate:g} samples/s to each of {names} for {minutes:g} min")

        pids = {name: p.pid for name, p in procs.procs.items()}
        rss: dict[str, list[tuple[float, float]]] = {n: [] for n in pids}
        cpu0 = {n: cpu_seconds(pid) for n, pid in pids.items()}
        growth: dict[str, list[dict[str, Any]]] = {m: [] for m in names}
        t0 = time.monotonic()
        done = threading.Event()

        def status(m: str, timeout: float) -> w.Status | None:
            for r in tp.get(keys.status(mesh, m), timeout=timeout):
                if r.ok:
                    return w.decode(r.payload, (w.Status,), max_size=None)
            return None

        def poll_status() -> None:
            # a node answers status after the inputs queued before the query, so
            # under a backlog it answers late: asked here, off the RSS sampling
            while not done.is_set():
                for m in names:
                    asked = time.monotonic() - t0
                    st = status(m, every)
                    if st is not None:
                        late = round(time.monotonic() - t0 - asked, 2)
                        growth[m].append(
                            {"s": round(asked, 1), "answered_in_s": late,
                             "samples": st.samples, "queued": st.queued,
                             "receptors": st.stats.get("receptors"), "edges": st.stats.get("edges"),
                             "rejected": sum(st.rejected.values())}
                        )  # fmt: skip
                done.wait(every)

        backlog: dict[str, list[tuple[float, int]]] = {m: [] for m in names}

        def sample() -> None:
            at = time.monotonic() - t0
            for n, pid in pids.items():
                mb = _rss_mb(pid)
                if mb is not None:
                    rss[n].append((round(at, 2), round(mb, 2)))
            # samples sent by now (the feeder keeps to its schedule) not yet processed
            sent = int(min(at, minutes * 60.0) * rate)
            for m in names:
                backlog[m].append((round(at, 1), max(0, sent - done_in.get(m, 0))))

        poller = threading.Thread(target=poll_status, daemon=True)
        poller.start()
        report: dict[str, Any] | None = None
        sample()
        nxt = every
        while report is None:
            try:
                msg = lines.get(timeout=max(0.0, nxt - (time.monotonic() - t0)))
            except queue.Empty:
                procs.check()
                sample()
                last = {m: growth[m][-1] if growth[m] else None for m in names}
                rss_now = {n: v[-1][1] for n, v in rss.items() if v}
                behind = {m: v[-1][1] for m, v in backlog.items() if v}
                say(f"{time.monotonic() - t0:.0f} s: RSS {rss_now} MB; backlog {behind}; "
                    f"map {last}; load {os.getloadavg()[0]:.2f}")  # fmt: skip
                nxt += every
                continue
            if msg is None:
                raise RuntimeError(f"the feeder ended without a report: {procs.tail('feeder')}")
            report = msg.get("report")
        feeder.wait(60)
        del pids["feeder"]  # gone; its last sample is its end
        sample()
        end_s = time.monotonic() - t0
        done.set()
        poller.join(2 * every + 60)
        statuses = {m: status(m, 60.0) for m in names}
        store_status = None
        for r in tp.get(keys.stores_status_all(mesh), timeout=10):
            if r.ok:
                store_status = w.decode(r.payload, (w.StoreStatus,), max_size=None)
        cpu1 = {n: cpu_seconds(pid) for n, pid in pids.items()}
        load_end = os.getloadavg()
    finally:
        codes = procs.stop()
        for h in watches:
            h.close()
        tp.close()

    first_pass = report["steps_per_pass"] / rate
    after = max(warmup, first_pass)
    processes: dict[str, Any] = {}
    for n, series in rss.items():
        c0, c1 = cpu0.get(n), cpu1.get(n)
        processes[n] = {
            "rss_start_mb": series[0][1] if series else None,
            "rss_end_mb": series[-1][1] if series else None,
            "rss_max_mb": max(mb for _, mb in series) if series else None,
            "rss_slope_mb_per_min": _round(slope_mb_per_min(series, after), 3),
            "cpu_s": report.get("cpu_s")  # the feeder's own count: it has ended
            if n == "feeder"
            else None
            if c0 is None or c1 is None
            else round(c1 - c0, 1),
            "rss_series": series,
            "exit_code": codes.get(n),
        }
    nodes: dict[str, Any] = {}
    for m in names:
        st = statuses[m]
        sent = int(report["sent"][m])
        nodes[m] = {
            "sent": sent,
            "learned": None if st is None else st.samples,
            "lost": None if st is None else sent - st.samples,
            # lost and not counted by the node under any reason: the target is 0
            "unaccounted": None if st is None else sent - st.samples - sum(st.rejected.values()),
            "rejected": None if st is None else st.rejected,
            "bad_messages": None if st is None else sum(st.rejected.values()),
            "snapshots": None if st is None else st.snapshots,
            "events": None if st is None else st.events,
            "lists_out": None if st is None else st.lists_out,
            "receptors": None if st is None else st.stats.get("receptors"),
            "edges": None if st is None else st.stats.get("edges"),
            "map_growth": growth[m],
            "backlog": backlog[m],
        }
    config = {
        "log": str(log), "modalities": modalities, "rate_per_node": rate, "batch": batch,
        "minutes": minutes, "recognition": recognition, "warmup_s": round(after, 1),
        "every_s": every, "snapshot_every_s": snapshot_every, "drain_s": drain,
    }  # fmt: skip
    return {
        "config": config,
        "load_average": {"start": list(load_start), "end": list(load_end)},
        "feed_seconds": round(end_s, 1),
        "feeder": {k: v for k, v in report.items() if k != "latency"},
        "processes": processes,
        "nodes": nodes,
        "store": None if store_status is None else store_status.model_dump(),
        "latency_per_minute": report["latency"],
        "p99_over_first_minute": {m: _p99_ratio(v) for m, v in report["latency"].items()},
    }


def _p99_ratio(minutes: dict[str, dict[str, Any]]) -> float | None:
    """The worst minute's p99 over the first minute's (the target: within 2)."""
    p99: list[float] = [
        float(v["p99_ms"])
        for _, v in sorted(minutes.items(), key=lambda kv: int(kv[0]))
        if v["p99_ms"] is not None
    ]
    if len(p99) < 2 or p99[0] <= 0:
        return None
    return round(max(p99) / p99[0], 2)


def _round(x: float | None, n: int) -> float | None:
    return None if x is None or not math.isfinite(x) else round(x, n)


def _interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    doc = __doc__ or ""
    p = argparse.ArgumentParser(
        prog="python tools/dev/soak.py",
        description=doc.split("\n\n", 1)[1] if "\n\n" in doc else doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--minutes", type=float, default=10.0, help="feeding time (default 10)")
    p.add_argument(
        "--rate", type=float, default=10_000.0, help="samples/s to each node (default 10000)"
    )
    p.add_argument(
        "--log", type=Path, default=DEFAULT_LOG, help="a log (default ../shared/data freiburg-079)"
    )
    p.add_argument(
        "--modalities",
        default="laser_left,laser_right",
        help="two or more modality specs, comma-separated, one node each: laser, sonar, "
        "laser_left, laser_right or NAME=START:STOP (default laser_left,laser_right)",
    )
    p.add_argument(
        "--recognition",
        choices=("on", "off"),
        default="off",
        help="the laser modalities' scan verification (default off: see above)",
    )
    p.add_argument(
        "--batch",
        type=int,
        default=50,
        help="samples per message: N (default 50, 5 ms of samples at 10 000/s) sends a "
        "`samples` batch once N are taken, and latency counts the wait for the batch; 1 "
        "sends each sample alone as it is taken",
    )
    p.add_argument("--every", type=float, default=10.0, help="seconds between RSS samples")
    p.add_argument(
        "--warmup",
        type=float,
        default=60.0,
        help="seconds left out of the RSS slope (at least one pass of the log; default 60)",
    )
    p.add_argument(
        "--snapshot-every", type=float, default=30.0, help="the nodes' snapshot period (s)"
    )
    p.add_argument(
        "--drain",
        type=float,
        default=900.0,
        help="seconds the feeder waits, after feeding, for the nodes to process what "
        "they were sent (default 900)",
    )
    p.add_argument("--keep", type=Path, help="keep the processes' logs and the database here")
    p.add_argument("--feeder", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.feeder:
        return _feeder(json.loads(args.feeder))
    mods = [s.strip() for s in args.modalities.split(",") if s.strip()]
    if len(mods) < 2:
        p.error("--modalities: give at least two")
    if not args.log.is_file():
        p.error(f"--log {args.log}: no such file")

    # SIGTERM ends the soak as Ctrl-C does: through the finally that stops the processes
    signal.signal(signal.SIGTERM, _interrupt)

    def say(msg: str) -> None:
        print(f"soak: {msg}", file=sys.stderr, flush=True)

    with tempfile.TemporaryDirectory(prefix="dtem-soak-") as tmp:
        workdir = args.keep if args.keep is not None else Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        out = run_soak(
            log=args.log.resolve(),
            modalities=mods,
            rate=args.rate,
            batch=args.batch,
            minutes=args.minutes,
            recognition=args.recognition == "on",
            every=args.every,
            warmup=args.warmup,
            snapshot_every=args.snapshot_every,
            drain=args.drain,
            workdir=workdir,
            say=say,
        )
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
