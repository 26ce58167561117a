"""Recognition benchmark: what verification costs, and where right answers come from.

    python tools/bench/recognition.py [--logs freiburg-079,intel] [--node]

JSON on stdout. For each shared log, in this run:

- ``dtem``: the ``laser`` learner on every scan in process (what ``dtem
  replay`` runs): wall time of the whole log, scans/s, and the time of the
  recognition stage per event (candidates, verification of all of them,
  keyframe), p50 / p90, with the candidates verified per event;
- ``baseline``: the standard two-step pipeline's verification on the same
  machine, the nearest neighbour's top 5 verified with the same matcher
  (``dtem eval``'s ``nn-top5+verify``), per query, p50 / p90, on the scans
  at dtem's events; and the ratio of the two medians;
- ``oracle``: of the events whose scan revisits a place (the data README's
  convention), the share whose candidates hold a right place, per source
  (wave, cluster, appearance, track, and the route's unmatched answer) and
  over all of them, and the share whose top answer is right;
- with ``--node``: a real ``dtem node --modality laser`` process fed the
  log by ``dtem replay --publish --rate max`` over Zenoh on loopback:
  scans/s over the feed (``scans_per_s``: the log read, every scan sent and
  learned) and the wall time with the processes' start; ``node``: windowed
  (``--no-sync``, the node's throughput: a sensor does not wait for it),
  ``node_lock_step``: each scan sent once the last one is learned (the
  deterministic mode, bound by the round trip as well).

Medians, because this machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CARMEN = ROOT / ".." / "shared" / "data" / "carmen"


def _pcts(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs) * 1e3
    return {"p50_ms": round(float(np.median(a)), 3), "p90_ms": round(float(np.quantile(a, 0.9)), 3)}


def run_dtem(log: Path) -> dict[str, Any]:
    from dtem.tools import evaluate as ev
    from dtem.tools.logs import load_scans

    from dtem.core import Learner
    from dtem.core.recognition import SOURCES

    scans = load_scans(log)
    truth = ev.ground_truth(scans)
    revisit = truth.is_revisit(np.arange(len(scans)))
    lrn = Learner(modality="laser")
    rec = lrn._recognizer
    assert rec is not None
    step_s: list[float] = []
    found: list[list[Any]] = []  # every candidate of each event (lists keep m_pub)
    original = rec.step

    def timed(*args: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        out = original(*args, **kw)
        step_s.append(time.perf_counter() - t0)
        found.append(out)
        return out

    rec.step = timed  # type: ignore[method-assign]
    born: dict[int, int] = {}  # receptor -> the scan that created it
    event_scans: list[int] = []
    t0 = time.perf_counter()
    for i, s in enumerate(scans):
        u = lrn.feed_sample(s.t, s.ranges, s.pose)
        if u is not None:
            event_scans.append(i)
            if u.created is not None:
                born[u.created] = i
    wall = time.perf_counter() - t0

    hits = dict.fromkeys((*SOURCES, "any", "top"), 0)
    revisits = 0
    for i, cands in zip(event_scans, found, strict=True):
        if not revisit[i]:
            continue
        revisits += 1
        right: set[str] = set()
        for rank, c in enumerate(cands):
            j = born.get(c.receptor)
            answer = c.verified or "route" in c.sources  # a route answer is not matched
            if answer and j is not None and ev.same_pose(truth.poses[i], truth.poses[j]):
                right.update(c.sources)
                right.add("any")
                if rank == 0:
                    right.add("top")
        for k in right:
            hits[k] += 1
    verified = [sum(c.verified for c in cands) for cands in found]
    return {
        "scans": len(scans),
        "events": len(step_s),
        "wall_s": round(wall, 2),
        "scans_per_s": round(len(scans) / wall, 1),
        "verify_per_event": _pcts(step_s),
        "verified_per_event_median": float(np.median(verified)),
        "oracle": {
            "revisit_events": revisits,
            **{k: round(v / max(revisits, 1), 3) for k, v in hits.items() if k != "recent"},
        },
        "_event_scans": event_scans,
        "_scans": scans,
    }


def run_baseline(scans: list[Any], queries: list[int], k: int = 5) -> dict[str, Any]:
    from dtem.tools import evaluate as ev

    desc = ev.sector_descriptors(ev.stack_ranges(scans))
    t = np.array([s.t for s in scans])
    verifier = ev.ScanVerifier(scans)
    times: list[float] = []
    for i in queries:
        end = int(np.searchsorted(t, t[i] - ev.MIN_AGE, side="left"))
        if end < k:
            continue
        d = np.abs(desc[:end] - desc[i]).mean(axis=1)  # the candidates: not timed
        top = np.argsort(d, kind="stable")[:k]
        t0 = time.perf_counter()
        verifier.best(i, top)
        times.append(time.perf_counter() - t0)
    return {"k": k, "queries": len(times), "verify_per_query": _pcts(times)}


def run_node(log: Path, lock_step: bool) -> dict[str, Any]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mesh = f"bench{uuid.uuid4().hex[:6]}"
    ep = f"tcp/127.0.0.1:{port}"
    node = subprocess.Popen(
        [sys.executable, "-m", "dtem.tools.node_cmd", "--mesh", mesh, "--modality", "laser",
         "--listen", ep, "--snapshot-every", "0", "--restore-timeout", "0.5"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        t0 = time.perf_counter()
        feed = subprocess.run(
            [sys.executable, "-m", "dtem.cli", "replay", str(log), "--publish", "--mesh", mesh,
             "--modalities", "laser", "--rate", "max", "--connect", ep, "--ready-timeout", "120",
             *([] if lock_step else ["--no-sync"])],
            capture_output=True, text=True, timeout=900,
        )  # fmt: skip
        wall = time.perf_counter() - t0
    finally:
        node.terminate()
        node.wait(30)
    rate = re.search(r"scans published in ([0-9.]+) s \(([0-9]+) a second\)", feed.stdout)
    return {
        "returncode": feed.returncode,
        "feed_s": None if rate is None else float(rate[1]),
        "scans_per_s": None if rate is None else int(rate[2]),
        "wall_s_including_start": round(wall, 2),
        "feeder_output": feed.stdout.strip().splitlines()[-6:],
        "stderr_tail": feed.stderr.strip().splitlines()[-3:],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", default="freiburg-079,intel", help="shared CARMEN logs, by name")
    ap.add_argument("--node", action="store_true", help="also feed a real node over Zenoh")
    args = ap.parse_args()
    out: dict[str, Any] = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": sys.version.split()[0],
            "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
        },
        "logs": {},
    }
    # warm the kernels (numba's cache makes this quick after the first run)
    run_dtem(CARMEN / "seattle-corrected.log.gz")
    for name in args.logs.split(","):
        log = CARMEN / f"{name}-corrected.log.gz"
        d = run_dtem(log)
        scans, queries = d.pop("_scans"), d.pop("_event_scans")
        b = run_baseline(scans, queries)
        ratio = d["verify_per_event"]["p50_ms"] / max(b["verify_per_query"]["p50_ms"], 1e-9)
        entry: dict[str, Any] = {
            "dtem": d,
            "baseline": b,
            "p50_ratio_dtem_over_baseline": round(ratio, 2),
        }
        if args.node:
            entry["node"] = run_node(log, lock_step=False)
            entry["node_lock_step"] = run_node(log, lock_step=True)
        out["logs"][name] = entry
        print(f"{name}: done", file=sys.stderr)
    out["machine"]["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
