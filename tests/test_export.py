"""Map export: GraphML loadable by networkx, JSON with the same content."""

from __future__ import annotations

import networkx as nx
import pytest

from dtem.core import Learner, RemoteHypothesis
from dtem.core.reference import ReferenceLearner
from streams import random_walk_events


def build(cls: type):  # type: ignore[no-untyped-def]
    lrn = cls(modality="laser")
    for i, (t, k, s, pose) in enumerate(random_walk_events(1500, seed=5)):
        lrn.feed_event(t, k, s, pose if i % 2 else None)
        if i % 3 == 0:
            lrn.feed_remote("sonar", [RemoteHypothesis(i % 13, 1, 0.8)], t=t)
    return lrn


@pytest.mark.parametrize("cls", [Learner, ReferenceLearner], ids=["numba", "reference"])
def test_graphml_loads_in_networkx(cls: type) -> None:
    """Both learners write GraphML (``dtem node --reference`` serves it too)."""
    lrn = build(cls)
    st = lrn.stats()
    g = nx.read_graphml(__import__("io").BytesIO(lrn.to_graphml().encode()))
    assert g.number_of_nodes() == st["receptors"] + st["mirrors"]
    assert g.number_of_edges() == st["edges"] + st["cross_edges"]
    posed = [n for n, d in g.nodes(data=True) if "x" in d]
    assert 0 < len(posed) < st["receptors"]
    cross = [d for _, _, d in g.edges(data=True) if d["cross"]]
    assert len(cross) == st["cross_edges"] > 0


def test_json_matches_stats_and_the_reference() -> None:
    fast, ref = build(Learner).to_json(), build(ReferenceLearner).to_json()
    st = fast["stats"]
    assert len(fast["receptors"]) == st["receptors"]
    assert len(fast["edges"]) == st["edges"] and len(fast["cross_edges"]) == st["cross_edges"]
    assert fast["receptors"] == ref["receptors"]

    def key(e: dict) -> tuple:  # type: ignore[type-arg]
        return e["src"], e["dst"], round(e["delta"], 9), round(e["omega"], 9)

    assert sorted(map(key, fast["edges"])) == sorted(map(key, ref["edges"]))
    assert sorted(map(key, fast["cross_edges"])) == sorted(map(key, ref["cross_edges"]))


def test_cross_inputs_name_the_remote_receptors() -> None:
    fast, ref = build(Learner), build(ReferenceLearner)
    total = 0
    for rid in range(fast.stats()["receptors"]):
        a, b = fast.cross_inputs(rid), ref.cross_inputs(rid)
        assert [(m, i) for m, i, _ in a] == [(m, i) for m, i, _ in b]
        assert all(m == "sonar" and 0 <= i < 13 and 0 < w <= 1 for m, i, w in a)
        total += len(a)
    assert total == fast.stats()["cross_edges"]


def test_cross_inputs_survive_a_snapshot() -> None:
    lrn = build(Learner)
    again = Learner.from_bytes(lrn.to_bytes())
    for rid in range(lrn.stats()["receptors"]):
        assert again.cross_inputs(rid) == lrn.cross_inputs(rid)


def test_codec_and_exporters_need_only_the_learners_state() -> None:
    """The circle is cut: a snapshot decodes to a LearnerState that exports
    without any Learner being built, and a learner rebuilt from its state is
    bit for bit the one that gave it."""
    from dtem.core import snapshot
    from dtem.core.export import map_graphml, map_json
    from dtem.core.state import LearnerState

    lrn = build(Learner)
    data = lrn.to_bytes()
    state = snapshot.decode(data)
    assert isinstance(state, LearnerState) and state.remote_modalities == ["sonar"]
    assert map_json(state) == lrn.to_json()
    assert map_graphml(state) == lrn.to_graphml()
    assert snapshot.encode(state) == data
    again = Learner.from_state(lrn.state())
    assert again.to_bytes() == data
    assert again.feed_event(1e5, 3, 0.9) == lrn.feed_event(1e5, 3, 0.9)
