"""Experiment 6: beyond the thesis, on freiburg-079.

(a) **Kidnap.** The learner maps the first half of the log; then the replay
jumps to other parts of the log seen before (4 jumps, 8 with ``--full``),
120 scans each. Relocalisation time: from the jump to the first event whose
top hypothesis is a counted, correct answer (README convention), and to the
first such answer with activity ≥ ``alpha_high`` (recognised). Beside it the
nearest-neighbour scan match: the first scan after the jump whose match is
correct (it has no confidence threshold, so this favours it).

(b) **Speed and time warping.** The first 1500 scans (all with ``--full``),
then the same scans again at 0.5×, 1× and 2× speed (timestamps stretched or
compressed), with time warping on (``c_t`` of ``Params()``) and off
(``c_t = 0``). Score: AUC-PR / R@99P of the second pass's events.

(c) **Anticipation under dropped events.** The same two passes at 1×; the
events of a first run are fed again (``feed_events``) with a share of the
second pass's events dropped (seeded), anticipation on and off.

(d) **Long run.** The whole log looped 3× (10× with ``--full``), time
continued: map size after each loop, events per second of wall time (this
machine, one run: not deterministic), AUC-PR of each loop's events.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dtem.core import Learner, Params

from .common import InProcess, figure, params_for, save, to_events
from .e3_laser import log_path

NAME = "beyond"
TITLE = "kidnap, speed and time warp, anticipation, long run"


def _shift(scans: Sequence[Any], t0: float, first_index: int) -> list[Any]:
    """Copies of ``scans`` whose clock starts at ``t0``, indexed from ``first_index``."""
    from dtem.tools.logs import Scan

    base = scans[0].t
    return [
        Scan(t=round(t0 + (s.t - base), 6), ranges=s.ranges, pose=s.pose, max_range=s.max_range,
             index=first_index + k, angle_min=s.angle_min, angle_max=s.angle_max)
        for k, s in enumerate(scans)
    ]  # fmt: skip


def _scaled(scans: Sequence[Any], t0: float, factor: float, first_index: int) -> list[Any]:
    """``scans`` replayed at ``factor`` × speed from ``t0``."""
    from dtem.tools.logs import Scan

    base = scans[0].t
    return [
        Scan(t=round(t0 + (s.t - base) / factor, 6), ranges=s.ranges, pose=s.pose,
             max_range=s.max_range, index=first_index + k, angle_min=s.angle_min,
             angle_max=s.angle_max)
        for k, s in enumerate(scans)
    ]  # fmt: skip


def score_span(
    scans: Sequence[Any], events: Sequence[Any], t_from: float, t_to: float = np.inf,
    truth: Any = None,
) -> dict[str, Any]:  # fmt: skip
    """AUC-PR etc. of the events with ``t_from <= t < t_to``, with the answers and
    receptor ages of the whole run (tools/evaluate.py's convention and curve)."""
    from dtem.tools.evaluate import (
        MIN_AGE,
        event_scan_indices,
        ground_truth,
        precision_recall,
        receptor_creation,
    )

    truth = truth or ground_truth(scans)
    q = event_scan_indices(truth.t, events)
    created = receptor_creation(events)
    sel = np.array([k for k, e in enumerate(events) if t_from <= e.t < t_to], dtype=np.int64)
    score = np.full(sel.size, np.nan)
    pose = np.zeros((sel.size, 3))
    recent = 0
    for a, k in enumerate(sel):
        e = events[k]
        if not e.hypotheses:
            continue
        top = e.hypotheses[0]
        c = int(created[top.id])
        if not e.t - events[c].t > MIN_AGE:
            recent += 1
            continue
        score[a] = top.activity
        pose[a] = top.pose if top.pose is not None else truth.poses[q[c]]
    correct = truth.at_pose(q[sel], pose)
    pr = precision_recall("dtem", score, correct, truth.is_revisit(q[sel]), recent)
    summary: dict[str, Any] = pr.summary()
    return summary


# -- (a) kidnap ----------------------------------------------------------------------


def kidnap(scans: Sequence[Any], params: Params, jumps: int) -> dict[str, Any]:
    from dtem.tools.evaluate import baseline_matches, event_scan_indices, ground_truth
    from dtem.tools.publish import split_scans

    base_n, seg_n = len(scans) // 2, 120
    starts = np.linspace(150, base_n - seg_n - 150, jumps).astype(int).tolist()
    stream = list(scans[:base_n])
    segs = []
    for s in starts:
        first = len(stream)
        stream += _shift(scans[s : s + seg_n], stream[-1].t + 2.0, first)
        segs.append((first, first + seg_n))
    r = InProcess().run(params, ["laser"], split_scans(stream, ["laser"]))
    ev = r.events["laser"]
    truth = ground_truth(stream)
    from dtem.tools.evaluate import MIN_AGE, receptor_creation

    q = event_scan_indices(truth.t, ev)
    created = receptor_creation(ev)
    nn = baseline_matches(stream, np.concatenate([np.arange(a, b) for a, b in segs]))
    nn_m = nn["nearest-neighbour"]
    nn_ok = truth.same_place(nn_m.query, nn_m.answer) & ~np.isnan(nn_m.score)
    rows = []
    for (a, b), src in zip(segs, starts, strict=True):
        tj = truth.t[a]
        first_any = first_conf = None
        for k, e in enumerate(ev):
            if not (a <= q[k] < b) or not e.hypotheses:
                continue
            top = e.hypotheses[0]
            c = int(created[top.id])
            if not e.t - ev[c].t > MIN_AGE or top.pose is None:
                continue
            if truth.at_pose(q[k : k + 1], np.array([top.pose]))[0]:
                first_any = first_any if first_any is not None else e.t - tj
                if top.activity >= params.alpha_high and first_conf is None:
                    first_conf = e.t - tj
        hits = nn_m.query[nn_ok & (nn_m.query >= a) & (nn_m.query < b)]
        nn_first = float(truth.t[hits[0]] - tj) if hits.size else None
        rows.append({"from_scan": src, "jump_t": round(float(tj), 1),
                     "dtem_first_correct_s": first_any, "dtem_first_recognised_s": first_conf,
                     "nn_first_correct_s": nn_first})  # fmt: skip

    def med(key: str) -> float | None:
        v = [x[key] for x in rows if x[key] is not None]
        return float(np.median(v)) if v else None

    seg_s = round(float(truth.t[segs[0][1] - 1] - truth.t[segs[0][0]]), 1)
    keys = ("dtem_first_correct_s", "dtem_first_recognised_s", "nn_first_correct_s")
    medians = {f"median_{k}": med(k) for k in keys}
    done = sum(x["dtem_first_correct_s"] is not None for x in rows)
    return {"segment_scans": seg_n, "segment_s": seg_s, "jumps": rows, **medians,
            "relocalised": done}  # fmt: skip


# -- (b) speed, (c) anticipation -----------------------------------------------------


def two_passes(scans: Sequence[Any], factor: float) -> list[Any]:
    second = _scaled(scans, scans[-1].t + 5.0, factor, len(scans))
    return list(scans) + second


def speed(scans: Sequence[Any], base: Params) -> list[dict[str, Any]]:
    from dtem.tools.evaluate import ground_truth
    from dtem.tools.publish import split_scans

    rows = []
    for factor in (0.5, 1.0, 2.0):
        stream = two_passes(scans, factor)
        truth = ground_truth(stream)
        t2 = stream[len(scans)].t
        for ct in (base.c_t, 0.0):
            p = base.model_copy(update={"c_t": ct})
            r = InProcess().run(p, ["laser"], split_scans(stream, ["laser"]))
            sc = score_span(stream, r.events["laser"], t2, truth=truth)
            rows.append({"speed": factor, "c_t": ct, **sc})
    return rows


def anticipation(scans: Sequence[Any], base: Params) -> list[dict[str, Any]]:
    from dtem.tools.evaluate import ground_truth
    from dtem.tools.publish import split_scans

    stream = two_passes(scans, 1.0)
    truth = ground_truth(stream)
    t2 = stream[len(scans)].t
    ev = InProcess().run(base, ["laser"], split_scans(stream, ["laser"])).events["laser"]
    u = np.random.default_rng(11).random(len(ev))
    rows = []
    for drop in (0.0, 0.1, 0.2, 0.3):
        keep = [e for e, x in zip(ev, u, strict=True) if e.t < t2 or x >= drop]
        for on in (True, False):
            lrn = Learner(base.model_copy(update={"anticipation": on}), modality="laser")
            ups = lrn.feed_events([e.t for e in keep], [e.cls for e in keep],
                                  [e.similarity for e in keep], [e.pose for e in keep])  # fmt: skip
            imagined = sum(len(x.imagined) for x in ups)
            sc = score_span(stream, to_events("laser", ups), t2, truth=truth)
            rows.append({"dropped": drop, "anticipation": on, "imagined": imagined, **sc})
    return rows


# -- (d) long run --------------------------------------------------------------------


def long_run(scans: Sequence[Any], params: Params, loops: int) -> dict[str, Any]:
    from dtem.tools.evaluate import ground_truth
    from dtem.tools.publish import split_scans

    from dtem.core.fusion import run_fused

    stream: list[Any] = []
    bounds = []
    for _ in range(loops):
        t0 = stream[-1].t + 5.0 if stream else scans[0].t
        bounds.append(t0)
        stream += _shift(scans, t0, len(stream))
    wall: list[float] = []

    def timed() -> Iterator[Any]:
        n = len(scans)
        for k, step in enumerate(split_scans(stream, ["laser"])):
            if k % n == 0:
                wall.append(time.perf_counter())
            yield step
        wall.append(time.perf_counter())

    lrn = Learner(params, modality="laser")
    ups = run_fused({"laser": lrn}, timed())["laser"]
    ev = to_events("laser", ups)
    truth = ground_truth(stream)
    rows = []
    ends = [*bounds[1:], np.inf]
    for k in range(loops):
        in_loop = [u for u in ups if bounds[k] <= u.t < ends[k]]
        sec = wall[k + 1] - wall[k]
        rows.append({"loop": k + 1, "events": len(in_loop),
                     "receptors": in_loop[-1].receptors if in_loop else None,
                     "edges": in_loop[-1].edges if in_loop else None,
                     "events_per_s": round(len(in_loop) / sec, 1), "wall_s": round(sec, 2),
                     **{x: score_span(stream, ev, bounds[k], ends[k], truth)[x]
                        for x in ("auc_pr", "r_at_99p", "answered", "correct")}})  # fmt: skip
    return {"loops": rows, "final": lrn.stats()}


def run(full: bool = False, out: Path | None = None, *, backend: Any = None) -> dict[str, Any]:
    from dtem.tools.logs import load_scans

    path = log_path("freiburg-079")
    if not path.is_file():
        return {"skipped": f"{path} is absent"}
    scans = load_scans(path)
    params = params_for(["laser"])
    part = scans if full else scans[:1500]
    res: dict[str, Any] = {
        "log": "freiburg-079",
        "kidnap": kidnap(scans, params, 8 if full else 4),
        "speed": speed(part, params),
        "anticipation": anticipation(part, params),
        "long_run": long_run(scans, params, 10 if full else 3),
    }
    if out is not None:
        res["plots"] = [_plot(res, out)]
    return res


def _plot(res: dict[str, Any], out: Path) -> str:
    fig, ax = figure(2, 2, (5.0, 3.6))
    k = res["kidnap"]["jumps"]
    x = np.arange(len(k))
    for i, (key, lab) in enumerate((("dtem_first_correct_s", "dtem correct"),
                                    ("dtem_first_recognised_s", "dtem recognised"),
                                    ("nn_first_correct_s", "nearest nb. correct"))):  # fmt: skip
        v = [j[key] if j[key] is not None else np.nan for j in k]
        ax[0, 0].bar(x + (i - 1) * 0.27, v, 0.27, label=lab)
    ax[0, 0].set(xlabel="kidnap", ylabel="s after the jump", title="relocalisation (gap: never)")
    ax[0, 0].legend(fontsize=7)
    for ct in sorted({r["c_t"] for r in res["speed"]}, reverse=True):
        rows = [r for r in res["speed"] if r["c_t"] == ct]
        ax[0, 1].plot([r["speed"] for r in rows], [r["auc_pr"] for r in rows], "o-",
                      label=f"c_t = {ct}")  # fmt: skip
    ax[0, 1].set(xscale="log", xlabel="speed of the second pass", ylabel="AUC-PR (2nd pass)",
                 title="time warping")  # fmt: skip
    ax[0, 1].legend(fontsize=7)
    for on in (True, False):
        rows = [r for r in res["anticipation"] if r["anticipation"] is on]
        ax[1, 0].plot([r["dropped"] for r in rows], [r["auc_pr"] for r in rows], "o-",
                      label=f"anticipation {'on' if on else 'off'}")  # fmt: skip
    ax[1, 0].set(xlabel="share of 2nd-pass events dropped", ylabel="AUC-PR (2nd pass)",
                 title="anticipation")  # fmt: skip
    ax[1, 0].legend(fontsize=7)
    lr = res["long_run"]["loops"]
    a = ax[1, 1]
    a.plot([r["loop"] for r in lr], [r["receptors"] for r in lr], "o-", label="receptors")
    a.plot([r["loop"] for r in lr], [r["edges"] for r in lr], "s-", label="edges")
    a.set(xlabel="loop", ylabel="map size", title="long run")
    b = a.twinx()
    b.plot([r["loop"] for r in lr], [r["auc_pr"] for r in lr], "^--", c="g", label="AUC-PR")
    b.set_ylabel("AUC-PR of the loop")
    a.legend(fontsize=7, loc="upper left")
    b.legend(fontsize=7, loc="lower right")
    return save(fig, out, "exp-beyond.png")
