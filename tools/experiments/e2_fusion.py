"""Experiment 2 (thesis 5.2.2): sensor fusion in simulation.

Question: in a world where one modality alone confuses places, does fusing a
second and a third modality (cross edges, ALGORITHM §5) tell them apart?

Setup: the ``aliased`` world: four rooms identical for every sensor except
that A has a glass pane (the sonar sees it, the laser looks through), B has
poles (the laser sees them, the sonar does not), C both, D neither; the ring
corridor between them is 4-fold symmetric. Modalities: ``laser`` (180 beams),
``sonar`` (16-sonar ring), ``odometry`` (speed, turn rate). Runs: each
modality alone, laser + sonar, laser + odometry, all three. Figures: AUC-PR
and R@99P of each modality's events (revisit convention of the data README),
and *room accuracy*: of the laser's counted answers given inside a room (within
1.5 m of A–D), the share whose answer lies in the same room.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .common import Backend, InProcess, Run, figure, params_for, save, score_with_baselines

NAME = "fusion-sim"
TITLE = "one vs two vs three modalities in an aliased world (thesis 5.2.2)"

CONFIGS: list[list[str]] = [
    ["laser"],
    ["sonar"],
    ["odometry"],
    ["laser", "sonar"],
    ["laser", "odometry"],
    ["laser", "sonar", "odometry"],
]
ROOMS = ("A", "B", "C", "D")
ROOM_RADIUS = 1.5
RAW_MIN_AGE = 30.0  # s: a scan is on a later visit of its room past this


def room_accuracy(sim: Any, run: Run, modality: str) -> dict[str, Any]:
    """Of the counted answers given in a room, the share placed in that same room,
    and the confusion counts ``{query room: {answer room: n}}``."""
    from dtem.tools.evaluate import MIN_AGE, event_scan_indices, receptor_creation

    centres = np.array([sim.world.places[r] for r in ROOMS])
    events = run.events[modality]
    created = receptor_creation(events) if events else np.zeros(0, dtype=np.int64)

    def room_of(xy: Sequence[float]) -> int:
        d = np.hypot(centres[:, 0] - xy[0], centres[:, 1] - xy[1])
        k = int(np.argmin(d))
        return k if d[k] <= ROOM_RADIUS else -1

    # where the robot was at each event (the lists of a mesh carry no event pose)
    where = sim.poses[event_scan_indices(sim.t, events)] if events else sim.poses[:0]
    conf = {r: dict.fromkeys(ROOMS, 0) for r in ROOMS}
    right = total = 0
    later = [0, 0]  # right, total: in a room seen before (as raw_matching counts)
    first_in: dict[int, float] = {}  # room -> time of the first event in it
    for e, pose in zip(events, where, strict=True):
        q_here = room_of(pose)
        if q_here >= 0:
            first_in.setdefault(q_here, e.t)
        if not e.hypotheses:
            continue
        top = e.hypotheses[0]
        if top.pose is None or not e.t - events[int(created[top.id])].t > MIN_AGE:
            continue
        q = q_here
        if q < 0:
            continue
        a = room_of(top.pose)
        total += 1
        if a >= 0:
            conf[ROOMS[q]][ROOMS[a]] += 1
        right += a == q
        if e.t - first_in[q] > RAW_MIN_AGE:
            later[0] += a == q
            later[1] += 1
    return {"answers_in_rooms": total, "room_accuracy": right / total if total else None,
            "room_accuracy_later_visits": later[0] / later[1] if later[1] else None,
            "answers_on_later_visits": later[1], "confusion": conf}  # fmt: skip


def raw_matching(sim: Any, window: int = 8, min_age: float = RAW_MIN_AGE) -> dict[str, Any]:
    """What the raw samples allow: room accuracy of matching each scan taken in
    a room, on a later visit (its room seen more than ``min_age`` s before),
    to its nearest older scan in a room, by the laser's ranges, the sonar's,
    both (each scaled by its range limit), and both over the last ``window``
    steps (sequence matching). A yardstick for the fused answers, not a
    method of dtem: it reads every old sample and the rooms' poses."""
    steps = list(sim.steps(["laser", "sonar"]))
    t = np.array([s[0] for s in steps])
    centres = np.array([sim.world.places[r] for r in ROOMS])
    d = np.hypot(*(sim.poses[:, None, :2] - centres[None]).transpose(2, 0, 1))
    rooms = np.where(d.min(axis=1) <= ROOM_RADIUS, d.argmin(axis=1), -1)
    laser = np.array([s[1]["laser"] for s in steps], dtype=np.float64)
    sonar = np.array([s[1]["sonar"] for s in steps], dtype=np.float64)
    both = np.hstack([laser / laser.max(), sonar / sonar.max()])
    out: dict[str, Any] = {}
    for name, x, w in (("laser", laser, 1), ("sonar", sonar, 1), ("both", both, 1),
                       (f"both, sequence of {window}", both, window)):  # fmt: skip
        right = total = 0
        for i in np.flatnonzero(rooms >= 0):
            old = np.flatnonzero((t < t[i] - min_age) & (rooms >= 0))
            old = old[old >= w - 1] if i >= w - 1 else old[:0]
            if not (rooms[old] == rooms[i]).any():
                continue  # a first visit: no right answer exists
            dist = sum(np.linalg.norm(x[old - k] - x[i - k], axis=1) for k in range(w))
            total += 1
            right += int(rooms[old[np.argmin(dist)]] == rooms[i])
        out[name] = round(right / total, 3) if total else None
    out["scans"] = total
    return out


def run(
    full: bool = False,
    out: Path | None = None,
    *,
    backend: Backend | None = None,
    duration: float | None = None,
    configs: Sequence[Sequence[str]] | None = None,
) -> dict[str, Any]:
    from dtem.tools.sim import SimConfig, simulate

    be = backend or InProcess()
    dur = duration or (1800.0 if full else 900.0)
    sim = simulate("aliased", SimConfig(duration=dur), seed=1)
    scans = sim.scans()
    rows = []
    baselines: dict[str, Any] = {}
    for mods in configs or CONFIGS:
        mods = list(mods)
        r = be.run(params_for(mods), mods, sim.steps(mods))
        sc = score_with_baselines(scans, r.events, baselines="laser" in mods and not baselines)
        row: dict[str, Any] = {"modalities": mods, "stats": r.stats}
        for m in mods:
            row[m] = sc[f"dtem[{m}]"].summary()
        if "laser" in mods:
            row["laser_rooms"] = room_accuracy(sim, r, "laser")
        if not baselines and "laser" in mods:
            baselines = {k: sc[k].summary() for k in ("nearest-neighbour", "sequence-10")}
        rows.append(row)
    res: dict[str, Any] = {"world": "aliased", "duration_s": dur, "steps": len(sim),
                           "runs": rows, "baselines_on_laser_scans": baselines,
                           "raw_matching_rooms": raw_matching(sim)}  # fmt: skip
    if out is not None:
        res["plots"] = [_plot(res, out)]
    return res


def _plot(res: dict[str, Any], out: Path) -> str:
    fig, ax = figure(2, 1, (5.5, 3.8))
    labels, auc, r99, rooms = [], [], [], []
    for row in res["runs"]:
        m = "laser" if "laser" in row["modalities"] else row["modalities"][0]
        labels.append("+".join(row["modalities"]) + ("" if m == "laser" else f"\n({m})"))
        auc.append(row[m]["auc_pr"] or 0.0)
        r99.append(row[m]["r_at_99p"] or 0.0)
        rooms.append((row.get("laser_rooms") or {}).get("room_accuracy") or 0.0)
    x = np.arange(len(labels))
    ax[0, 0].bar(x - 0.2, auc, 0.4, label="AUC-PR")
    ax[0, 0].bar(x + 0.2, r99, 0.4, label="R@99P")
    for key, style in (("nearest-neighbour", "--"), ("sequence-10", ":")):
        b = res["baselines_on_laser_scans"].get(key)
        if b:
            ax[0, 0].axhline(b["auc_pr"], ls=style, c="k", lw=1, label=f"{key} (laser)")
    ax[0, 0].set_xticks(x, labels, fontsize=7, rotation=20)
    ax[0, 0].set(ylabel="score", title="laser's events (or the lone modality's)")
    ax[0, 0].legend(fontsize=7)
    ax[0, 1].bar(x, rooms)
    ax[0, 1].set_xticks(x, labels, fontsize=7, rotation=20)
    ax[0, 1].set(ylabel="share", title="laser answers in a room naming that room", ylim=(0, 1))
    return save(fig, out, "exp-fusion-sim.png")
