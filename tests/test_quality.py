"""Regression guard on the learner's quality with the default parameters.

Replays freiburg-079 and intel with ``Params()`` and scores every scan as
``dtem eval`` does (docs/results.md): dtem's AUC-PR above all three
baselines, the two-step one (nearest neighbour's top 5 verified) included,
and its R@99P above the nearest neighbour's and the sequence's (freiburg-079
0.391 / 0.382 against 0.186 / 0.050, 0.190 / 0.028, 0.302 / 0.296; intel
0.551 / 0.504 against 0.168 / 0.004, 0.101 / 0.022, 0.440 / 0.416).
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


def _replay_scored(
    log: Path, params: Params, *, baselines: bool = True
) -> tuple[Any, list[Any], dict[str, Any]]:
    """The learner, its updates, and the scores of dtem and the baselines on
    every scan, as docs/results.md gets them (tools/dev/results.py)."""
    from dtem.tools.dev.results import run_log

    r = run_log(log, params, baselines=baselines)
    return r["learner"], r["updates"], {s.name: s for s in r["scores"]}


@pytest.mark.parametrize("log", [LOG, INTEL], ids=["freiburg-079", "intel"])
@pytest.mark.slow
def test_defaults_beat_the_baselines(log: Path) -> None:
    """AUC-PR above all three baselines; R@99P above the single-step ones."""
    if not log.exists():
        pytest.skip(f"shared log {log} is absent")
    lrn, updates, scores = _replay_scored(log, Params())
    dtem = scores.pop("dtem")
    assert set(scores) == {"nearest-neighbour", "sequence-10", "nn-top5+verify"}
    for name, base in scores.items():
        assert dtem.auc_pr > base.auc_pr, (name, dtem, base)
        if name != "nn-top5+verify":
            assert dtem.r_at_99p > base.r_at_99p, (name, dtem, base)
    # clusters recur: with the first defaults every scan founded its own
    assert lrn.stats()["clusters"] < 0.8 * len(updates)


def _unverified(**changes: Any) -> Params:
    """Params with verification off: the map's own answers."""
    from dtem.tools.dev.results import unverified

    return unverified(Params(**changes))  # type: ignore[no-any-return]


@pytest.mark.slow
def test_nearby_answers_only_answer() -> None:
    """Nearby answers fill events that left no hypothesis and change nothing
    in the map: the same replay without them learns the same graph."""
    lrn, updates, scores = _replay_scored(LOG, _unverified(), baselines=False)
    off, updates_off, scores_off = _replay_scored(
        LOG, _unverified(nearby_clusters=0), baselines=False
    )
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
