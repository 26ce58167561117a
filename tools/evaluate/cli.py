"""``dtem eval``: its parser, and the report as a table or JSON."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Iterable
from typing import Any

from .convention import VERIFY_K
from .scoring import Report, evaluate

__all__ = [
    "register",
]


def _table(report: Report) -> Iterable[str]:
    yield f"log: {report.log} ({report.scans} scans), {report.events} events"
    if report.lap_starts is not None:
        yield f"no poses: laps start at rows {list(report.lap_starts)}"
    yield (
        f"{'method':<22} {'AUC-PR':>7} {'R@100P':>7} {'R@99P':>7} "
        f"{'queries':>8} {'answered':>9} {'correct':>8} {'revisits':>9}"
    )

    def fmt(x: float) -> str:
        return "    n/a" if math.isnan(x) else f"{x:7.3f}"

    for r in report.results:
        yield (
            f"{r.name:<22} {fmt(r.auc_pr)} {fmt(r.r_at_100p)} {fmt(r.r_at_99p)} "
            f"{r.queries:>8} {r.answered:>9} {r.correct:>8} {r.revisits:>9}"
        )
    for r in report.results:
        if r.name.startswith("dtem") and r.thresholds.size:
            cells = [f"≥{c:.1f}: {fmt(prec).strip()} / {rec:.3f}" for c, prec, rec in r.at_levels()]
            yield f"{r.name} precision / recall at confidence " + ", ".join(cells)
    for r in report.results:
        if r.too_recent:
            yield f"{r.name}: {r.too_recent} answer(s) not counted, receptor 60 s old or younger"
    if report.queries == "scans":
        yield "(every scan a query; dtem answers with its newest event at or before it)"
    elif report.all_scans:
        yield "(baselines queried on all scans; dtem on its events)"


def _run(args: argparse.Namespace) -> int:
    from ..bags import log_source

    log = log_source(args.log, args.scan_topic, args.odom_topic)
    report = evaluate(
        log,
        args.events,
        queries=args.queries,
        all_scans=args.all_scans,
        verify_k=args.verify_k,
    )
    if args.json:
        print(json.dumps(report.to_json(), indent=2))
    else:
        for line in _table(report):
            print(line)
    return 0


def register(subparsers: Any) -> None:
    """Add ``dtem eval LOG --events EVENTS [--json] [--all-scans]``."""
    parser = subparsers.add_parser(
        "eval",
        help="score revisit recognition of an events file against a log, with baselines",
        description="Score dtem's events against the log they came from (convention of "
        "the shared data README) beside three baselines: single-scan nearest neighbour, "
        "10-scan sequence matching, and the nearest neighbour's top K verified by "
        "dtem's scan matcher (the standard two-step pipeline).",
    )
    parser.add_argument("log", help="the log (or ROS bag) the events were computed from")
    parser.add_argument("--events", required=True, help="JSONL file, one event a line")
    parser.add_argument("--json", action="store_true", help="print a JSON object")
    parser.add_argument(
        "--queries",
        choices=("scans", "events"),
        default="scans",
        help="scans (default): every scan is a query, dtem answering with its newest "
        "event at or before it; events: one query per event",
    )
    parser.add_argument(
        "--verify-k",
        type=int,
        default=VERIFY_K,
        metavar="K",
        help=f"the two-step baseline verifies the nearest neighbour's K best candidates "
        f"with dtem's scan matcher (default {VERIFY_K}; 0: leave it out)",
    )
    parser.add_argument(
        "--all-scans",
        action="store_true",
        help="with --queries events: query the baselines with every scan of the log",
    )
    from ..bags import add_topic_args

    add_topic_args(parser)
    parser.set_defaults(func=_run)
