"""Landmarks (ALGORITHM §6): labels on the wire, the landmark node, attaching
labels through cross edges, `dtem landmark` and `dtem locate` over real Zenoh."""

from __future__ import annotations

import io
import json

import pytest

from dtem import wire as w
from dtem.cli import main
from dtem.mesh import keys
from dtem.mesh.node import MapperNode, NodeConfig
from dtem.mesh.store import MapStore
from dtem.mesh.transport import MemoryBus

BAD_LABELS = [
    ("", "empty"),
    ("   ", "empty"),
    ("a" * 257, "257 bytes"),
    ("é" * 129, "258 bytes"),
    ("two\nlines", "control character"),
    ("tab\there", "control character"),
    ("bell\x07", "control character"),
    ("sep\u2028x", "control character"),
]


@pytest.mark.parametrize(("label", "why"), BAD_LABELS)
def test_bad_labels_are_rejected_with_a_reason(label, why):
    with pytest.raises(w.InvalidLabelError, match=why):
        w.check_label(label)
    raw = w.encode(w.Landmark.model_construct(v=1, type="landmark", t=0.0, label=label, pose=None))
    with pytest.raises(w.InvalidLabelError) as info:
        w.decode(raw, (w.Landmark,))
    assert info.value.reason == "invalid_label"


def test_good_labels_pass():
    for label in ("door", "kitchen door", "é" * 128, "a" * 256, "門 3", "🚪"):
        assert w.decode(w.encode(w.Landmark(t=1.0, label=label)), (w.Landmark,)).label == label
    # a lock-step replay's landmark names the lists it waits for, as a sample does
    msg = w.Landmark(t=1.0, label="door", sync={"laser": 3})
    assert w.decode(w.encode(msg), (w.Landmark,)).sync == {"laser": 3}


@pytest.mark.parametrize(("label", "why"), BAD_LABELS[:5])
def test_cli_bad_label_is_one_clear_line(label, why, capsys):
    # checked before any session is opened: no mesh needed
    assert main(["landmark", "--mesh", "m", label]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dtem landmark: ") and why in err[0]


def test_cli_bad_pose(capsys):
    assert main(["landmark", "--mesh", "m", "door", "--pose", "1,2"]) == 2
    assert "x,y,theta" in capsys.readouterr().err


def _status(tp, m: str) -> w.Status:
    (r,) = tp.get(keys.status("t", m))  # answered after everything queued before it
    return w.decode(r.payload, (w.Status,))


def _laps(tp, laps: int, t0: float = 0.0) -> float:
    """A robot going round 20 places (event class = place), landmarks at 0 and 10."""
    t = t0
    names = {0: "door", 10: "desk"}
    for _ in range(laps):
        for place in range(20):
            t += 1.0
            ev = w.Event(t=t, cls=place, similarity=1.0, pose=(float(place), 0.0, 0.0))
            tp.put(keys.samples("t", "a"), w.encode(ev))
            _status(tp, "a")
            if place in names:
                tp.put(
                    keys.samples("t", "landmarks"),
                    w.encode(w.Landmark(t=t + 0.1, label=names[place])),
                )
                _status(tp, "landmarks")
    return t


def test_labels_attach_through_cross_edges_and_survive_a_restart(tmp_path):
    bus = MemoryBus()
    store = MapStore(bus.transport(), tmp_path / "maps.db", mesh="t")
    store.start()
    cfg = {m: NodeConfig(mesh="t", modality=m, snapshot_every=None) for m in ("a", "landmarks")}
    nodes = {m: MapperNode(bus.transport(), c) for m, c in cfg.items()}
    for n in nodes.values():
        n.start()
    tp = bus.transport()
    lists: list[w.ActivityList] = []
    tp.subscribe(keys.activity("t", "landmarks"), lambda s: lists.append(w.decode(s.payload)))
    t = _laps(tp, 6)

    lm = nodes["landmarks"]
    assert lm.labels == {"door": 0, "desk": 1}
    labelled = [h for lst in lists for h in lst.hypotheses]
    assert labelled and all(h.label in ("door", "desk") for h in labelled)
    a = nodes["a"]
    assert set(a.remote_labels["landmarks"].values()) == {"door", "desk"}
    attached = {r: a.landmark_of(r) for r in range(a.learner.stats()["receptors"])}
    names = {v[0] for v in attached.values() if v is not None}
    assert names == {"door", "desk"}
    # a receptor carries the label given at its place (the event just before it)
    for r, v in attached.items():
        if v is not None:
            place = a.learner.to_json()["receptors"][r]["pose"][0]
            assert v[0] == {1.0: "door", 11.0: "desk"}.get(place, v[0]) and 0 < v[1] <= 1
    st = _status(tp, "landmarks")
    assert st.labels == {"door": 0, "desk": 1} and st.top and st.top[0].label == "desk"

    for n in nodes.values():
        n.stop()
    again = {m: MapperNode(bus.transport(), c) for m, c in cfg.items()}
    for n in again.values():
        n.start()
    assert again["landmarks"].restored and again["landmarks"].labels == lm.labels
    assert again["landmarks"]._rec_label == lm._rec_label
    assert again["a"].remote_labels == a.remote_labels
    # a label given after the restart keeps its class
    tp.put(keys.samples("t", "landmarks"), w.encode(w.Landmark(t=t + 5, label="desk")))
    tp.put(keys.samples("t", "landmarks"), w.encode(w.Landmark(t=t + 6, label="sink")))
    assert _status(tp, "landmarks").labels == {"door": 0, "desk": 1, "sink": 2}
    for n in again.values():
        n.stop()
    store.stop()


@pytest.mark.slow
@pytest.mark.mesh
@pytest.mark.timeout(180)
def test_landmark_and_locate_commands_on_a_live_mesh(
    mesh, freiburg_scans, params_file, capsys, monkeypatch
):
    from dtem.tools.publish import split_scans

    from dtem.mesh.feeder import Feeder

    mesh.node("landmarks", "--snapshot-every", "0")
    mesh.node("laser_left", "--params", str(params_file), "--snapshot-every", "0")
    zflags = ["--mesh", mesh.name, "--connect", mesh.endpoint]
    steps = list(split_scans(freiburg_scans[:60], ["laser_left"]))
    feeder = Feeder(mesh.transport, mesh.name, ["laser_left"], sync=False, rate=None)
    feeder.wait_ready(timeout=60)
    feeder.feed(steps[:30])

    assert main(["landmark", *zflags, "door", "--pose", "1,2,0.5"]) == 0
    out = capsys.readouterr().out
    assert "landmark 'door'" in out and "learned" in out
    feeder.feed(steps[30:60])
    # interactive: a label, Enter repeats it, a bad one is reported and skipped
    monkeypatch.setattr("sys.stdin", io.StringIO("desk\n\nbad\x07label\n"))
    assert main(["landmark", *zflags, "--interactive"]) == 1
    cap = capsys.readouterr()
    assert cap.out.count("landmark 'desk'") == 2
    assert "control character" in cap.err
    feeder.close()

    # a node that answers late under load is left out, not waited for:
    # the CLI's 3 s default is for a person at a terminal
    assert main(["locate", *zflags, "--timeout", "30", "--json"]) == 0
    rows = {r["modality"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == {"landmarks", "laser_left"}
    assert rows["laser_left"]["events"] > 0 and rows["laser_left"]["continuity"] is not None
    assert all(h["label"] == "desk" for h in rows["landmarks"]["hypotheses"])
    # what a user thresholds, and where the robot is from a verified place
    assert all({"confidence", "verified", "offset"} <= set(h) for r in rows.values()
               for h in r["hypotheses"])  # fmt: skip
    st = w.decode(mesh.transport.get(keys.status(mesh.name, "landmarks"))[0].payload, (w.Status,))
    assert st.labels == {"door": 0, "desk": 1} and st.samples == 3 and not st.rejected
    assert main(["locate", *zflags, "--timeout", "30"]) == 0
    text = capsys.readouterr().out
    assert "landmarks:" in text and "laser_left:" in text

    # a landmark node that is not there: one clear line
    assert main(["landmark", "--mesh", mesh.name, "--connect", mesh.endpoint,
                 "--modality", "nobody", "--timeout", "1", "x"]) == 2  # fmt: skip
    assert "no nobody node" in capsys.readouterr().err
