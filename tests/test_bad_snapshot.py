"""A bad snapshot in the store (issue 15): the node says so, counts it and
restores the newest good version; a pickle put on the maps key never runs.
Real processes over real Zenoh on loopback: ``dtem store`` (SQLite) and
``dtem node``, the test process putting the snapshots."""

from __future__ import annotations

import time

import msgpack
import pytest
from dtem.tools.dev import fuzz

from dtem import wire as w
from dtem.core import Learner, Params, RemoteHypothesis
from dtem.core.reference import ReferenceLearner
from dtem.mesh import keys
from streams import random_walk_events

pytestmark = [pytest.mark.mesh, pytest.mark.slow, pytest.mark.timeout(240)]

MOD = "laser_left"


def _message(mesh, lrn, learner: bytes) -> bytes:  # type: ignore[no-untyped-def]
    header = w.SnapshotHeader(
        mesh=mesh.name,
        modality=MOD,
        t=lrn.last_time,
        created=time.time(),
        params=lrn.params.model_dump(mode="json"),
        counts=dict(lrn.stats()),
        samples=lrn.samples,
    )
    return w.encode(w.Snapshot(header=header, learner=learner))


def _put_stored(mesh, payloads: list[bytes]) -> None:  # type: ignore[no-untyped-def]
    """Put each payload to the maps key, one after the other, each once the
    store lists the one before (its writer keeps the order of arrival)."""
    key = keys.stored_map(mesh.name, MOD)
    for n, payload in enumerate(payloads, start=1):
        mesh.transport.put(key, payload)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            replies = [r for r in mesh.transport.get(f"{key}?versions", timeout=5) if r.ok]
            if replies and len(msgpack.unpackb(replies[0].payload)) == n:
                break
        else:
            raise AssertionError(f"the store did not list version {n}")


def _status(mesh) -> w.Status:  # type: ignore[no-untyped-def]
    replies = [r for r in mesh.transport.get(keys.status(mesh.name, MOD), timeout=10) if r.ok]
    assert replies
    return w.decode(replies[0].payload, (w.Status,), max_size=None)


def _live_learner(mesh) -> bytes:  # type: ignore[no-untyped-def]
    replies = [r for r in mesh.transport.get(keys.live_map(mesh.name, MOD), timeout=10) if r.ok]
    assert replies
    return w.decode(replies[0].payload, (w.Snapshot,), max_size=None).learner


def test_bad_newest_snapshots_fall_back_to_the_newest_good_one(mesh, tmp_path) -> None:
    lrn = Learner(Params(), modality=MOD)
    for i, (t, k, s, pose) in enumerate(random_walk_events(2000, seed=3)):
        if i % 5 == 0:
            lrn.feed_remote("laser_right", [RemoteHypothesis(i % 7, 1, 0.9)], t=t)
        lrn.feed_event(t, k, s, pose)
    good = lrn.to_bytes()
    gs = fuzz.snapshot_array(good, "gs")
    gs[5] = 10**6  # G_L: the first event segfaulted on it before issue 15
    hostile = fuzz.resign(good, {"gs": gs})
    mesh.store(tmp_path / "maps.db")
    _put_stored(
        mesh,
        [_message(mesh, lrn, good), _message(mesh, lrn, hostile), b"\x93not a snapshot"],
    )

    node = mesh.node(MOD, "--snapshot-every", "0")
    st = _status(mesh)
    assert st.restored
    assert st.rejected == {"bad_snapshot": 2}  # the garbage (newest), then the hostile one
    assert st.stats == lrn.stats()
    assert _live_learner(mesh) == good
    assert node.poll() is None
    log = mesh.log_of(node)
    assert "field gs[G_L]" in log and "from version 1, the newest good one" in log


def test_pickle_on_the_maps_key_does_not_run(mesh, tmp_path) -> None:
    """Issue 15's second hole: a reference node restored the maps key with
    pickle. A snapshot whose learner bytes would, unpickled, create a file
    is refused and counted; the node restores the good version before it."""
    ref = ReferenceLearner(Params(), modality=MOD)
    for t, k, s, pose in random_walk_events(300, seed=4):
        ref.feed_event(t, k, s, pose)
    marker = tmp_path / "pickle-ran"
    mesh.store(tmp_path / "maps.db")
    _put_stored(
        mesh,
        [
            _message(mesh, ref, ref.to_bytes()),
            _message(mesh, ref, fuzz.pickle_payload(str(marker))),
        ],
    )

    node = mesh.node(MOD, "--reference", "--snapshot-every", "0")
    st = _status(mesh)
    assert not marker.exists()
    assert st.restored and st.rejected == {"bad_snapshot": 1}
    assert st.stats == ref.stats()
    assert _live_learner(mesh) == ref.to_bytes()
    assert node.poll() is None
    assert "not a reference snapshot" in mesh.log_of(node)
