"""Mesh benchmark (one run, JSON on stdout).

    python tools/bench/mesh.py [--samples 40000] [--latency 1000] [--log LOG]

Measures, on this machine and in this run:

- ``raw``: Zenoh put → subscriber throughput between two processes with
  sample-sized payloads, and ping-pong round trips (one-way = half), back to
  back and paced like the latency test (one every 5 ms: cold processes);
- ``node``: samples/s a ``dtem node`` process sustains from a feeder over
  Zenoh without loss (windowed feeding in ``Samples`` batches, 90-beam
  scans), checked by its status (every sample processed, none rejected or
  dropped);
- ``latency`` and ``latency_back_to_back``: from a sample's publication to
  the resulting activity list arriving back in this process (p50, p99), one
  sample at a time, paced (a sample every few ms: sleeping processes) and
  back to back (the next sample as soon as the node has processed the last);
  next to the learner's own step time measured in process on the same
  samples, and compared with the raw one-way latency of the same pace;
- ``learner``: that step time warm (samples back to back), and after the
  thread slept 1 ms before each sample (one thread, no network): on a
  shared VM a thread back from sleep runs several times slower, which the
  latency test's node pays at every stage;
- ``fused``: what the soak asks of a node (``tools/dev/soak.py``), one node:
  a ``dtem node`` process fed ``Samples`` batches of 50 as fast as it takes
  them (at most ``--window`` samples ahead of its progress) and, after each
  batch, the activity lists a peer made of the same samples (one per peer
  event), over Zenoh; samples/s and the node process's CPU a sample (all its
  threads, from /proc) after the first pass of the log;
- ``node_loop``: the same inputs to a node on an in-process bus: the CPU its
  learner thread spends a sample, beside the learner alone fed the same
  samples and lists in the same order (``learner_us``); the difference is
  the node's own Python (decoding, bookkeeping, building and packing its
  lists; the in-memory bus's puts are in it too), and the two maps must be
  byte for byte the same (``same_map``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / ".." / "shared" / "data" / "carmen" / "freiburg-079-corrected.log.gz"
PACE = 0.005
"""Seconds the latency test waits for a list after each sample (most make none)."""
SLEEP = 0.001
"""Seconds the learner-step figure "after sleep" sleeps before each sample."""
PARAMS = {
    "default_modality": {
        "preprocess": {"kind": "quantiles", "bins": 18, "max_range": 10.0, "smooth": 3}
    }
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


# ------------------------------------------------------------------ helper roles


def role_sub(port: int) -> None:
    """Count samples on bench/raw; answer bench/ping with bench/pong; report counts."""
    from dtem.mesh.session import loopback_options, open_session

    s = open_session(loopback_options(port))
    count = [0, 0.0, 0.0]
    done = threading.Event()

    def on_raw(smp: Any) -> None:
        if count[0] == 0:
            count[1] = time.perf_counter()
        count[0] += 1
        count[2] = time.perf_counter()

    pong = s.declare_publisher("bench/pong")
    subs = [
        s.declare_subscriber("bench/raw", on_raw),
        s.declare_subscriber("bench/ping", lambda smp: pong.put(smp.payload)),
        s.declare_subscriber("bench/end", lambda smp: done.set()),
    ]
    tok = s.liveliness().declare_token("bench/@sub")
    done.wait(600)
    s.put("bench/count", json.dumps({"n": count[0], "dt": count[2] - count[1]}).encode())
    time.sleep(0.2)  # let the report leave before the session closes
    del subs, tok
    s.close()  # type: ignore[no-untyped-call]


# ------------------------------------------------------------------ measurements


def scans90(log: Path, n: int) -> list[tuple[float, np.ndarray, Any]]:
    import gc
    import warnings

    from dtem.tools.logs import read_scans

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        it = read_scans(log)
        base = [
            (s.t, np.asarray(s.ranges)[::4].astype(np.float32), s.pose)
            for s in itertools.islice(it, 4791)
        ]
        it.close()
        gc.collect()
    # repeat the log with increasing time to reach n samples
    out = []
    span = base[-1][0] - base[0][0] + 1.0
    for k in range(n):
        t, x, pose = base[k % len(base)]
        out.append((t + span * (k // len(base)), x, pose))
    return out


def bench_raw(tp: Any, port: int, payload: bytes, n: int, pings: int) -> dict[str, Any]:
    import zenoh

    s = tp.session
    alive = threading.Event()
    watch = s.liveliness().declare_subscriber(
        "bench/@sub",
        lambda smp: alive.set() if smp.kind == zenoh.SampleKind.PUT else None,
        history=True,
    )
    proc = subprocess.Popen([sys.executable, __file__, "--role", "sub", "--port", str(port)])
    try:
        assert alive.wait(60), "raw subscriber did not come up"
        pub = s.declare_publisher("bench/raw", congestion_control=zenoh.CongestionControl.BLOCK)
        while not pub.matching_status.matching:
            time.sleep(0.01)
        report: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        rep = s.declare_subscriber("bench/count", lambda smp: report.put(smp.payload.to_bytes()))
        pongs: queue.SimpleQueue[float] = queue.SimpleQueue()
        pong = s.declare_subscriber("bench/pong", lambda smp: pongs.put(time.perf_counter()))
        ping = s.declare_publisher("bench/ping")
        while not ping.matching_status.matching:
            time.sleep(0.01)
        rtts = []
        for i in range(pings + 20):
            t0 = time.perf_counter()
            ping.put(payload)
            t1 = pongs.get(timeout=10)
            if i >= 20:
                rtts.append(t1 - t0)
        # the latency test sends one sample every few ms, so the processes sleep
        # between samples and pay the wake-up (on a shared VM a cold thread runs
        # several times slower): the same ping-pong, paced like that test
        paced = []
        for _ in range(pings // 4):
            time.sleep(PACE)
            t0 = time.perf_counter()
            ping.put(payload)
            paced.append(pongs.get(timeout=10) - t0)
        t0 = time.perf_counter()
        for _ in range(n):
            pub.put(payload)
        pub_dt = time.perf_counter() - t0
        s.put("bench/end", b"")
        got = json.loads(report.get(timeout=60))
        del rep, pong, watch
        return {
            "payload_bytes": len(payload),
            "messages": n,
            "received": got["n"],
            "put_per_s": n / pub_dt,
            "sub_per_s": got["n"] / got["dt"] if got["dt"] > 0 else None,
            "one_way_p50_us": pct(rtts, 50) / 2 * 1e6,
            "one_way_p99_us": pct(rtts, 99) / 2 * 1e6,
            "rtt_p50_us": pct(rtts, 50) * 1e6,
            "paced_one_way_p50_us": pct(paced, 50) / 2 * 1e6,
            "paced_one_way_p99_us": pct(paced, 99) / 2 * 1e6,
        }
    finally:
        proc.wait(30)


def start_node(port: int, mesh: str, tmp: Path, modality: str = "bench") -> subprocess.Popen[bytes]:
    pf = tmp / "params.json"
    pf.write_text(json.dumps(PARAMS))
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dtem.tools.node_cmd",
            "--mesh",
            mesh,
            "--modality",
            modality,
            "--params",
            str(pf),
            "--no-restore",
            "--snapshot-every",
            "0",
            "--connect",
            f"tcp/127.0.0.1:{port}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def bench_node(tp: Any, mesh: str, samples: list[Any]) -> dict[str, Any]:
    from dtem import wire as w
    from dtem.mesh import keys
    from dtem.mesh.feeder import Feeder

    f = Feeder(tp, mesh, ["bench"], sync=False, rate=None, window=8192, timeout=120)
    f.wait_ready(timeout=60)
    # warm up (numba caches, allocation)
    warm = len(samples) // 10
    f.feed((t, {"bench": x}, p) for t, x, p in samples[:warm])
    t0 = time.perf_counter()
    n = f.feed((t, {"bench": x}, p) for t, x, p in samples[warm:])
    dt = time.perf_counter() - t0
    f.close()
    (st,) = [w.decode(r.payload, (w.Status,)) for r in tp.get(keys.status(mesh, "bench")) if r.ok]
    return {
        "samples": n,
        "beams": int(samples[0][1].size),
        "batch": f.batch,
        "seconds": dt,
        "samples_per_s": n / dt,
        "lossless": st.samples == len(samples[: warm + n]) and not st.rejected,
        "node_status": {"samples": st.samples, "rejected": st.rejected, "events": st.events},
    }


def bench_latency(tp: Any, mesh: str, samples: list[Any], n: int, paced: bool) -> dict[str, Any]:
    """Sample publication → activity list arriving here, one sample at a time.

    ``paced``: after each sample wait up to ``PACE`` for its list (most samples
    make none), so the processes sleep between samples, as beside a live
    sensor. Otherwise (back to back) the next sample goes as soon as the node
    reports the last one processed (its progress message), so the processes
    stay awake, as in the raw back-to-back ping-pong.
    """
    from dtem import wire as w
    from dtem.mesh import keys

    arrived: list[tuple[float, bytes]] = []  # appended by Zenoh's callback thread
    got = threading.Event()
    done: queue.SimpleQueue[int] = queue.SimpleQueue()

    def on_list(s: Any) -> None:
        arrived.append((time.perf_counter(), s.payload))
        got.set()

    def on_progress(s: Any) -> None:
        p = w.decode(s.payload, (w.Progress,))
        if p.seq is not None:
            done.put(p.seq)

    sub = tp.subscribe(keys.activity(mesh, "bench"), on_list)
    psub = None if paced else tp.subscribe(keys.progress(mesh, "bench"), on_progress)
    pub = tp.publisher(keys.samples(mesh, "bench"), express=True)  # a live sensor: no batching
    t_base = samples[-1][0] + 10.0 + (0.0 if paced else 1e6)
    seq0 = 10**9 if paced else 2 * 10**9  # above the windowed run's numbering
    sent: dict[float, float] = {}
    for i in range(n):
        _, x, pose = samples[i % len(samples)]
        ts = t_base + i * 0.25
        payload = w.encode(w.Sample(t=ts, x=x, pose=pose, seq=seq0 + i))
        got.clear()
        sent[ts] = time.perf_counter()  # publication: the bytes are ready, as in the raw test
        pub.put(payload)
        if paced:
            got.wait(PACE)  # a list comes only if this sample makes an event
        else:
            while done.get(timeout=5.0) < seq0 + i:
                pass
    got.wait(0.05)  # a last list in flight
    sub.close()
    if psub is not None:
        psub.close()
    lat = []
    for t_arr, payload in list(arrived):
        msg = w.decode(payload, (w.ActivityList,))
        if msg.t in sent:
            lat.append(t_arr - sent[msg.t])
    return {
        "mode": "paced" if paced else "back_to_back",
        "samples": n,
        "events": len(lat),
        "p50_us": pct(lat, 50) * 1e6,
        "p99_us": pct(lat, 99) * 1e6,
    }


PEER = "peer"
"""The modality whose lists the fused benchmarks send (made from the same samples)."""
BATCH = 50
"""Samples a message in the fused benchmarks, as the soak's feeder sends them."""


def fused_work(samples: list[Any]) -> list[tuple[int, bytes, Any]]:
    """``(first sample, payload, lists)`` per batch: the batch's ``Samples``
    message and the peer's activity lists of its samples, each as the bytes
    a peer node publishes and as the entries the learner takes."""
    from dtem import wire as w
    from dtem.core import Learner, Params
    from dtem.core.fusion import remote_list
    from dtem.mesh.node import outputs

    peer = Learner(Params.model_validate(PARAMS), modality=PEER)
    work = []
    n = 0
    for k in range(0, len(samples), BATCH):
        rows = samples[k : k + BATCH]
        t = np.array([r[0] for r in rows], dtype="<f8")
        msg = w.encode(w.Samples(t=t, x=np.stack([r[1] for r in rows]), seq=k))
        lists = []
        for ts, x, _ in rows:
            u = peer.feed_sample(ts, x)
            if u is not None:
                f = outputs.list_fields(u, PEER, "f" * 32, n, {}, lambda r: None)
                lists.append((w.pack(w.ActivityList, f), u.t, remote_list(u)))
                n += 1
        work.append((k, msg, lists))
    return work


def bench_fused(
    tp: Any, mesh: str, node: subprocess.Popen[bytes], work: list[Any], warm: int, window: int
) -> dict[str, Any]:
    """A node fed batches and its peer's lists over Zenoh (see the module docstring)."""
    from dtem.tools.dev.soak import cpu_seconds

    from dtem import wire as w
    from dtem.mesh import keys

    done = [-1]
    cond = threading.Condition()

    def on_progress(s: Any) -> None:
        p = w.decode(s.payload, (w.Progress,))
        if p.seq is not None:
            with cond:
                done[0] = max(done[0], p.seq)
                cond.notify_all()

    sub = tp.subscribe(keys.progress(mesh, "fused"), on_progress)
    pub = tp.publisher(keys.samples(mesh, "fused"))
    lists = tp.publisher(keys.activity(mesh, PEER))  # as a peer node publishes them
    total = work[-1][0] + BATCH
    mark: tuple[float, float | None] | None = None
    for k, msg, peer in work:
        with cond:
            if k >= warm and mark is None:  # the first pass done: measure from here
                cond.wait_for(lambda: done[0] >= k - 1, 300)
                mark = (time.perf_counter(), cpu_seconds(node.pid))
            cond.wait_for(lambda: k - done[0] <= window, 300)
        pub.put(msg)
        for payload, _, _ in peer:
            lists.put(payload)
    with cond:
        cond.wait_for(lambda: done[0] >= total - 1, 600)
    t1, c1 = time.perf_counter(), cpu_seconds(node.pid)
    sub.close()
    assert mark is not None
    (st,) = [w.decode(r.payload, (w.Status,)) for r in tp.get(keys.status(mesh, "fused")) if r.ok]
    n = total - warm
    cpu = None if c1 is None or mark[1] is None else c1 - mark[1]
    return {
        "samples": n,
        "batch": BATCH,
        "window": window,
        "peer_lists_per_sample": round(sum(len(p) for _, _, p in work) / total, 3),
        "samples_per_s": n / (t1 - mark[0]),
        "node_cpu_us_per_sample": None if cpu is None else cpu / n * 1e6,
        "node_cores": None if cpu is None else cpu / (t1 - mark[0]),
        "lossless": st.samples == total and not st.rejected,
        "node_status": {"samples": st.samples, "lists_in": st.lists_in, "events": st.events},
    }


def node_loop(work: list[Any], warm: int) -> dict[str, Any]:
    """The same inputs to a node on an in-process bus, and to the learner alone."""
    import msgpack

    from dtem.core import Learner, Params
    from dtem.mesh import keys
    from dtem.mesh.node import MapperNode, NodeConfig
    from dtem.mesh.transport import MemoryBus

    params = Params.model_validate(PARAMS)
    split = next(i for i, (k, _, _) in enumerate(work) if k >= warm)
    # the learner alone: each batch's rows, the lists that came before them first
    lrn = Learner(params, modality="fused")
    before: list[Any] = []

    def alone(items: list[Any]) -> None:
        from dtem import wire as w

        for _, msg, peer in items:
            before.sort(key=lambda e: e[1])
            for _, t, entries in before:
                lrn.feed_remote(PEER, entries, t)
            before.clear()
            b = w.decode(msg, (w.Samples,))
            for t, x in zip(b.t.tolist(), b.x, strict=True):
                lrn.feed_sample(t, x)
            before.extend(peer)

    alone(work[:split])
    c0 = time.thread_time()
    alone(work[split:])
    learner_s = time.thread_time() - c0
    bus = MemoryBus()
    feed = bus.transport()
    cfg = NodeConfig(mesh="loop", modality="fused", restore=False, snapshot_every=None)
    node = MapperNode(bus.transport(), cfg, params=params)
    done = [-1]
    cond = threading.Condition()

    def on_progress(s: Any) -> None:
        seq = msgpack.unpackb(s.payload).get("seq")
        if seq is not None:
            with cond:
                done[0] = max(done[0], seq)
                cond.notify_all()

    feed.subscribe(keys.progress("loop", "fused"), on_progress)
    node.start()
    assert node._thread is not None
    clock = time.pthread_getcpuclockid(node._thread.ident or 0)

    def push(items: list[Any]) -> None:
        # a batch, then (once it is learned) the peer's lists of its samples, so
        # that the node fuses exactly what the learner alone does
        for k, msg, peer in items:
            feed.put(keys.samples("loop", "fused"), msg)
            last = k + BATCH - 1
            with cond:
                cond.wait_for(lambda: done[0] >= last, 600)
            for payload, _, _ in peer:
                feed.put(keys.activity("loop", PEER), payload)

    push(work[:split])
    c0 = time.clock_gettime(clock)
    push(work[split:])
    node_s = time.clock_gettime(clock) - c0
    node.stop()
    n = work[-1][0] + BATCH - warm
    return {
        "samples": n,
        "node_thread_us": node_s / n * 1e6,
        "learner_us": learner_s / n * 1e6,
        "node_own_us": (node_s - learner_s) / n * 1e6,
        "same_map": node.learner.to_bytes() == lrn.to_bytes(),
    }


def learner_step(samples: list[Any]) -> dict[str, Any]:
    from dtem import wire as w
    from dtem.core import Learner, Params

    lrn = Learner(Params.model_validate(PARAMS), modality="bench")
    times: list[float] = []
    ev_times: list[float] = []
    for t, x, pose in samples:
        t0 = time.perf_counter()
        u = lrn.feed_sample(t, x, pose)
        dt = time.perf_counter() - t0
        (ev_times if u is not None else times).append(dt)
    payload = w.encode(w.Sample(t=1.0, x=samples[0][1]))
    t0 = time.perf_counter()
    for _ in range(5000):
        w.decode_input(payload, (w.Sample,))  # as the node decodes a sample
    dec = (time.perf_counter() - t0) / 5000
    cold_dec, cold_ev = after_sleep(samples)
    return {
        "step_p50_us": pct(times + ev_times, 50) * 1e6,
        "event_step_p50_us": pct(ev_times, 50) * 1e6,
        "decode_us": dec * 1e6,
        "after_sleep_s": SLEEP,
        "decode_after_sleep_p50_us": cold_dec * 1e6,
        "event_step_after_sleep_p50_us": cold_ev * 1e6,
    }


def after_sleep(samples: list[Any]) -> tuple[float, float]:
    """Decoding and the learner step (p50 s, steps with an event) when the
    thread sleeps ``SLEEP`` before each sample, as a node's learner thread
    waits for the next live sample: one thread, no network, so whatever
    this adds to the warm figures is the machine's, not the node's."""
    from dtem import wire as w
    from dtem.core import Learner, Params

    lrn = Learner(Params.model_validate(PARAMS), modality="bench")
    warm = len(samples) * 4 // 5
    for t, x, pose in samples[:warm]:
        lrn.feed_sample(t, x, pose)
    dec: list[float] = []
    ev: list[float] = []
    for t, x, pose in samples[warm:]:
        payload = w.encode(w.Sample(t=t, x=x, pose=pose))
        time.sleep(SLEEP)
        t0 = time.perf_counter()
        m = w.decode_input(payload, (w.Sample,))
        t1 = time.perf_counter()
        u = lrn.feed_sample(m.t, m.x, m.pose)
        t2 = time.perf_counter()
        dec.append(t1 - t0)
        if u is not None:
            ev.append(t2 - t1)
    return pct(dec, 50), pct(ev, 50)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=40_000)
    ap.add_argument("--latency", type=int, default=2000)
    ap.add_argument("--raw", type=int, default=100_000)
    ap.add_argument("--log", type=Path, default=LOG)
    ap.add_argument("--fused", type=int, default=20_000, help="samples of the fused benchmarks")
    ap.add_argument("--window", type=int, default=4000, help="the fused feeder's window")
    ap.add_argument("--role", choices=("sub",), help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.role == "sub":
        role_sub(a.port)
        return 0

    import tempfile

    from dtem import wire as w
    from dtem.mesh import keys
    from dtem.mesh.session import loopback_options, open_session
    from dtem.mesh.transport import ZenohTransport

    sys.setswitchinterval(0.0005)  # as dtem node does
    samples = scans90(a.log.resolve(), a.samples)
    step = learner_step(samples[:5000])
    port = free_port()
    tp = ZenohTransport(open_session(loopback_options(port, listen=True)))
    out: dict[str, Any] = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
    }
    try:
        payload = w.encode(w.Sample(t=1.0, x=samples[0][1], seq=0))
        out["raw"] = bench_raw(tp, port, payload, a.raw, 2000)
        mesh = f"bench{os.getpid()}"
        up = threading.Event()
        h = tp.watch(keys.nodes_all(mesh), lambda k, alive: up.set() if alive else None)
        with tempfile.TemporaryDirectory() as tmp:
            node = start_node(port, mesh, Path(tmp))
            try:
                assert up.wait(60), "node did not come up"
                out["node"] = bench_node(tp, mesh, samples)
                out["latency"] = bench_latency(tp, mesh, samples, a.latency, paced=True)
                out["latency_back_to_back"] = bench_latency(
                    tp, mesh, samples, a.latency, paced=False
                )
            finally:
                node.terminate()
                node.wait(60)
            work = fused_work(samples[: a.fused])
            warm = min(4791, a.fused // 2) // BATCH * BATCH  # a pass of the log
            up.clear()
            fused = start_node(port, mesh, Path(tmp), "fused")
            try:
                assert up.wait(60), "node did not come up"
                out["fused"] = bench_fused(tp, mesh, fused, work, warm, a.window)
            finally:
                fused.terminate()
                fused.wait(60)
            out["node_loop"] = node_loop(work, warm)
        h.close()
    finally:
        tp.close()
    out["learner"] = step
    lat = out["latency"]["p50_us"]
    lat_b2b = out["latency_back_to_back"]["p50_us"]
    bound = 2 * out["raw"]["one_way_p50_us"] + step["event_step_p50_us"]
    paced_bound = 2 * out["raw"]["paced_one_way_p50_us"] + step["event_step_p50_us"]
    out["targets"] = {
        "node_samples_per_s>=20000": out["node"]["samples_per_s"] >= 20_000,
        # each latency against the raw one-way measured in the same conditions
        "back_to_back_latency_p50<=2*raw_one_way+step": lat_b2b <= bound,
        "bound_us": bound,
        "paced_latency_p50<=2*raw_paced_one_way+step": lat <= paced_bound,
        "paced_bound_us": paced_bound,
    }
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
