"""Activity lists robot → laptop through zenohd, beside the same peer to peer
(one run, JSON on stdout).

    sudo python tools/bench/zenohd.py [--messages 20000] [--pings 2000] [--hypotheses 10]

Builds the three namespaces of deploy/netns-mesh.sh (``up --net-only``, a unique
prefix, removed at the end), then for each path:

- ``router``: zenohd with router_config/server.json5 (password, access control,
  RocksDB storage) on ``server``; a publisher on ``robot`` and a subscriber on
  ``laptop``, both Zenoh clients of it (router_config/robot.json5 and
  laptop.json5, the ``node`` identity);
- ``p2p``: no router; the publisher is a peer listening on the robot's address,
  the subscriber a peer connecting to it.

Messages are real ``dtem.wire.ActivityList`` encodings (``--hypotheses``
entries, as a node publishes after an event) on ``dtem/<m>/laser_left/activity``.

- latency: ping-pong, one list at a time; the subscriber echoes each list on
  ``dtem/<m>/echo/activity``. One-way = receipt − send on CLOCK_MONOTONIC,
  which all namespaces share (the same kernel); round trip as measured by the
  sender. p50 / p90 / p99 in µs.
- throughput: ``--messages`` lists back to back (congestion control BLOCK,
  express off, as a node's publisher), counted by the subscriber: lists/s and
  MB/s from its first to its last receipt, and how many were lost.

Needs root (ip netns) and zenohd (``DTEM_ZENOHD_DIR`` or tools/build-zenohd).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import queue
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
RC = ROOT / "router_config"
NETNS = ROOT / "deploy" / "netns-mesh.sh"
SERVER, ROBOT = "10.77.0.1", "10.77.0.2"
USERS = {"node": "bench-node-pw", "dashboard": "bench-dash-pw", "operator": "bench-op-pw"}


def activity_list(mod: str, seq: int, t: float, n: int) -> bytes:
    from dtem import wire as w

    hyp = [
        w.HypothesisEntry(id=i, seq_id=i // 3, activity=1.0 / (i + 1), pose=(1.0 * i, 2.0, 0.5))
        for i in range(n)
    ]
    return w.encode(
        w.ActivityList(
            modality=mod, zid="ab" * 16, seq=seq, t=t, receptors=max(n, 1), hypotheses=hyp
        )
    )


def pct(xs: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


# ------------------------------------------------------------------ workers (in namespaces)
def worker(args: argparse.Namespace) -> int:
    import msgpack
    import zenoh

    from dtem.mesh.session import ZenohOptions, open_session

    # as `dtem node` does: the callback and main threads trade the GIL per message
    sys.setswitchinterval(0.0005)
    opts = ZenohOptions(
        config=args.config,
        connect=tuple(args.connect or ()),
        listen=tuple(args.listen or ()),
    )
    s = open_session(opts)
    lists = f"dtem/{args.mesh}/laser_left/activity"
    echo = f"dtem/{args.mesh}/echo/activity"

    def out(doc: dict[str, Any]) -> None:
        sys.stdout.write(json.dumps(doc) + "\n")
        sys.stdout.flush()

    if args.role == "sub":
        one_way: list[float] = []
        got = {"n": 0, "first": 0.0, "last": 0.0, "bytes": 0}
        done = threading.Event()
        echo_pub = s.declare_publisher(echo, express=True)

        def on(sample: zenoh.Sample) -> None:
            now = time.monotonic()
            data = sample.payload.to_bytes()
            doc = msgpack.unpackb(data)
            if doc["seq"] < args.pings:  # latency phase: echo at once
                one_way.append(now - doc["t"])
                echo_pub.put(data)
                return
            if got["n"] == 0:
                got["first"] = now
            got["n"] += 1
            got["last"] = now
            got["bytes"] += len(data)
            if got["n"] >= args.messages:
                done.set()

        sub = s.declare_subscriber(lists, on)
        out({"ev": "ready"})
        sys.stdin.readline()  # the sender finished: report
        done.wait(10)
        n = got["n"]
        span = got["last"] - got["first"]
        out(
            {
                "ev": "result",
                "one_way_us": [x * 1e6 for x in one_way],
                "received": n,
                "lost": args.messages - n,
                "rate": (n - 1) / span if span > 0 else None,
                "mb_s": got["bytes"] / span / 1e6 if span > 0 else None,
            }
        )
        sub.undeclare()  # type: ignore[no-untyped-call]
        s.close()  # type: ignore[no-untyped-call]
        return 0

    # the publisher
    pub = s.declare_publisher(lists, congestion_control=zenoh.CongestionControl.BLOCK)
    matched = threading.Event()

    def on_status(st: zenoh.MatchingStatus) -> None:
        if st.matching:
            matched.set()

    listener = pub.declare_matching_listener(on_status)
    # the stubs type matching_status as bool; zenoh 1.10 returns a MatchingStatus
    status: Any = pub.matching_status
    if not (status.matching or matched.wait(30)):
        out({"ev": "error", "error": "no subscriber matched"})
        return 1
    listener.undeclare()  # type: ignore[no-untyped-call]
    pongs: queue.SimpleQueue[float] = queue.SimpleQueue()
    esub = s.declare_subscriber(echo, lambda _s: pongs.put(time.monotonic()))
    rtt: list[float] = []
    payloads = [activity_list("laser_left", i, 0.0, args.hypotheses) for i in range(2)]
    size = len(payloads[0])
    lost_pings = 0
    # the echo subscriber is declared after the list publisher matched: wait for
    # the first echo before timing (a few warm-up pings)
    for i in range(args.pings):
        t0 = time.monotonic()
        pub.put(activity_list("laser_left", i, t0, args.hypotheses))
        try:
            t1 = pongs.get(timeout=2.0)
        except queue.Empty:
            lost_pings += 1
            continue
        rtt.append((t1 - t0) * 1e6)
    msgs = [
        activity_list("laser_left", args.pings + i, 0.0, args.hypotheses)
        for i in range(args.messages)
    ]
    t0 = time.monotonic()
    for m in msgs:
        pub.put(m)
    sent_s = time.monotonic() - t0
    out({"ev": "sent", "rtt_us": rtt, "lost_pings": lost_pings, "size": size, "send_s": sent_s})
    esub.undeclare()  # type: ignore[no-untyped-call]
    pub.undeclare()  # type: ignore[no-untyped-call]
    s.close()  # type: ignore[no-untyped-call]
    return 0


# ------------------------------------------------------------------ the driver
class Child:
    def __init__(self, argv: list[str], ns: str, stdin: bool = False) -> None:
        self.p = subprocess.Popen(
            ["ip", "netns", "exec", ns, *argv],
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "NO_COLOR": "1", "PYTHONUNBUFFERED": "1"},
        )
        self.lines: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.log: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.log.append(line)
            self.lines.put(line)

    def wait_for(self, pred: Any, timeout: float) -> str:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            if pred(line):
                return line
        raise RuntimeError("".join(self.log[-30:]) or "no output")

    def json_ev(self, ev: str, timeout: float) -> dict[str, Any]:
        line = self.wait_for(lambda ln: ln.startswith("{") and f'"ev": "{ev}"' in ln, timeout)
        return dict(json.loads(line))

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        for f in (self.p.stdin, self.p.stdout):
            if f is not None:
                f.close()


def derive(src: Path, dst: Path, endpoint: str, user: str) -> Path:
    import json5

    doc = json5.loads(src.read_text())
    doc["connect"]["endpoints"] = [endpoint]
    doc["transport"]["auth"]["usrpwd"].update(user=user, password=USERS[user])
    dst.write_text(json.dumps(doc))
    return dst


def run_path(
    name: str, prefix: str, tmp: Path, args: argparse.Namespace, zdir: Path
) -> dict[str, Any]:
    me = [sys.executable, str(Path(__file__).resolve()), "--worker"]
    common = [
        "--mesh",
        "bench",
        "--messages",
        str(args.messages),
        "--pings",
        str(args.pings),
        "--hypotheses",
        str(args.hypotheses),
    ]
    router = None
    port = 7447 if name == "router" else 7450
    try:
        if name == "router":
            users = tmp / "users.txt"
            users.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
            router = Child(
                [
                    "env",
                    f"ZENOH_BACKEND_ROCKSDB_ROOT={tmp / 'rocksdb'}",
                    "RUST_LOG=warn",
                    str(zdir / "zenohd"),
                    "-c",
                    str(RC / "server.json5"),
                    "--listen",
                    f"tcp/{SERVER}:{port}",
                    "--cfg",
                    f"transport/auth/usrpwd/dictionary_file:{json.dumps(str(users))}",
                ],
                prefix + "server",
            )
            # RUST_LOG=warn hides the "reachable" line: wait for the port instead
            ep = f"tcp/{SERVER}:{port}"
            sub_cfg = ["--config", str(derive(RC / "laptop.json5", tmp / "l.json", ep, "node"))]
            pub_cfg = ["--config", str(derive(RC / "robot.json5", tmp / "r.json", ep, "node"))]
            _wait_port(prefix + "server", SERVER, port)
        else:
            ep = f"tcp/{ROBOT}:{port}"
            pub_cfg = ["--listen", ep]
            sub_cfg = ["--connect", ep]
        sub = Child([*me, "--role", "sub", *common, *sub_cfg], prefix + "laptop", stdin=True)
        sub.json_ev("ready", 60)
        pub = Child([*me, "--role", "pub", *common, *pub_cfg], prefix + "robot")
        sent = pub.json_ev("sent", 300)
        assert sub.p.stdin is not None
        sub.p.stdin.write("done\n")
        sub.p.stdin.flush()
        res = sub.json_ev("result", 60)
        pub.stop()
        sub.stop()
    finally:
        if router is not None:
            router.stop()
    ow, rtt = res["one_way_us"], sent["rtt_us"]
    return {
        "path": name,
        "payload_bytes": sent["size"],
        "latency_us": {
            "one_way_p50": pct(ow, 50),
            "one_way_p90": pct(ow, 90),
            "one_way_p99": pct(ow, 99),
            "rtt_p50": pct(rtt, 50),
            "rtt_p99": pct(rtt, 99),
            "pings": len(rtt),
            "lost_pings": sent["lost_pings"],
        },
        "throughput": {
            "messages": args.messages,
            "received": res["received"],
            "lost": res["lost"],
            "lists_per_s": res["rate"],
            "mb_per_s": res["mb_s"],
            "sender_s": sent["send_s"],
        },
    }


def _wait_port(ns: str, host: str, port: int, timeout: float = 30.0) -> None:
    """Until something listens on host:port inside ns (zenohd is up)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r = subprocess.run(
            ["ip", "netns", "exec", ns, "ss", "-Hltn", f"src {host}:{port}"],
            capture_output=True,
            text=True,
        )
        if r.stdout.strip():
            return
        time.sleep(0.1)
    raise RuntimeError(f"zenohd did not listen on {host}:{port}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=20000)
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--hypotheses", type=int, default=10)
    ap.add_argument("--paths", default="router,p2p")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--role", choices=("pub", "sub"), help=argparse.SUPPRESS)
    ap.add_argument("--mesh", default="bench", help=argparse.SUPPRESS)
    ap.add_argument("--config", help=argparse.SUPPRESS)
    ap.add_argument("--connect", action="append", help=argparse.SUPPRESS)
    ap.add_argument("--listen", action="append", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args)
    zdir = Path(
        os.environ.get("DTEM_ZENOHD_DIR")
        or subprocess.run(
            [str(ROOT / "tools" / "build-zenohd"), "--quiet"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.splitlines()[-1]
    )
    prefix = f"db{uuid.uuid4().hex[:6]}-"
    with tempfile.TemporaryDirectory(prefix="dtem-bench-zenohd-") as d:
        tmp = Path(d)
        sh = ["bash", str(NETNS), "--prefix", prefix, "--run-dir", str(tmp / "run")]
        subprocess.run([*sh, "up", "--net-only"], check=True, capture_output=True)
        try:
            results = [run_path(p, prefix, tmp, args, zdir) for p in args.paths.split(",")]
        finally:
            subprocess.run([*sh, "down"], check=True, capture_output=True)
    print(
        json.dumps(
            {
                "bench": "zenohd",
                "host": platform.node(),
                "cpus": os.cpu_count(),
                "zenohd": str(zdir),
                "hypotheses": args.hypotheses,
                "results": results,
            },
            indent=1,
        )
    )
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "node"))
    raise SystemExit(main())
