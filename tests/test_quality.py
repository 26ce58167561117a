"""Regression guard on the learner's quality with the default parameters.

Replays the whole freiburg-079 log (about 5 s) with ``Params()`` and checks
revisit recognition against what ``docs/results.md`` measured (AUC-PR 0.131,
R@99P 0.046, 668 clusters for 1573 events, 540 answered, 138 correct), with a
margin.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from dtem.core import Params

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
LOG = DATA / "carmen" / "freiburg-079-corrected.log.gz"

pytestmark = pytest.mark.skipif(not LOG.exists(), reason=f"shared log {LOG} is absent")


def test_default_modalities_are_set() -> None:
    p = Params()
    assert {"laser", "laser_left", "laser_right", "sonar"} <= set(p.modalities)
    assert p.modality("laser").preprocess.kind == "quantiles"
    assert p.modality("unknown") == p.default_modality


def test_freiburg_recognition_with_defaults() -> None:
    from dtem.tools import evaluate as ev
    from dtem.tools.logs import load_scans
    from dtem.tools.replay import replay

    learners, updates = replay(LOG, params=Params())
    events = [
        ev.Event(u.t, "laser",
                 tuple(ev.EventHypothesis(h.id, h.seq_id, h.activity, h.pose, h.sensors)
                       for h in u.hypotheses),
                 u.receptors, u.pose, u.cls)
        for u in updates["laser"]
    ]  # fmt: skip
    scans = load_scans(LOG)
    s = ev.score_events(scans, events, truth=ev.ground_truth(scans))
    st = learners["laser"].stats()
    # clusters recur: with the old defaults every scan founded its own
    assert st["clusters"] < 0.6 * len(events)
    assert s.answered > 400 and s.correct > 110
    assert s.auc_pr > 0.10
    assert s.r_at_99p > 0.02
