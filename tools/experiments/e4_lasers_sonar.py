"""Experiment 4 (thesis 5.5.2, 5.5.3): two internal lasers and a sonar ring, fused;
and the real 24-sonar log alone.

Question: does fusing modalities made from one robot's sensors beat each
alone on a real log?

Setup: freiburg-079. ``laser_right`` / ``laser_left`` are the first / second
half of each scan (each its own learner, as two nodes would be); ``sonar16``
is a sonar ring derived from the same scan: the beams in 16 equal cones, the
minimum range in each, Gaussian noise (σ = 3 cm + 1 % of the range, seeded),
clipped at 6 m. Runs: each alone, the two lasers fused, all three fused; the
whole scan as one laser for reference. Separately: the UCI wall-following
log (24 sonars, no poses: the lap-phase ground truth of tools/evaluate.py) as
one ``sonar24`` modality, beside the baselines.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .common import (
    SONAR_CSV,
    Backend,
    InProcess,
    Step,
    figure,
    params_for,
    save,
    score_with_baselines,
)
from .e3_laser import log_path

NAME = "lasers-sonar"
TITLE = "two internal lasers + a derived sonar ring; the 24-sonar log (thesis 5.5.2)"

CONFIGS = [
    ["laser"],
    ["laser_left"],
    ["laser_right"],
    ["sonar16"],
    ["laser_left", "laser_right"],
    ["laser_left", "laser_right", "sonar16"],
]
CONES = 16
SONAR_MAX = 6.0


def derived_steps(scans: Sequence[Any], modalities: Sequence[str], seed: int = 5) -> Iterator[Step]:
    """Steps of ``laser``, ``laser_left``, ``laser_right`` and the derived ``sonar16``."""
    rng = np.random.default_rng(seed)
    for s in scans:
        r = np.asarray(s.ranges, dtype=np.float64)
        edges = (np.arange(CONES + 1) * r.size) // CONES
        cone = np.minimum.reduceat(r, edges[:-1])
        noisy = cone + rng.normal(0.0, 1.0, CONES) * (0.03 + 0.01 * np.minimum(cone, SONAR_MAX))
        parts = {
            "laser": r,
            "laser_right": r[: r.size // 2],
            "laser_left": r[r.size // 2 :],
            "sonar16": np.clip(noisy, 0.0, SONAR_MAX),
        }
        yield float(s.t), {m: parts[m].astype(np.float32) for m in modalities}, s.pose


def run(
    full: bool = False, out: Path | None = None, *, backend: Backend | None = None
) -> dict[str, Any]:
    from dtem.tools.logs import load_scans

    be = backend or InProcess()
    res: dict[str, Any] = {"log": "freiburg-079", "runs": []}
    path = log_path("freiburg-079")
    if path.is_file():
        scans = load_scans(path)
        first = True
        for mods in CONFIGS:
            r = be.run(params_for(mods), mods, derived_steps(scans, mods))
            sc = score_with_baselines(scans, r.events, baselines=first)
            if first:
                res["baselines"] = {
                    k: sc[k].summary() for k in ("nearest-neighbour", "sequence-10")
                }
                first = False
            res["runs"].append(
                {"modalities": mods, "stats": r.stats,
                 **{m: sc[f"dtem[{m}]"].summary() for m in mods}}
            )  # fmt: skip
    else:
        res["skipped"] = f"{path} is absent"
    if SONAR_CSV.is_file():
        scans = load_scans(SONAR_CSV)
        steps = (((s.t, {"sonar24": s.ranges.astype(np.float32)}, None)) for s in scans)
        r = be.run(params_for(["sonar24"]), ["sonar24"], steps)
        sc = score_with_baselines(scans, r.events)
        res["sonar24"] = {"rows": len(scans), "stats": r.stats["sonar24"],
                          **{k: v.summary() for k, v in sc.items()}}  # fmt: skip
    if out is not None:
        res["plots"] = [_plot(res, out)]
    return res


def _plot(res: dict[str, Any], out: Path) -> str:
    fig, ax = figure(2, 1, (5.5, 3.8))
    labels, vals = [], []
    for row in res["runs"]:
        for m in row["modalities"]:
            tag = m if len(row["modalities"]) == 1 else f"{m}\nin {'+'.join(row['modalities'])}"
            labels.append(tag.replace("laser_", "L_"))
            vals.append(row[m]["auc_pr"] or 0.0)
    x = np.arange(len(labels))
    ax[0, 0].bar(x, vals)
    for key, style in (("nearest-neighbour", "--"), ("sequence-10", ":")):
        if key in res.get("baselines", {}):
            ax[0, 0].axhline(res["baselines"][key]["auc_pr"], ls=style, c="k", lw=1, label=key)
    ax[0, 0].set_xticks(x, labels, fontsize=6, rotation=60)
    ax[0, 0].set(ylabel="AUC-PR", title="freiburg-079: each modality's events")
    ax[0, 0].legend(fontsize=7)
    if "sonar24" in res:
        s = res["sonar24"]
        keys = ["dtem[sonar24]", "nearest-neighbour", "sequence-10"]
        ax[0, 1].bar(range(3), [s[k]["auc_pr"] or 0.0 for k in keys])
        ax[0, 1].set_xticks(range(3), ["dtem", "nearest nb.", "seq-10"])
        ax[0, 1].set(ylabel="AUC-PR", title="wall-following, 24 sonars (lap phase)")
    return save(fig, out, "exp-lasers-sonar.png")
