"""The dashboard, headless, against a live mesh of three node processes: the saved
recording read back with rerun.chunk.RrdReader holds the graph, series and log
entities with the counts the nodes report."""

from __future__ import annotations

import threading

import pytest
from dtem.tools.dashboard import Dashboard, recording
from dtem.tools.landmark import LandmarkClient
from dtem.tools.publish import split_scans

from dtem import wire as w
from dtem.mesh import keys
from dtem.mesh.feeder import Feeder

pytestmark = [pytest.mark.mesh, pytest.mark.slow, pytest.mark.timeout(240)]

MODS = ["laser_left", "laser_right"]


def _rows(path) -> dict[str, dict[str, list]]:
    """entity -> component column -> the values of each row, from the .rrd."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).store().stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if ":" in name:
                cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


def test_dashboard_records_a_live_mesh(mesh, freiburg_scans, params_file, tmp_path):
    from rerun.chunk import RrdReader

    for m in MODS:
        mesh.node(m, "--params", str(params_file), "--snapshot-every", "0")
    mesh.node("landmarks", "--snapshot-every", "0")
    save = tmp_path / "mesh.rrd"
    every = [*MODS, "landmarks"]
    rec = recording(mesh.name, save=save, modalities=every)
    dash = Dashboard(mesh.transport, mesh.name, rec, modalities=every, poll=0.2)
    dash.start()
    assert dash.wait_seen(every, 30), "no heartbeat reached the dashboard"

    steps = list(split_scans(freiburg_scans[:150], MODS))
    feeder = Feeder(mesh.transport, mesh.name, MODS, rate=None)
    feeder.wait_ready(timeout=60)
    client = LandmarkClient(mesh.transport, mesh.name, timeout=20)
    given = 0
    for i, (t, samples, pose) in enumerate(steps):
        feeder.publish(t, samples, pose)
        if i % 50 == 25:
            res = client.give("door" if i < 100 else "desk", pose, t)
            assert res.processed and not res.rejected, res
            given += 1
    feeder.drain()
    feeder.close()
    client.close()
    # a bad message on a key only the dashboard reads: counted and skipped
    mesh.transport.put(keys.events(mesh.name, "laser_left"), b"\xc1 garbage")
    assert dash.wait_for(lambda d: d.bad, 10)
    status = {}
    for m in every:
        (r,) = [r for r in mesh.transport.get(keys.status(mesh.name, m)) if r.ok]
        status[m] = w.decode(r.payload, (w.Status,), max_size=None)
    assert dash.wait_for(lambda d: all(d.mods[m].lists == status[m].lists_out for m in MODS), 10)
    # its counts come from its own status polls: one after the last event
    assert dash.wait_for(
        lambda d: all(
            d.mods[m].counts.get("receptors") == status[m].stats["receptors"] for m in MODS
        ),
        10,
    )
    dash.stop()
    rec.disconnect()

    assert dash.errors == 0
    rows = _rows(save)
    for m in MODS:
        st = status[m]
        assert dash.mods[m].lists == st.lists_out > 0
        assert len(rows[f"/{m}/continuity"]["Scalars:scalars"]) == st.lists_out
        assert len(rows[f"/{m}/activity/top1"]["Scalars:scalars"]) > 0
        assert len(rows[f"/{m}/confidence/top1"]["Scalars:scalars"]) > 0  # laser: verified
        graph = rows[f"/{m}/graph"]
        assert len(graph["GraphNodes:node_ids"][-1]) == st.stats["receptors"]
        assert graph["GraphEdges:edges"][-1], "no edges drawn"
        assert rows[f"/{m}/graph/top"]["GraphNodes:node_ids"]
        assert rows[f"/{m}/counts/receptors"]["Scalars:scalars"][-1] == [
            float(st.stats["receptors"])
        ]
        assert rows[f"/trajectory/{m}/recognised"]["Points2D:positions"]
    assert status["landmarks"].samples == given
    assert len(rows["/trajectory/landmarks"]["Points2D:positions"][-1]) == given
    texts = rows["/log"]["TextLog:text"]
    assert len(texts) == dash.texts
    assert sum("landmark input" in str(x) for x in texts) == given
    assert rows["/trajectory/path"]["LineStrips2D:strips"]
    assert dash.bad == {"decode_error": 1}
    assert any("bad message" in str(x) for x in texts)
    assert all(not st.rejected for st in status.values()), "the nodes saw the dashboard"
    assert RrdReader(save).blueprints(), "no default blueprint in the recording"


def test_served_viewer_listens_on_loopback_only_and_ends():
    import psutil
    from dtem.tools.dashboard import start_viewer

    proc, url, page = start_viewer(web=True)
    try:
        assert url.startswith("rerun+http://127.0.0.1:") and page.startswith("http://127.0.0.1:")
        listening = [c for c in psutil.Process(proc.pid).net_connections() if c.status == "LISTEN"]
        assert len(listening) >= 2 and {c.laddr.ip for c in listening} == {"127.0.0.1"}
    finally:
        proc.terminate()
        proc.wait(20)
    assert not psutil.pid_exists(proc.pid) or psutil.Process(proc.pid).status() == "zombie"


class _HeldRecording:
    """A memory recording whose first log call of each list waits until the
    test lets it go: the dashboard held in the middle of a message."""

    def __init__(self, mesh: str) -> None:
        self._rec = recording(mesh)
        self.inside = threading.Event()  # a list's handling reached its first log
        self.go = threading.Event()

    def log(self, *args: object, **kw: object) -> None:
        if not self.inside.is_set():
            self.inside.set()
            self.go.wait(30)
        self._rec.log(*args, **kw)

    def __getattr__(self, name: str) -> object:
        return getattr(self._rec, name)


def test_a_waiter_never_sees_a_list_half_handled():
    """The demo reads a laser's named landmark once the dashboard counts its
    list: the count and the landmark must change together (a race here made
    the demo's landmark score vary from run to run)."""
    from dtem.mesh.transport import MemoryBus

    bus = MemoryBus()
    tp = bus.transport()
    rec = _HeldRecording("race")
    dash = Dashboard(tp, "race", rec, modalities=["laser"], poll=60.0)
    dash.start()
    pub = tp.publisher(keys.activity("race", "laser"))
    seen: list[str | None] = []

    def read(n: int) -> None:  # as the demo does, as soon as the count allows it
        if dash.wait_for(lambda d: d.mods["laser"].lists >= n, 30):
            seen.append(dash.mods["laser"].landmark)

    try:
        for n, label in enumerate(["door", "desk", "lab"], start=1):
            entry = w.HypothesisEntry(id=0, seq_id=0, activity=0.9, landmark=label)
            lst = w.ActivityList(modality="laser", seq=n - 1, t=float(n), receptors=1,
                                 hypotheses=[entry])  # fmt: skip
            rec.inside.clear()
            rec.go.clear()
            pub.put(w.encode(lst))
            assert rec.inside.wait(30)  # the list counted, its landmark not yet set
            reader = threading.Thread(target=read, args=(n,))
            reader.start()
            reader.join(0.5)  # a dashboard without the lock answers here, half way
            rec.go.set()
            reader.join(30)
    finally:
        rec.go.set()
        dash.stop()
    assert seen == ["door", "desk", "lab"]
