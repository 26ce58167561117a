"""Benchmark of the core learner: numba kernels against the pure-Python reference.

Run: ``python tools/bench/core.py [--quick] [--sizes 1000,10000,...]``; prints
one JSON object on stdout (progress on stderr). Every figure is a median of
``--repeats`` timed windows, measured in this process on the same synthetic
stream, the learners' windows taking turns (a ratio is the median of each
round's ratio): random walks through a world of P places with about 10 places per
event class (each place's class fixed for the world, every walk starting
anywhere, mostly forward, random jumps), timing jittered by 5 %. The map is
grown on walks through the world and timed on a new walk through it, so the
window mostly recognises places and the map keeps about its size.
"""

from __future__ import annotations

import argparse
import gc
import json
import operator
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from dtem.core import Learner, Params
from dtem.core import graph as g
from dtem.core.clustering import Clusterer
from dtem.core.reference import ReferenceLearner

JITTER, JUMPS, S_MIN = 0.05, 0.02, 0.8
WORLD_SEED = 7
MIN_WINDOW = 20_000  # events per timed window at least


def world(places: int) -> np.ndarray:
    """The event class of each of ``places`` places, about 10 places a class:
    one world per size, whichever walk goes through it."""
    rng = np.random.default_rng([WORLD_SEED, places])
    return rng.integers(0, max(1, places // 10), places)


def walk(n: int, places: int, seed: int, t0: float = 0.0) -> tuple[np.ndarray, ...]:
    """``n`` events of a random walk (``seed``) through the world of ``places``
    places: arrays t, cls, similarity."""
    rng = np.random.default_rng(seed)
    cls_of = world(places)
    steps = np.where(rng.random(n) < 1.0 - JUMPS, 1, rng.integers(-50, 51, n))
    place = (rng.integers(places) + np.cumsum(steps)) % places  # from anywhere
    t = t0 + np.cumsum(np.maximum(0.05, 1.0 + JITTER * rng.standard_normal(n)))
    s = rng.uniform(S_MIN, 1.0, n)
    return t, cls_of[place].astype(np.int64), s


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def read_all(updates: list[Any]) -> None:
    """Read every field of every Update (a batch builds its Updates on first read)."""
    for u in updates:
        u.values()


def doubling_seconds(snap: bytes) -> float:
    """Seconds to double a map's receptor and edge storage (a diagnostic: it
    reaches into the store). Amortized, a doubling costs this over as many
    new receptors as the map had."""
    st = Learner.from_bytes(snap)._g
    gc.collect()
    t0 = time.perf_counter()
    st.ensure(receptors=st.rf.shape[1], edges=st.ef.shape[1])
    return time.perf_counter() - t0


def median_rate(fn: Callable[[], int], repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = fn()
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def grown(cls: type, receptors: int, seed: int = 0) -> tuple[Any, float]:
    """A learner whose map holds about ``receptors`` receptors, and its clock.

    P = receptors places, about one receptor per place once the walk has
    covered them, so every map size has about 10 receptors per event class.
    """
    lrn = cls(Params(), modality="bench")
    places = max(20, receptors)
    t_end = 0.0
    while lrn.stats()["receptors"] < receptors:
        t, k, s = walk(max(1000, receptors // 4), places, seed, t_end)
        seed += 1
        if isinstance(lrn, Learner):
            lrn.feed_events(t, k, s)
        else:
            for i in range(t.size):
                lrn.feed_event(float(t[i]), int(k[i]), float(s[i]))
        t_end = float(t[-1])
    return lrn, t_end


def bench_events(sizes: list[int], ref_max: int, window: int, repeats: int) -> list[dict[str, Any]]:
    """Events/s at each map size. Each timed window starts from the same grown
    map (restored from its snapshot), so the map stays at its size. The
    figures' windows take turns (numba's four, then the reference's, in each
    round), so that a round's ratios compare two learners under the same load
    of this shared machine; ratios are medians of the rounds' ratios."""
    rows = []
    for size in sizes:
        log(f"events: growing a map of {size} receptors")
        row: dict[str, Any] = {"receptors": size}
        lrn, t_end = grown(Learner, size)
        snap = lrn.to_bytes()
        row["receptors_actual"] = lrn.stats()["receptors"]
        row["edges_actual"] = lrn.stats()["edges"]
        # long enough that the first pass over the map does not weigh: 2000
        # events at 10k receptors visit about each receptor once (and, after a
        # gc pass had evicted the map, ran at two thirds of the rate)
        n = max(MIN_WINDOW, min(window, size // 5))
        t, k, s = walk(n, max(20, size), 1000, t_end)
        tl, kl, sl = t.tolist(), k.tolist(), s.tolist()

        def timed(feed: Callable[[Any], None], restore: Callable[[], Any]) -> float:
            """One window's events/s."""
            # a gc pass walks the whole heap and evicts the map from the
            # caches: before the restore, so that every figure (kernel alone
            # too) starts from a map just written, as a running node's map is
            # in use; the restored objects are then frozen, so that no gc pass
            # during the window walks them (the reference's map is all Python
            # objects)
            gc.collect()
            fresh = restore()
            gc.freeze()
            t0 = time.perf_counter()
            feed(fresh)
            rate = n / (time.perf_counter() - t0)
            gc.unfreeze()
            return rate

        def per_call(x: Any) -> None:
            for i in range(n):
                x.feed_event(tl[i], kl[i], sl[i])

        def kernel_only() -> float:
            """The event kernel alone on the same window, storage grown beforehand:
            what feed_events costs without building its Update objects."""
            gc.collect()
            st = Learner.from_bytes(snap)._g  # a diagnostic: reaches into the store
            st.ensure(receptors=n, edges=st.edges_per_event() * n, max_cls=int(k.max()))
            wi, wf = st.out_layout()
            oi, of = np.empty((n, wi), dtype=np.int64), np.empty((n, wf))
            has = np.zeros(n, dtype=np.int64)
            t0 = time.perf_counter()
            done = g.feed_events_kernel(*st.arrays(), t, k, s, has, oi, of)
            rate = n / (time.perf_counter() - t0)
            assert done == n, (done, n)
            return rate

        def restore() -> Learner:
            # room for the window: whether it happens to straddle a doubling of
            # the storage is luck; the doubling is measured on its own below
            x = Learner.from_bytes(snap)
            x.reserve(n)
            return x

        figures: dict[str, Callable[[], float]] = {
            "numba_batch": lambda: timed(lambda x: x.feed_events(t, k, s), restore),
            "numba_batch_read": lambda: timed(lambda x: read_all(x.feed_events(t, k, s)), restore),
            "numba_per_call": lambda: timed(per_call, restore),
            "numba_kernel_only": kernel_only,
        }
        if size <= ref_max:
            log(f"events: reference at {size} receptors")
            ref, _ = grown(ReferenceLearner, size)
            ref_snap = ref.to_bytes()
            # the same window as numba's: a part of it would not be the same stream
            figures["reference"] = lambda: timed(
                per_call, lambda: ReferenceLearner.from_bytes(ref_snap)
            )
        rounds: dict[str, list[float]] = {name: [] for name in figures}
        for _ in range(repeats):
            for name, window_rate in figures.items():
                rounds[name].append(window_rate())
        row["doubling_s"] = doubling_seconds(snap)
        row["window_events"] = n
        for name, rates in rounds.items():
            row[f"{name}_events_per_s"] = statistics.median(rates)
        if "reference" in rounds:
            for name in ("batch", "per_call", "kernel_only"):
                ratios = map(operator.truediv, rounds[f"numba_{name}"], rounds["reference"])
                row[f"speedup_{name}_vs_reference"] = statistics.median(ratios)
        rows.append(row)
        log(json.dumps(row))
    return rows


def bench_clustering(dim: int, clusters: list[int], repeats: int) -> list[dict[str, Any]]:
    """Samples/s of the online clustering. The centres lie along a random walk
    in sensor space (steps of 0.6, radius 0.5), as a moving robot's readings
    do; samples follow the walk back and forth with noise 0.02 per value."""
    rows = []
    rng = np.random.default_rng(0)
    for n in clusters:
        log(f"clustering: {n} clusters at d={dim}")
        steps = rng.standard_normal((n, dim))
        steps *= 0.6 / np.linalg.norm(steps, axis=1, keepdims=True)
        centres = np.cumsum(steps, axis=0)
        p = Params().default_modality.clustering.model_copy(update={"radius": 0.5})
        clu = Clusterer(p)
        for c in centres:
            clu.step(c)
        assert clu.n_centres == n, clu.n_centres
        # a route that wanders along the walk: forward and back, with jumps
        moves = np.where(rng.random(400_000) < 0.97, rng.choice([-1, 1], 400_000), 0)
        jumps = rng.random(400_000) < 0.002
        pos = np.empty(400_000, dtype=np.int64)
        at = 0
        for i in range(pos.size):
            at = int(rng.integers(0, n)) if jumps[i] else min(max(at + moves[i], 0), n - 1)
            pos[i] = at
        route = np.repeat(pos, 3)  # about 3 samples per place

        def run(m: int = 20_000) -> int:
            start = int(rng.integers(0, route.size - m))
            ys = centres[route[start : start + m]] + 0.02 * rng.standard_normal((m, dim))
            for y in ys:
                clu.step(y)
            return m

        rows.append({"dim": dim, "clusters": n, "samples_per_s": median_rate(run, repeats),
                     "max_links_per_centre": int(clu.deg.max())})  # fmt: skip
        log(json.dumps(rows[-1]))
    return rows


def bench_memory_and_snapshot(edges: int) -> dict[str, Any]:
    log(f"snapshot: growing a map with {edges} edges")
    lrn = Learner(Params(), modality="bench")
    seed, t_end = 0, 0.0
    while lrn.stats()["edges"] < edges:
        t, k, s = walk(250_000, edges, seed, t_end)
        lrn.feed_events(t, k, s)
        seed, t_end = seed + 1, float(t[-1])
    st = lrn._g
    # a record is both views of one memory: its float view's column is the record
    per_receptor = st.rf.strides[1] + st.rl.strides[1]  # and the list tails apart
    per_edge = st.ef.strides[1]
    saves, loads, size = [], [], 0
    for _ in range(3):
        t0 = time.perf_counter()
        data = lrn.to_bytes()
        saves.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        Learner.from_bytes(data)
        loads.append(time.perf_counter() - t0)
        size = len(data)
    stats = lrn.stats()
    return {
        "edges": stats["edges"],
        "receptors": stats["receptors"],
        "bytes_per_receptor": per_receptor,
        "bytes_per_edge": per_edge,
        "edge_fields": {"float64": g.NEF, "int32": g.NEI},
        "snapshot_bytes": size,
        "snapshot_save_s": statistics.median(saves),
        "snapshot_load_s": statistics.median(loads),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000,1000000", help="map sizes (receptors)")
    ap.add_argument(
        "--reference-max", type=int, default=10_000, help="largest map for the reference"
    )
    ap.add_argument(
        "--window",
        type=int,
        default=200_000,
        help=f"largest timed window, events (a window is size/5, at least {MIN_WINDOW})",
    )
    ap.add_argument("--repeats", type=int, default=5, help="timed windows per figure (median)")
    ap.add_argument(
        "--snapshot-edges", type=int, default=1_000_000, help="edges of the snapshot-timing map"
    )
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.quick:
        sizes, args.window, args.repeats, args.snapshot_edges = [1000, 10_000], 20_000, 3, 20_000
    # warm the kernels (numba cache) so compile time is not measured
    Learner(modality="w").feed_events(*walk(100, 50, 0))
    events = bench_events(sizes, args.reference_max, args.window, args.repeats)
    clustering = bench_clustering(90, [1000, 10_000], args.repeats)
    memory = bench_memory_and_snapshot(args.snapshot_edges)
    by_size = {r["receptors"]: r for r in events}
    small, large = by_size[min(by_size)], by_size[max(by_size)]
    summary = {
        "batch_cost_ratio_largest_vs_smallest": small["numba_batch_events_per_s"]
        / large["numba_batch_events_per_s"],
        "per_call_cost_ratio_largest_vs_smallest": small["numba_per_call_events_per_s"]
        / large["numba_per_call_events_per_s"],
    }
    out = {
        "machine": {"python": platform.python_version(), "cpus": __import__("os").cpu_count()},
        "stream": {
            "world": "one per size, place classes fixed (WORLD_SEED)",
            "places_per_class": 10,
            "receptors_per_place": 1,
            "jumps": JUMPS,
            "timing_jitter": JITTER,
            "similarity_min": S_MIN,
        },
        "events": events,
        "clustering": clustering,
        "memory_and_snapshot": memory,
        "summary": summary,
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
