"""Regression guard on the learner's quality with the default parameters.

Replays freiburg-079 and intel (about 10 s) with ``Params()`` and checks the
core issue's goal, which ``docs/results.md`` reports as met: dtem's AUC-PR and
R@99P above both baselines on the same scans (freiburg 0.147 / 0.061 against
0.122 / 0.021 and 0.136 / 0.033; intel 0.203 / 0.057 against 0.172 / 0.005 and
0.108 / 0.023).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from dtem.core import Params

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
LOG = DATA / "carmen" / "freiburg-079-corrected.log.gz"
INTEL = DATA / "carmen" / "intel-corrected.log.gz"

pytestmark = pytest.mark.skipif(not LOG.exists(), reason=f"shared log {LOG} is absent")


def test_default_modalities_are_set() -> None:
    p = Params()
    assert {"laser", "laser_left", "laser_right", "sonar"} <= set(p.modalities)
    assert p.modality("laser").preprocess.kind == "quantiles"
    assert p.modality("unknown") == p.default_modality


def _replay_scored(log: Path, params: Params) -> tuple[Any, list[Any], dict[str, Any]]:
    """The learner, its updates, and the scores of dtem and both baselines on
    the same scans, as docs/results.md gets them (tools/results.py)."""
    from dtem.tools.results import run_log

    r = run_log(log, params)
    return r["learner"], r["updates"], {s.name: s for s in r["scores"]}


@pytest.mark.parametrize("log", [LOG, INTEL], ids=["freiburg-079", "intel"])
def test_defaults_beat_both_baselines(log: Path) -> None:
    """The core issue's goal: AUC-PR and R@99P above both baselines."""
    if not log.exists():
        pytest.skip(f"shared log {log} is absent")
    lrn, updates, scores = _replay_scored(log, Params())
    dtem = scores.pop("dtem")
    assert len(scores) == 2
    for name, base in scores.items():
        assert dtem.auc_pr > base.auc_pr, (name, dtem, base)
        assert dtem.r_at_99p > base.r_at_99p, (name, dtem, base)
    # clusters recur: with the first defaults every scan founded its own
    assert lrn.stats()["clusters"] < 0.8 * len(updates)


def test_nearby_answers_only_answer() -> None:
    """Nearby answers fill events that left no hypothesis and change nothing
    in the map: the same replay without them learns the same graph."""
    lrn, updates, scores = _replay_scored(LOG, Params())
    off, updates_off, scores_off = _replay_scored(LOG, Params(nearby_clusters=0))
    assert lrn.to_json() == off.to_json()
    assert [u.created for u in updates] == [u.created for u in updates_off]
    filled = [u for u, v in zip(updates, updates_off, strict=True) if not v.hypotheses]
    assert filled and sum(1 for u in filled if u.hypotheses) > 0.8 * len(filled)
    for u, v in zip(updates, updates_off, strict=True):
        if v.hypotheses:
            assert u.hypotheses == v.hypotheses  # recognised events answer as before
    assert max(h.activity for u in filled for h in u.hypotheses) <= 1.0 / 2.0
    assert scores["dtem"].answered > scores_off["dtem"].answered
    assert scores["dtem"].auc_pr > scores_off["dtem"].auc_pr
