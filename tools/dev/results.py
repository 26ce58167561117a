"""Replay and evaluate every shared log; write the results table and PR plots.

``python tools/dev/results.py --out docs`` runs, for each log of
``../shared/data`` (freiburg-079, intel, aces, seattle, the sonar file):
``dtem replay`` in process with the default parameters, then ``dtem eval``'s
scoring (every scan a query, dtem and the three baselines), and once more
with verification off (``unverified``: the map's own answers, as before
docs/algorithm.md change 6). It writes ``OUT/results-table.md`` (the tables that
``docs/results.md`` quotes: the scores, then dtem's precision and recall at
each confidence) and ``OUT/img/pr-<log>.png`` (precision-recall
curves of dtem and both baselines). Deterministic; a few minutes on two cores.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data"
LOGS = {
    "freiburg-079": DATA / "carmen" / "freiburg-079-corrected.log.gz",
    "intel": DATA / "carmen" / "intel-corrected.log.gz",
    "aces": DATA / "carmen" / "aces-corrected.log.gz",
    "seattle": DATA / "carmen" / "seattle-corrected.log.gz",
    "sonar": DATA / "sonar" / "wall-following-24.csv",
}


def unverified(params: Any) -> Any:
    """``params`` with every modality's verification off: the map's own answers
    (what dtem answered before docs/algorithm.md change 6; the map is the same)."""
    mods = {m: mp.model_copy(update={"recognition": None}) for m, mp in params.modalities.items()}
    return params.model_copy(update={"modalities": mods})


def _events(modality: str, updates: list[Any]) -> list[Any]:
    from dtem.tools.evaluate import Event, EventHypothesis

    return [
        Event(
            u.t,
            modality,
            tuple(EventHypothesis(h.id, h.seq_id, h.activity, h.pose, h.sensors,
                                  h.confidence, h.verified)
                  for h in u.hypotheses),
            u.receptors,
            u.pose,
            u.cls,
            u.similarity,
            u.continuity,
            u.edges,
        )
        for u in updates
    ]  # fmt: skip


def run_log(path: Path, params: Any, *, baselines: bool = True) -> dict[str, Any]:
    """Replay ``path`` with ``params`` and score dtem and the three baselines
    on every scan of the log (``dtem eval``'s default); also returns the
    learner and its updates."""
    from dtem.tools import evaluate as ev
    from dtem.tools.logs import load_scans
    from dtem.tools.replay import default_modalities, replay

    mods = default_modalities(path)
    # the sonar modality has no beam split of its own: the whole reading
    specs = [f"{m}=:" if m == "sonar" else m for m in mods]
    learners, updates = replay(path, modalities=specs, params=params)
    scans = load_scans(path)
    truth = ev.ground_truth(scans)
    (mod,) = updates
    events = _events(mod, updates[mod])
    dtem = ev.score_events(scans, events, truth=truth, name="dtem", every_scan=True)
    base = ev.baseline_scores(scans, None, truth=truth, verify_k=ev.VERIFY_K) if baselines else {}
    st = learners[mod].stats()
    return {
        "modality": mod,
        "learner": learners[mod],
        "updates": updates[mod],
        "scores": [dtem, *base.values()],
        "events": len(events),
        "clusters": st["clusters"],
        "receptors": st["receptors"],
    }


def _fmt(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.3f}"


def table(results: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    lines = [
        "| log | params | lists | clusters | method | AUC-PR | R@100P | R@99P "
        "| answered | correct | revisits |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for log, by_params in results.items():
        for label, r in by_params.items():
            for s in r["scores"]:
                lines.append(
                    f"| {log} | {label} | {r['events']} | {r['clusters']} | {s.name} | "
                    f"{_fmt(s.auc_pr)} | {_fmt(s.r_at_100p)} | {_fmt(s.r_at_99p)} | "
                    f"{s.answered} | {s.correct} | {s.revisits} |"
                )
    return lines


def confidence_table(results: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """What acting on dtem's answers above a confidence gives, per log (defaults)."""
    from dtem.tools.evaluate.convention import CONFIDENCE_LEVELS

    head = " | ".join(f"≥ {c:.1f}" for c in CONFIDENCE_LEVELS)
    lines = [f"| log (precision / recall) | {head} |", "|---" * (len(CONFIDENCE_LEVELS) + 1) + "|"]
    for log, by_params in results.items():
        d = by_params["defaults"]["scores"][0]
        cells = [f"{_fmt(p)} / {_fmt(r)}" for _, p, r in d.at_levels()]
        lines.append(f"| {log} | " + " | ".join(cells) + " |")
    return lines


def plot(log: str, by_params: dict[str, dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.0), dpi=110)
    styles = {"dtem": "-", "nearest-neighbour": "--", "sequence-10": ":", "nn-top5+verify": "-."}
    for k, (label, r) in enumerate(by_params.items()):
        for s in r["scores"]:
            if s.name != "dtem" and k > 0:
                continue  # baselines differ little between the runs' query sets
            name = f"dtem ({label})" if s.name == "dtem" else f"{s.name} (on {label} events)"
            ax.step(
                np.concatenate([[0.0], s.recall]),
                np.concatenate([[s.precision[0] if s.precision.size else 1.0], s.precision]),
                where="pre",
                linestyle=styles.get(s.name, "-"),
                label=f"{name}: AUC {_fmt(s.auc_pr)}",
            )
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_title(f"{log}: revisit recognition")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from dtem.core import Params

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="folder for results-table.md and img/")
    ap.add_argument("--logs", default=",".join(LOGS), help="comma-separated subset of logs")
    args = ap.parse_args(argv)
    out = Path(args.out)
    (out / "img").mkdir(parents=True, exist_ok=True)
    runs = {"defaults": Params(), "unverified": unverified(Params())}
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for log in args.logs.split(","):
        path = LOGS[log]
        if not path.exists():
            print(f"{log}: {path} missing, skipped", file=sys.stderr)
            continue
        # the baselines do not depend on dtem's parameters: scored once
        results[log] = {
            label: run_log(path, p, baselines=label == "defaults") for label, p in runs.items()
        }
        plot(log, results[log], out / "img" / f"pr-{log}.png")
        for label, r in results[log].items():
            d = r["scores"][0]
            print(f"{log} [{label}]: dtem AUC-PR {_fmt(d.auc_pr)} R@99P {_fmt(d.r_at_99p)}; "
                  + ", ".join(f"{s.name} {_fmt(s.auc_pr)}/{_fmt(s.r_at_99p)}"
                              for s in r["scores"][1:]), flush=True)  # fmt: skip
    text = "\n".join([*table(results), "", *confidence_table(results)]) + "\n"
    (out / "results-table.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
