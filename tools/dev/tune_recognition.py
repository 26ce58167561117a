"""Leave-one-log-out choice of the recognition parameters (developer script).

    python tools/dev/tune_recognition.py [--grid inlier=0.1,0.15 confirm=20,40,80]
    python tools/dev/tune_recognition.py --grid "sideways=(),-1.5;1.5"

For every setting of the grid (the ``laser`` modality's
:class:`~dtem.core.params.RecognitionParams`, the rest at their defaults)
and every shared laser log with timestamps (freiburg-079, intel, aces,
seattle; orebro has none, the sonar file has no verifier), replays the log
in process and scores it as ``dtem eval`` does (every scan a query). Then,
for each log, the setting with the best mean AUC-PR over the *other* logs
is the leave-one-out choice, and the log's score with it is its honest
figure; the best setting for the log itself is the tuned one. JSON on
stdout; progress on stderr.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
CARMEN = ROOT / ".." / "shared" / "data" / "carmen"
LOGS = ("freiburg-079", "intel", "aces", "seattle")


def _value(text: str) -> Any:
    if text == "()" or ";" in text:  # a tuple: "0;-0.3;0.3", "()" for none
        return tuple(float(x) for x in text.strip("()").split(";") if x)
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def laser_events(log: str, setting: dict[str, Any]) -> tuple[Any, list[Any]]:
    """``(scans, events)`` of shared log ``log`` replayed in process with the
    ``laser`` modality's recognition parameters changed by ``setting``."""
    from dtem.tools import evaluate as ev
    from dtem.tools.logs import load_scans
    from dtem.tools.replay import replay

    from dtem.core import Params

    p = Params()
    laser = p.modalities["laser"]
    assert laser.recognition is not None
    rec = laser.recognition.model_copy(update=setting)
    modalities = {**p.modalities, "laser": laser.model_copy(update={"recognition": rec})}
    path = CARMEN / f"{log}-corrected.log.gz"
    _, updates = replay(
        path, modalities=["laser"], params=p.model_copy(update={"modalities": modalities})
    )
    events = [
        ev.Event(
            t=u.t,
            modality="laser",
            hypotheses=tuple(
                ev.EventHypothesis(h.id, h.seq_id, h.activity, h.pose, h.sensors, h.confidence)
                for h in u.hypotheses
            ),
            receptors=u.receptors,
        )
        for u in updates["laser"]
    ]
    return load_scans(path), events


def score(log: str, setting: dict[str, Any]) -> dict[str, float]:
    from dtem.tools import evaluate as ev

    scans, events = laser_events(log, setting)
    s = ev.score_events(scans, events, every_scan=True)
    return {"auc_pr": s.auc_pr, "r_at_99p": s.r_at_99p}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--grid",
        nargs="+",
        default=["inlier=0.1,0.15", "confirm=20,40,80"],
        metavar="NAME=V1,V2",
        help="RecognitionParams fields and the values to try",
    )
    ap.add_argument("--logs", default=",".join(LOGS))
    args = ap.parse_args()
    names, values = [], []
    for g in args.grid:
        name, _, vals = g.partition("=")
        names.append(name)
        values.append([_value(v) for v in vals.split(",")])
    settings = [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values)]
    logs = args.logs.split(",")
    table: list[dict[str, Any]] = []
    for setting in settings:
        row: dict[str, Any] = {"setting": setting}
        for log in logs:
            row[log] = score(log, setting)
            print(f"{setting} {log}: {row[log]}", file=sys.stderr)
        table.append(row)
    loo: dict[str, Any] = {}
    for log in logs:
        others = [x for x in logs if x != log]

        def mean_others(row: dict[str, Any], others: list[str] = others) -> float:
            return float(sum(row[x]["auc_pr"] for x in others)) / len(others)

        def own(row: dict[str, Any], log: str = log) -> float:
            return float(row[log]["auc_pr"])

        chosen = max(table, key=mean_others)
        tuned = max(table, key=own)
        loo[log] = {
            "leave_one_out": {"setting": chosen["setting"], **chosen[log]},
            "tuned": {"setting": tuned["setting"], **tuned[log]},
        }
    print(json.dumps({"grid": table, "per_log": loo}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
