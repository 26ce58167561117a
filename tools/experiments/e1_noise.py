"""Experiment 1 (thesis 5.2.1): clean versus noisy input in simulation.

Question: how do recognition (AUC-PR, R@99P) and map growth degrade as the
laser's range noise and beam dropouts rise, and as events are dropped?

Setup: the ``office`` world, one laser (``laser`` sensor configuration), the
same route and seed for every level. Noise sweep: range σ from 0 to 0.2 m
(with a matching beam-dropout rate); the baselines see the same noisy scans.
Event-dropout sweep: the events of the σ = 0.01 m run are fed again to a fresh
event graph (``feed_event``) with a share of them dropped at random (seeded).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dtem.core import Learner

from .common import Backend, InProcess, figure, params_for, save, score_with_baselines, to_events

NAME = "noise"
TITLE = "clean vs noisy input in simulation (thesis 5.2.1)"

NOISE = [(0.0, 0.0), (0.01, 0.0), (0.03, 0.01), (0.1, 0.03), (0.2, 0.1)]
DROPS = [0.0, 0.1, 0.2, 0.4]


def run(
    full: bool = False, out: Path | None = None, *, backend: Backend | None = None
) -> dict[str, Any]:
    from dtem.tools.sim import SimConfig, simulate

    be = backend or InProcess()
    duration = 1800.0 if full else 900.0
    params = params_for(["laser"])
    results: dict[str, Any] = {
        "world": "office",
        "duration_s": duration,
        "noise": [],
        "event_dropout": [],
    }
    growth: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    base_events = None
    for sigma, drop in NOISE:
        sim = simulate(
            "office", SimConfig(duration=duration, laser_noise=sigma, laser_dropout=drop), seed=1
        )
        scans = sim.scans()
        r = be.run(params, ["laser"], sim.steps(["laser"]))
        sc = score_with_baselines(scans, r.events)
        ev = r.events["laser"]
        growth[f"σ={sigma} m, dropout={drop}"] = (
            np.array([e.t for e in ev]),
            np.array([e.receptors for e in ev]),
        )
        if sigma == 0.01:
            base_events, base_scans = ev, scans
        results["noise"].append(
            {
                "laser_noise_m": sigma,
                "beam_dropout": drop,
                "events": len(ev),
                "receptors": r.stats["laser"]["receptors"],
                "clusters": r.stats["laser"]["clusters"],
                "edges": r.stats["laser"]["edges"],
                **{k: v.summary() for k, v in sc.items()},
            }
        )
    assert base_events is not None
    rng = np.random.default_rng(7)
    u = rng.random(len(base_events))
    for p in DROPS:
        keep = [e for e, x in zip(base_events, u, strict=True) if x >= p]
        lrn = Learner(params, modality="laser")
        ups = lrn.feed_events(
            [e.t for e in keep], [e.cls for e in keep], [e.similarity for e in keep],
            [e.pose for e in keep],
        )  # fmt: skip
        sc = score_with_baselines(base_scans, {"laser": to_events("laser", ups)}, baselines=False)
        results["event_dropout"].append(
            {"dropped": p, "events": len(keep), "receptors": lrn.stats()["receptors"],
             **sc["dtem[laser]"].summary()}
        )  # fmt: skip
    if out is not None:
        results["plots"] = [_plot(results, growth, out)]
    return results


def _plot(res: dict[str, Any], growth: dict[str, Any], out: Path) -> str:
    fig, ax = figure(3, 1, (4.6, 3.6))
    x = [r["laser_noise_m"] for r in res["noise"]]
    for key, style in (("dtem[laser]", "o-"), ("nearest-neighbour", "s--"), ("sequence-10", "^--")):
        ax[0, 0].plot(x, [r[key]["auc_pr"] for r in res["noise"]], style, label=key)
    ax[0, 0].plot(x, [r["dtem[laser]"]["r_at_99p"] for r in res["noise"]], "o:", label="dtem R@99P")
    ax[0, 0].set(
        xlabel="laser range noise σ (m)", ylabel="AUC-PR", title="noise (with beam dropout)"
    )
    ax[0, 0].legend(fontsize=7)
    d = res["event_dropout"]
    ax[0, 1].plot([r["dropped"] for r in d], [r["auc_pr"] for r in d], "o-", label="AUC-PR")
    ax[0, 1].plot([r["dropped"] for r in d], [r["r_at_99p"] for r in d], "o:", label="R@99P")
    ax[0, 1].set(
        xlabel="share of events dropped", ylabel="score", title="event dropouts (σ = 0.01 m)"
    )
    ax[0, 1].legend(fontsize=7)
    for label, (t, n) in growth.items():
        ax[0, 2].plot(t, n, label=label, lw=1)
    ax[0, 2].set(xlabel="time (s)", ylabel="receptors", title="map growth")
    ax[0, 2].legend(fontsize=6)
    return save(fig, out, "exp-noise.png")
