"""Experiment 3 (thesis 5.5.1): one laser on the real CARMEN logs.

Question: how well does dtem recognise revisits with one laser, beside the
two baselines of the data README, on every shared log with timestamps?

Setup: each log replayed (``dtem replay``'s in-process path, the ``laser``
sensor configuration), scored by :mod:`dtem.tools.evaluate` on its events'
scans; the baselines answer the same queries. The mesh reproduces these
figures exactly (lock-step, source clock; see tests/test_experiments.py).
``--full`` adds nothing here: the logs are short enough to run whole.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .common import CARMEN, Backend, InProcess, figure, params_for, save, score_with_baselines

NAME = "laser"
TITLE = "one laser on the real CARMEN logs (thesis 5.5.1)"

LOGS = ["freiburg-079", "intel", "aces", "seattle"]


def log_path(name: str) -> Path:
    return CARMEN / f"{name}-corrected.log.gz"


def run(
    full: bool = False, out: Path | None = None, *, backend: Backend | None = None
) -> dict[str, Any]:
    from dtem.tools.logs import load_scans
    from dtem.tools.publish import split_scans

    be = backend or InProcess()
    params = params_for(["laser"])
    rows: list[dict[str, Any]] = []
    curves = {}
    for name in LOGS:
        path = log_path(name)
        if not path.is_file():
            rows.append({"log": name, "skipped": f"{path} is absent"})
            continue
        scans = load_scans(path)
        r = be.run(params, ["laser"], split_scans(scans, ["laser"]))
        sc = score_with_baselines(scans, r.events)
        rows.append(
            {"log": name, "scans": len(scans), "events": len(r.events["laser"]),
             "stats": r.stats["laser"], **{k: v.summary() for k, v in sc.items()}}
        )  # fmt: skip
        curves[name] = {k: (v.recall, v.precision) for k, v in sc.items()}
    res: dict[str, Any] = {"logs": rows}
    if out is not None:
        res["plots"] = [_plot(res, curves, out)]
    return res


def _plot(res: dict[str, Any], curves: dict[str, Any], out: Path) -> str:
    fig, ax = figure(2, 1, (5.0, 3.8))
    if "freiburg-079" in curves:
        for k, (rec, prec) in curves["freiburg-079"].items():
            ax[0, 0].step(rec, prec, where="post", label=k)
        ax[0, 0].set(xlabel="recall", ylabel="precision", title="freiburg-079", ylim=(0, 1.02))
        ax[0, 0].legend(fontsize=7)
    rows = [r for r in res["logs"] if "skipped" not in r]
    x = np.arange(len(rows))
    for i, (k, lab) in enumerate(
        (("dtem[laser]", "dtem"), ("nearest-neighbour", "nearest nb."), ("sequence-10", "seq-10"))
    ):
        ax[0, 1].bar(x + (i - 1) * 0.27, [r[k]["auc_pr"] or 0 for r in rows], 0.27, label=lab)
    ax[0, 1].set_xticks(x, [r["log"] for r in rows])
    ax[0, 1].set(ylabel="AUC-PR", title="per log (same queries)")
    ax[0, 1].legend(fontsize=7)
    return save(fig, out, "exp-laser.png")
