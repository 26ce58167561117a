"""Experiment 5 (thesis 5.5.4, 5.5.5): laser plus manual landmarks; attaching and
comparing landmark information.

Question: after landmarks have been typed in at a few places, does the laser
alone name the right landmark when the robot passes there again?

Setup: freiburg-079. Landmark places are chosen from the ground truth: places
the robot passes at least three times (passes more than 30 s apart), at least
8 m from each other, the most visited first (4 places; 8 with ``--full``).
A *pass* is a run of scans within 1.5 m of a place. During the first 60 % of
the log, a ``landmarks`` modality receives the place's label once per pass
(on entering, as ``dtem landmark`` would send it: an event of class = label,
s = 1), fused with the ``laser`` learner. In the remaining 40 % no landmark is
given: at each laser event the label attached to the top hypothesis is its
strongest cross edge from a landmark mirror (``Learner.cross_inputs``). A test
pass is *named* by the label most often attached during it. Precision = right
names / named passes, recall = right names / test passes. False names: test
events more than 3 m from every place that attach a label. Baseline: the
nearest-neighbour scan match (tools/evaluate.py) of each test scan among the
scans older than 60 s; a scan matched to a labelled training pass gets that
label, a pass the label most of its scans got.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from dtem.core import Learner, Params
from dtem.core.types import Pose, Update

from .common import InProcess, LandmarkLearner, figure, params_for, save
from .e3_laser import log_path

NAME = "landmarks"
TITLE = "laser + manual landmarks, naming them again (thesis 5.5.4, 5.5.5)"

RADIUS = 1.5
TRAIN = 0.6


class _Probe:
    """The laser learner, noting after each event which landmark its top
    hypothesis is attached to: ``(t, remote landmark receptor id | None, weight)``."""

    def __init__(self, params: Params) -> None:
        self.learner = Learner(params, modality="laser")
        self.attached: list[tuple[float, int | None, float]] = []

    def feed_sample(self, t: float, x: Any, pose: Pose | None = None) -> Update | None:
        u = self.learner.feed_sample(t, x, pose)
        if u is not None:
            best: tuple[int | None, float] = (None, 0.0)
            if u.hypotheses:
                for mod, rid, omega in self.learner.cross_inputs(u.hypotheses[0].id):
                    if mod == "landmarks":
                        best = (rid, omega)
                        break
            self.attached.append((u.t, *best))
        return u

    def feed_remote(self, modality: str, hyps: Any, t: float | None = None) -> None:
        self.learner.feed_remote(modality, hyps, t)


def _passes(inside: np.ndarray, t: np.ndarray, gap: float = 30.0) -> list[tuple[int, int]]:
    """Runs ``[a, b]`` of scans inside a zone; runs less than ``gap`` s apart join."""
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return []
    runs = [[int(idx[0]), int(idx[0])]]
    for i in idx[1:]:
        if t[i] - t[runs[-1][1]] <= gap:
            runs[-1][1] = int(i)
        else:
            runs.append([int(i), int(i)])
    return [(a, b) for a, b in runs]


def choose_places(poses: np.ndarray, t: np.ndarray, k: int) -> list[int]:
    """Scan indices of ``k`` landmark places (see the module docstring)."""
    cands = []
    for i in range(0, poses.shape[0], 20):
        inside = np.hypot(*(poses[:, :2] - poses[i, :2]).T) <= RADIUS
        n = len(_passes(inside, t))
        if n >= 3:
            cands.append((-n, i))
    chosen: list[int] = []
    for _, i in sorted(cands):
        if all(np.hypot(*(poses[i, :2] - poses[j, :2])) >= 8.0 for j in chosen):
            chosen.append(i)
        if len(chosen) == k:
            break
    return chosen


def run(full: bool = False, out: Path | None = None, *, backend: Any = None) -> dict[str, Any]:
    from dtem.tools.evaluate import baseline_matches
    from dtem.tools.logs import load_scans
    from dtem.tools.publish import split_scans

    path = log_path("freiburg-079")
    if not path.is_file():
        return {"skipped": f"{path} is absent"}
    scans = load_scans(path)
    t = np.array([s.t for s in scans])
    poses = np.array([s.pose for s in scans])
    places = choose_places(poses, t, 8 if full else 4)
    labels = [f"L{j}" for j in range(len(places))]
    t_split = t[0] + TRAIN * (t[-1] - t[0])
    zone = np.full(len(scans), -1)
    passes: list[tuple[int, int, int]] = []  # (place, first, last scan)
    for j, i in enumerate(places):
        inside = np.hypot(*(poses[:, :2] - poses[i, :2]).T) <= RADIUS
        zone[inside] = j
        passes += [(j, a, b) for a, b in _passes(inside, t)]
    passes.sort(key=lambda p: p[1])
    given = {a: j for j, a, _ in passes if t[a] < t_split}  # entry scan -> place

    params = params_for(["laser", "landmarks"])
    probe = _Probe(params)
    marks = LandmarkLearner(params)
    steps = []
    for i, (ts, smp, pose) in enumerate(split_scans(scans, ["laser"])):
        if i in given:
            smp = {**smp, "landmarks": np.array([given[i]], dtype=np.float32)}
        steps.append((ts, smp, pose))
    from dtem.core.fusion import run_fused

    ups = run_fused({"laser": probe, "landmarks": marks}, steps)
    rid_cls = {u.created: u.cls for u in ups["landmarks"] if u.created is not None}

    at = np.array([a[0] for a in probe.attached])
    ev_scan = np.searchsorted(t, at - 1e-6)
    named_label = [None if rid is None else rid_cls.get(rid) for _, rid, _ in probe.attached]
    test = [(j, a, b) for j, a, b in passes if t[a] >= t_split]

    # baseline: nearest neighbour of every test pass scan
    q = np.unique(np.concatenate([np.arange(a, b + 1) for _, a, b in test])) if test else None
    nn = baseline_matches(scans, q)["nearest-neighbour"] if test else None
    nn_label = {}
    if nn is not None:
        for qi, ans, sc in zip(nn.query, nn.answer, nn.score, strict=True):
            ok = not np.isnan(sc) and t[ans] < t_split and zone[ans] >= 0
            nn_label[int(qi)] = int(zone[ans]) if ok else None

    def score(pass_names: list[int | None]) -> dict[str, Any]:
        named = [(n, j) for n, (j, _, _) in zip(pass_names, test, strict=True) if n is not None]
        right = sum(n == j for n, j in named)
        return {"test_passes": len(test), "named": len(named), "right": right,
                "precision": right / len(named) if named else None,
                "recall": right / len(test) if test else None}  # fmt: skip

    dtem_names, nn_names = [], []
    for _, a, b in test:
        sel = [named_label[k] for k in np.flatnonzero((ev_scan >= a) & (ev_scan <= b))]
        c = Counter(x for x in sel if x is not None)
        dtem_names.append(c.most_common(1)[0][0] if c else None)
        c2 = Counter(nn_label.get(i) for i in range(a, b + 1) if nn_label.get(i) is not None)
        nn_names.append(c2.most_common(1)[0][0] if c2 else None)
    far = np.hypot(*(poses[ev_scan][:, None, :2] - poses[places][None, :, :2]).transpose(2, 0, 1))
    outside = (far.min(axis=1) > 3.0) & (at >= t_split)
    false_names = int(sum(1 for k in np.flatnonzero(outside) if named_label[k] is not None))
    res: dict[str, Any] = {
        "log": "freiburg-079",
        "places": [
            {
                "label": labels[j],
                "pose": [round(float(v), 2) for v in poses[i]],
                "passes": sum(p[0] == j for p in passes),
                "given": sum(v == j for v in given.values()),
            }
            for j, i in enumerate(places)
        ],
        "landmark_inputs": len(given),
        "landmark_receptors": len(rid_cls),
        "laser_cross_edges_from_landmarks": probe.learner.stats()["cross_edges"],
        "dtem": score(dtem_names),
        "nearest_neighbour": score(nn_names),
        "test_events_far_from_places": int(outside.sum()),
        "false_names_far_from_places": false_names,
        "passes": [
            {
                "label": labels[j],
                "t": round(float(t[a]), 1),
                "dtem": None if d is None else labels[d],
                "nearest_neighbour": None if n is None else labels[n],
            }
            for (j, a, _), d, n in zip(test, dtem_names, nn_names, strict=True)
        ],
    }
    if out is not None:
        res["plots"] = [_plot(res, poses, places, test, dtem_names, out)]
    return res


def _plot(
    res: dict[str, Any], poses: np.ndarray, places: list[int], test: list[Any],
    names: list[Any], out: Path,
) -> str:  # fmt: skip
    fig, ax = figure(2, 1, (5.0, 4.0))
    ax[0, 0].plot(poses[:, 0], poses[:, 1], lw=0.3, c="0.6")
    for j, i in enumerate(places):
        ax[0, 0].plot(*poses[i, :2], "o", ms=8)
        ax[0, 0].annotate(f"L{j}", poses[i, :2], fontsize=9)
    for (j, a, _), n in zip(test, names, strict=True):
        c = "g" if n == j else ("r" if n is not None else "k")
        ax[0, 0].plot(*poses[a, :2], "x", c=c, ms=6)
    ax[0, 0].set(title="places; test passes: named right (g), wrong (r), not (k)")
    ax[0, 0].set_aspect("equal")
    keys = ["dtem", "nearest_neighbour"]
    x = np.arange(2)
    ax[0, 1].bar(x - 0.2, [res[k]["precision"] or 0 for k in keys], 0.4, label="precision")
    ax[0, 1].bar(x + 0.2, [res[k]["recall"] or 0 for k in keys], 0.4, label="recall")
    ax[0, 1].set_xticks(x, ["dtem (laser, cross edges)", "nearest neighbour"])
    ax[0, 1].set(ylim=(0, 1), title="naming the landmark on test passes")
    ax[0, 1].legend(fontsize=7)
    return save(fig, out, "exp-landmarks.png")


_ = InProcess  # the experiment drives learners itself (it needs cross_inputs per event)
