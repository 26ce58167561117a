"""Fuse the laser with a placebo motion: the log's own speed and turn samples,
shuffled in time (seeded), so the same values arrive without their order.
The control for ``dtem replay LOG --modalities laser,motion`` (docs/results.md,
"Fusing the laser with the robot's motion"): if the laser gains as much from
the placebo, the gain is a differently learned map, not the motion's evidence.

    python tools/dev/placebo_motion.py freiburg-079 --seed 1
"""

from __future__ import annotations

import argparse
import contextlib
import io
import itertools
import tempfile
from pathlib import Path

import numpy as np
from dtem.tools import evaluate as ev
from dtem.tools import publish
from dtem.tools.evaluate.scoring import score_events
from dtem.tools.logs import load_scans

from dtem.cli import main

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "carmen"


def run(log: str, seed: int) -> dict[str, float]:
    path = DATA / f"{log}-corrected.log.gz"
    scans = load_scans(path)
    real = [
        publish.motion_sample(a.pose, b.pose, b.t - a.t)
        for a, b in itertools.pairwise(scans)
        if a.pose is not None and b.pose is not None and b.t > a.t
    ]
    order = np.random.default_rng(seed).permutation(len(real))
    shuffled = iter([real[i] for i in order])
    publish.motion_sample = lambda before, after, dt: next(shuffled)
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "events.jsonl")
        with contextlib.redirect_stdout(io.StringIO()):
            main(["replay", str(path), "--modalities", "laser,motion", "--out", out])
        events = [e for e in ev.read_events(out) if e.modality == "laser"]
    r = score_events(scans, events, truth=ev.ground_truth(scans), every_scan=True)
    return {"auc_pr": r.auc_pr, "r_at_99p": r.r_at_99p, "correct": r.correct}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("log", help="a shared CARMEN log's name, e.g. freiburg-079")
    p.add_argument("--seed", type=int, default=1, help="the shuffle's seed")
    a = p.parse_args()
    print({"log": a.log, "seed": a.seed, **run(a.log, a.seed)})
