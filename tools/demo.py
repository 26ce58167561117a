"""``dtem demo``: the main job end to end, on one machine, in one command.

What it starts, all real Zenoh processes on loopback (multicast scouting off,
free ports): the embedded store (``dtem store``), two mapper nodes for two
modalities of a real robot log (``laser``, its scans, and ``motion``, its
forward speed and turn rate between scans: evidence of its own, fused with
the laser's through cross edges) and a landmark node (``landmarks``). This
process is the hub they connect to: it feeds the log lock-step as fast as
the nodes take it (a progress bar on stderr), gives the landmark node
scripted landmarks — a label each time the robot comes within 1 m of one of
four fixed places (chosen far apart on the log's path; poses are used only
to script these inputs) — records everything with the dashboard into a
Rerun recording, then scores place recognition against the three baselines
(``dtem eval``) and prints a table.

Everything it started is ended by PID when it finishes, fails or is
interrupted. The log: ``--log``, else ``../shared/data/carmen/freiburg-079-
corrected.log.gz`` relative to the current directory or to the repository,
else the small log shipped with the package (``aces-corrected.log.gz``, see
docs/data.md).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dtem.tools.meshtool import ToolError

__all__ = ["choose_places", "default_log", "register", "run_demo"]

# the whole scan (the modality that recognises places best, docs/results.md)
# and the robot's motion: evidence independent of the laser's (a half of the
# same scan, the old second modality, told the laser nothing new)
MAPPERS = ("laser", "motion")
LANDMARKS = "landmarks"
SHIPPED = "aces-corrected.log.gz"
SHARED = Path("..") / "shared" / "data" / "carmen" / "freiburg-079-corrected.log.gz"
PLACE_NAMES = ("place A", "place B", "place C", "place D")
RADIUS = 1.0


def shipped_log() -> Path:
    return Path(__file__).resolve().parent / "data" / SHIPPED


def default_log() -> Path:
    """freiburg-079 from ``../shared/data`` (current directory, then the repository),
    else the log shipped with the package."""
    for base in (Path.cwd(), Path(__file__).resolve().parents[1]):
        p = base / SHARED
        if p.is_file():
            return p.resolve()
    return shipped_log()


def choose_places(
    poses: Sequence[tuple[float, float, float]], n: int = 4
) -> list[tuple[float, float]]:
    """``n`` points of the path far apart (farthest-point sampling from the start)."""
    pts = [(p[0], p[1]) for p in poses]
    if not pts:
        return []
    chosen = [pts[0]]
    dist = [math.dist(q, chosen[0]) for q in pts]
    while len(chosen) < min(n, len(pts)):
        i = max(range(len(pts)), key=dist.__getitem__)
        if dist[i] == 0.0:
            break
        chosen.append(pts[i])
        dist = [min(d, math.dist(q, pts[i])) for d, q in zip(dist, pts, strict=True)]
    return chosen


def _has_lists(dash: Any, want: dict[str, int]) -> bool:
    """Whether the dashboard has received ``want[m]`` lists of each modality ``m``."""
    return all(dash.mods[m].lists >= n for m, n in want.items())


@dataclass
class DemoResult:
    log: str
    scans: int
    endpoint: str
    counts: dict[str, dict[str, int]]
    scores: list[dict[str, Any]]
    landmarks: dict[str, Any]
    wall: float
    recording: str | None
    feed_rate: float
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "scans": self.scans,
            "endpoint": self.endpoint,
            "modalities": self.counts,
            "results": self.scores,
            "landmarks": self.landmarks,
            "rejected": self.rejected,
            "wall_s": round(self.wall, 2),
            "steps_per_s": round(self.feed_rate, 1),
            "recording": self.recording,
        }

    def table(self) -> list[str]:
        out = [f"dtem demo: {Path(self.log).name}, {self.scans} scans, wall time {self.wall:.1f} s"]
        out.append(
            f"{'modality':<12} {'events':>7} {'receptors':>10} {'edges':>7} {'cross edges':>12}"
        )
        for m, c in self.counts.items():
            out.append(
                f"{m:<12} {c['events']:>7} {c['receptors']:>10} {c['edges']:>7} "
                f"{c['cross_edges']:>12}"
            )

        def f(x: float | None) -> str:
            return "    n/a" if x is None else f"{x:7.3f}"

        out.append(
            f"{'localisation':<22} {'AUC-PR':>7} {'R@99P':>7} {'answered':>9} {'revisits':>9}"
        )
        for r in self.scores:
            out.append(
                f"{r['name']:<22} {f(r['auc_pr'])} {f(r['r_at_99p'])} {r['answered']:>9} "
                f"{r['revisits']:>9}"
            )
        lm = self.landmarks
        att = ", ".join(f"{m} {v['right']}/{v['asked']}" for m, v in lm["attached"].items())
        out.append(
            f"landmarks: {lm['given']} given at {lm['places']} places, "
            f"{lm['recognised']} recognised by the landmark node; label attached right: {att}"
        )
        out.append(f"lock-step feeding {self.feed_rate:.0f} steps/s")
        if self.recording:
            out.append(f"recording: {self.recording} (view: rerun {self.recording})")
        return out


class _Procs:
    """Child processes, ended by PID (SIGTERM, then SIGKILL)."""

    def __init__(self, logdir: Path) -> None:
        self.logdir = logdir
        self.procs: list[tuple[str, subprocess.Popen[bytes], Any]] = []

    def spawn(self, name: str, module: str, args: list[str]) -> subprocess.Popen[bytes]:
        logf = open(self.logdir / f"{name}.log", "wb")  # noqa: SIM115 (closed in stop)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen(
            [sys.executable, "-m", module, "-v", *args],
            stdout=logf,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,  # a Ctrl-C reaches this process only; it ends them
        )
        self.procs.append((name, p, logf))
        return p

    def tail(self, name: str) -> str:
        p = self.logdir / f"{name}.log"
        return p.read_text(errors="replace")[-2000:] if p.is_file() else ""

    def check(self) -> None:
        for name, p, _ in self.procs:
            if p.poll() is not None:
                raise ToolError(f"{name} exited (code {p.returncode}): {self.tail(name)[-400:]}")

    def stop(self, names: Sequence[str] | None = None, timeout: float = 20.0) -> None:
        sel = [x for x in self.procs if names is None or x[0] in names]
        for _, p, _ in sel:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for name, p, logf in sel:
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
            logf.close()
            self.procs.remove((name, p, logf))


class _Interrupt:
    """SIGINT / SIGTERM noted in a flag, raised as KeyboardInterrupt where the demo
    checks it. Python's own KeyboardInterrupt could be raised inside a Zenoh
    callback that runs on the main thread (a put delivered to this session's own
    subscriber), where Zenoh would swallow it."""

    def __init__(self) -> None:
        self.flag = threading.Event()

    def check(self) -> None:
        if self.flag.is_set():
            raise KeyboardInterrupt

    @contextmanager
    def installed(self) -> Iterator[_Interrupt]:
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        old = {
            sig: signal.signal(sig, lambda *_: self.flag.set())
            for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            yield self
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)


def run_demo(
    log: str | Path | None = None,
    *,
    limit: int | None = None,
    save: str | Path | None = "dtem-demo.rrd",
    params: str | Path | None = None,
    mesh: str | None = None,
    progress: bool = True,
    timeout: float = 60.0,
) -> DemoResult:
    """Run the demo; returns its figures. Raises :class:`ToolError` on failure,
    after ending every process it started."""
    from dtem.tools.dashboard import Dashboard, free_port, recording
    from dtem.tools.evaluate import evaluate
    from dtem.tools.landmark import LandmarkClient
    from dtem.tools.publish import log_steps

    from dtem.mesh import keys
    from dtem.mesh.feeder import Feeder
    from dtem.mesh.session import loopback_options, open_session
    from dtem.mesh.transport import ZenohTransport

    t_start = time.monotonic()
    log_path = Path(log) if log is not None else default_log()
    if not log_path.is_file():
        raise ToolError(f"log {log_path}: no such file")
    if limit is not None and limit < 1:
        raise ToolError("--limit must be at least 1")
    name = mesh or f"demo-{uuid.uuid4().hex[:8]}"
    keys.check_name(name, "mesh")
    steps = list(log_steps(log_path, MAPPERS, limit=limit))
    if len(steps) < 2:
        raise ToolError(f"log {log_path}: fewer than 2 scans")
    poses = [p for _, _, p in steps if p is not None]
    places = choose_places(poses, len(PLACE_NAMES))

    with tempfile.TemporaryDirectory(prefix="dtem-demo-") as tmps, _Interrupt().installed() as intr:
        tmp = Path(tmps)
        port = free_port()
        ep = f"tcp/127.0.0.1:{port}"
        tp = ZenohTransport(open_session(loopback_options(port, listen=True)))
        procs = _Procs(tmp)
        dash = rec = None
        try:
            up: set[str] = set()
            cond = threading.Condition()

            def on_live(key: str, alive: bool) -> None:
                # a node's modality, or "@stores" for a storage
                node = keys.node_of(key)
                what = "@stores" if node is None else node[0]
                with cond:
                    (up.add if alive else up.discard)(what)
                    cond.notify_all()

            watches = [
                tp.watch(keys.nodes_all(name), on_live),
                tp.watch(keys.stores_all(name), on_live),
            ]
            z = ["--connect", ep]
            procs.spawn(
                "store", "dtem.tools.store_cmd", ["--mesh", name, "--db", str(tmp / "maps.db"), *z]
            )
            # the mapper nodes run on the project's measured per-modality defaults
            extra = ["--params", str(params)] if params is not None else []
            for m in (*MAPPERS, LANDMARKS):
                procs.spawn(
                    m,
                    "dtem.tools.node_cmd",
                    ["--mesh", name, "--modality", m, "--no-restore", "--snapshot-every", "0",
                     *(extra if m != LANDMARKS else []), *z],
                )  # fmt: skip
            want = {"@stores", *MAPPERS, LANDMARKS}
            deadline = time.monotonic() + timeout
            with cond:
                while not want <= up:
                    intr.check()
                    procs.check()
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise ToolError(f"the mesh did not come up in {timeout:g} s")
                    cond.wait(min(0.5, left))
            every = [*MAPPERS, LANDMARKS]
            rec = recording(name, save=save, modalities=every)
            dash = Dashboard(tp, name, rec, modalities=every, keep_events=True, poll=1.0)
            dash.start()
            if not dash.wait_seen(every, timeout):
                raise ToolError("the nodes' heartbeats did not reach the dashboard")
            # the landmark node in the lock-step too: its inputs wait for the mappers'
            # lists, the mappers' next samples for its list: the same run every time
            feeder = Feeder(tp, name, MAPPERS, rate=None, timeout=timeout, sync_with=[LANDMARKS])
            feeder.wait_ready(storage=True, timeout=timeout)
            client = LandmarkClient(tp, name, timeout=timeout)
            inside = [False] * len(places)
            given = recognised = 0
            attached: dict[str, dict[str, Any]] = {
                m: {"asked": 0, "right": 0, "named": []} for m in MAPPERS
            }
            seen_place: set[int] = set()
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(
                    total=len(steps),
                    unit="scan",
                    file=sys.stderr,
                    desc=f"dtem demo {log_path.name}",
                )
            t_feed = time.monotonic()
            try:
                for t, samples, pose in steps:
                    intr.check()
                    feeder.publish(t, samples, pose)
                    if bar is not None:
                        bar.update()
                    if pose is None:
                        continue
                    for k, (px, py) in enumerate(places):
                        near = math.dist((pose[0], pose[1]), (px, py)) <= RADIUS
                        if near and not inside[k]:
                            label = PLACE_NAMES[k]
                            if k in seen_place:  # experiment 5: does the map name it first?
                                # every list the nodes published so far has reached the
                                # dashboard: the answer read is the one for this scan
                                listed = {m: feeder.progress[m].lists for m in MAPPERS}
                                dash.wait_for(lambda d, n=listed: _has_lists(d, n), timeout)
                                for m in MAPPERS:
                                    named = dash.mods[m].landmark
                                    attached[m]["asked"] += 1
                                    attached[m]["right"] += named == label
                                    attached[m]["named"].append([label, named])
                            seen_place.add(k)
                            res = client.give(label, pose, t, sync=feeder.sync_counts())
                            if not res.processed or res.rejected:
                                raise ToolError(f"the landmark node did not take it: {res.line()}")
                            given += 1
                            recognised += res.recognised
                            feeder.wait_progress(LANDMARKS, client.samples or 0, timeout)
                        inside[k] = near
                feeder.drain()
                intr.check()
            finally:
                if bar is not None:
                    bar.close()
                client.close()
                feeder.close()
            feed_rate = len(steps) / max(time.monotonic() - t_feed, 1e-9)
            from dtem import wire as w

            status: dict[str, Any] = {}
            for m in every:
                for r in tp.get(keys.status(name, m), timeout=10):
                    if r.ok:
                        status[m] = w.decode(r.payload, (w.Status,), max_size=None)
            if set(status) != set(every):
                raise ToolError(f"no status from {sorted(set(every) - set(status))}")
            dash.wait_for(lambda d: all(d.mods[m].lists >= status[m].lists_out for m in every), 10)
            dash.stop()
            records = dash.records
            dash = None
            rec.disconnect()
            rec = None
            procs.stop([*MAPPERS, LANDMARKS])  # final snapshots reach the store first
            procs.stop()
            for h in watches:
                h.close()
        finally:
            if dash is not None:
                dash.stop()
            if rec is not None:
                rec.disconnect()
            procs.stop()
            tp.close()

        events_path = tmp / "events.jsonl"
        with open(events_path, "w", encoding="utf-8") as f:
            for r in records:
                if r["modality"] in MAPPERS:
                    f.write(json.dumps(r) + "\n")
        intr.check()
        report = evaluate(log_path, events_path)
    counts = {
        m: {
            "events": st.events,
            "receptors": int(st.stats["receptors"]),
            "edges": int(st.stats["edges"]),
            "cross_edges": int(st.stats["cross_edges"]),
        }
        for m, st in status.items()
    }
    return DemoResult(
        log=str(log_path),
        scans=len(steps),
        endpoint=ep,
        counts=counts,
        scores=[r.summary() for r in report.results],
        landmarks={
            "places": len(places),
            "given": given,
            "recognised": recognised,
            "attached": attached,
            "labels": dict(status[LANDMARKS].labels),
        },
        wall=time.monotonic() - t_start,
        recording=None if save is None else str(Path(save).resolve()),
        feed_rate=feed_rate,
        rejected={m: dict(st.rejected) for m, st in status.items() if st.rejected},
    )


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "demo",
        help="run the whole thing on a real log: store, three nodes, landmarks, Rerun, scores",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--log", metavar="LOG", help="CARMEN log (default: see above)")
    p.add_argument("--limit", type=int, metavar="N", help="only the first N scans")
    p.add_argument(
        "--save",
        metavar="FILE.rrd",
        default="dtem-demo.rrd",
        help="where to keep the Rerun recording (default dtem-demo.rrd)",
    )
    p.add_argument("--no-save", action="store_true", help="keep no recording")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--params", metavar="FILE", help="learner parameters of the mapper nodes")
    p.add_argument("--mesh", help="mesh name (default: a fresh random one)")
    p.add_argument("--timeout", type=float, default=60.0, metavar="S", help="start-up timeout (60)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    save = None if args.no_save else args.save
    if save is not None and not Path(save).resolve().parent.is_dir():
        raise ToolError(f"--save {save}: no such directory")
    res = run_demo(
        args.log,
        limit=args.limit,
        save=save,
        params=args.params,
        mesh=args.mesh,
        timeout=args.timeout,
        progress=True,
    )
    if args.json:
        print(json.dumps(res.to_json(), indent=2))
    else:
        print("\n".join(res.table()))
    return 0
