"""Leave-one-log-out calibration of the laser's published confidence (developer script).

    python tools/dev/calibrate_confidence.py [--bins 10]

Replays every shared laser log with timestamps (freiburg-079, intel, aces,
seattle) in process with the calibration off, and takes each scan's answer
as ``dtem eval`` counts it (every scan a query; answers 60 s old or younger
left out): its raw score ``c`` and whether it is right. Platt scaling maps
the score to ``σ(A · logit(c) + B)``. For each log, ``(A, B)`` is fitted on
the *other* logs, each weighing as much as another (a building not seen
counts as much as a big one), and the held-out log's calibration is
measured before and after: the expected calibration error (ECE: the mean
gap between the confidence and the share right, over bins of confidence,
weighed by answers) and the Brier score. Then ``(A, B)`` fitted on all four
is the default (``RecognitionParams.calibration``). The ranking, so AUC-PR
and R@99P, does not move: the map is increasing. JSON on stdout, progress
on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np
from dtem.tools.dev.tune_recognition import LOGS, laser_events

EPS = 1e-6  # scores are clipped to [EPS, 1 - EPS] before the logit


def raw_answers(log: str) -> tuple[np.ndarray, np.ndarray]:
    """``(score, right)`` of every counted answer of ``log``, calibration off."""
    from dtem.tools import evaluate as ev

    scans, events = laser_events(log, {"calibration": None})
    a = ev.event_answers(scans, events, every_scan=True)
    kept = ~np.isnan(a.score)
    return a.score[kept], (a.correct & a.revisit)[kept]


def _logit(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, EPS, 1.0 - EPS)
    return np.log(c / (1.0 - c))


def fit(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """Platt's ``(A, B)``: weighted logistic regression of right on logit(score)
    by Newton's method, each part (a log) weighing 1 in all."""
    x = np.concatenate([_logit(s) for s, _ in parts])
    y = np.concatenate([r.astype(np.float64) for _, r in parts])
    w = np.concatenate([np.full(s.shape[0], 1.0 / max(s.shape[0], 1)) for s, _ in parts])
    a, b = 1.0, 0.0
    for _ in range(100):
        p = 1.0 / (1.0 + np.exp(-(a * x + b)))
        g = np.array([np.sum(w * (p - y) * x), np.sum(w * (p - y))])
        h = w * p * (1.0 - p)
        hess = np.array([[np.sum(h * x * x), np.sum(h * x)], [np.sum(h * x), np.sum(h)]])
        step = np.linalg.solve(hess + 1e-9 * np.eye(2), g)
        a, b = a - step[0], b - step[1]
        if np.abs(step).max() < 1e-10:
            break
    return float(a), float(b)


def calibrated(score: np.ndarray, a: float, b: float) -> np.ndarray:
    out = 1.0 / (1.0 + np.exp(-(a * _logit(score) + b)))
    return np.where(score <= 0.0, 0.0, out)


def calibration(conf: np.ndarray, right: np.ndarray, bins: int) -> dict[str, Any]:
    """ECE, Brier score and the share right per bin of confidence."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(conf, edges) - 1, 0, bins - 1)
    ece = 0.0
    table = []
    for k in range(bins):
        m = which == k
        if m.any():
            ece += m.sum() * abs(right[m].mean() - conf[m].mean())
            table.append([round(edges[k], 2), int(m.sum()), round(float(right[m].mean()), 3)])
    return {
        "ece": round(ece / max(conf.shape[0], 1), 4),
        "brier": round(float(np.mean((conf - right) ** 2)), 4),
        "bins": table,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bins", type=int, default=10, help="bins of confidence for the ECE")
    args = ap.parse_args()
    data = {}
    for log in LOGS:
        print(f"replaying {log}", file=sys.stderr)
        data[log] = raw_answers(log)
    out: dict[str, Any] = {"held_out": {}}
    for log in LOGS:
        a, b = fit([data[o] for o in LOGS if o != log])
        score, right = data[log]
        out["held_out"][log] = {
            "fit_on_the_others": [round(a, 4), round(b, 4)],
            "answers": int(score.shape[0]),
            "raw": calibration(score, right, args.bins),
            "calibrated": calibration(calibrated(score, a, b), right, args.bins),
        }
    a, b = fit(list(data.values()))
    out["all_logs"] = [round(a, 4), round(b, 4)]
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
