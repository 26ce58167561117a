"""Determinism and the snapshot codec: restore-and-continue equals an uninterrupted run."""

from __future__ import annotations

import msgpack
import pytest

from dtem.core import (
    CorruptSnapshotError,
    Learner,
    Params,
    RemoteHypothesis,
    SnapshotError,
    SnapshotVersionError,
)
from dtem.core.reference import ReferenceLearner
from dtem.core.snapshot import read_header
from streams import random_walk_samples

PARAMS = Params(default_modality={"preprocess": {"smooth": 3}})


def run(cls: type, n: int = 2500, restore_at: int | None = None):  # type: ignore[no-untyped-def]
    lrn = cls(PARAMS, modality="a")
    ups = []
    for i, (t, x, pose) in enumerate(random_walk_samples(n, seed=7)):
        if i == restore_at:
            lrn = cls.from_bytes(lrn.to_bytes())
        if i % 5 == 0:
            lrn.feed_remote(
                "b", [RemoteHypothesis(i % 7, 1, 0.9), RemoteHypothesis(i % 3 + 7, 2, 0.4)], t=t
            )
        if i % 11 == 0:
            while (p := lrn.anticipate(t)) is not None:
                ups.append(p)
        u = lrn.feed_sample(t, x, pose)
        if u is not None:
            ups.append(u)
    return ups, lrn


@pytest.mark.parametrize("cls", [Learner, pytest.param(ReferenceLearner, marks=pytest.mark.slow)])
def test_runs_are_deterministic(cls: type) -> None:
    (u1, l1), (u2, l2) = run(cls), run(cls)
    assert u1 == u2
    assert l1.to_bytes() == l2.to_bytes()


@pytest.mark.parametrize("cls", [Learner, pytest.param(ReferenceLearner, marks=pytest.mark.slow)])
@pytest.mark.parametrize("at", [0, 1, 997, 2000])
def test_restore_then_continue_equals_uninterrupted(cls: type, at: int) -> None:
    (u1, l1), (u2, l2) = run(cls), run(cls, restore_at=at)
    assert u1 == u2
    assert l1.stats() == l2.stats()
    if cls is Learner:
        assert l1.to_bytes() == l2.to_bytes()


def test_snapshot_of_empty_learner_round_trips() -> None:
    lrn = Learner(modality="x")
    again = Learner.from_bytes(lrn.to_bytes())
    assert again.stats() == lrn.stats() and again.modality == "x"
    assert again.feed_sample(0.0, [1.0, 2.0]) is not None


def test_header_is_readable_alone() -> None:
    _, lrn = run(Learner, n=500)
    h = read_header(lrn.to_bytes())
    assert h["modality"] == "a" and h["counts"] == lrn.stats()
    assert Params.model_validate(h["params"]) == PARAMS


@pytest.fixture(scope="module")
def snapshot() -> bytes:
    return run(Learner, n=800)[1].to_bytes()


@pytest.mark.parametrize("cut", [0, 1, 10, 1000, -1])
def test_truncated_snapshot_is_rejected(snapshot: bytes, cut: int) -> None:
    with pytest.raises(CorruptSnapshotError):
        Learner.from_bytes(snapshot[:cut])


def test_flipped_byte_is_rejected(snapshot: bytes) -> None:
    data = bytearray(snapshot)
    data[len(data) // 2] ^= 0x40
    with pytest.raises(SnapshotError):
        Learner.from_bytes(bytes(data))


@pytest.mark.parametrize("field,value", [("version", 99), ("format", "other"), ("version", None)])
def test_unknown_format_or_version_is_rejected(snapshot: bytes, field: str, value: object) -> None:
    doc = msgpack.unpackb(snapshot)
    doc[field] = value
    with pytest.raises(SnapshotVersionError, match=r"version|format"):
        Learner.from_bytes(msgpack.packb(doc))


def _with_array(snapshot: bytes, name: str, fn) -> bytes:  # type: ignore[no-untyped-def]
    """The snapshot with array ``name`` replaced by ``fn(array)``, checksum intact."""
    import zlib

    import numpy as np

    doc = msgpack.unpackb(snapshot)
    body = msgpack.unpackb(doc["body"])
    a = body["arrays"][name]
    arr = fn(np.frombuffer(a["data"], dtype=a["dtype"]).reshape(a["shape"]))
    arr = arr.astype(arr.dtype.newbyteorder("<"))
    body["arrays"][name] = {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}
    doc["body"] = msgpack.packb(body)
    doc["crc32"] = zlib.crc32(doc["body"])
    return msgpack.packb(doc)  # type: ignore[no-any-return]


@pytest.mark.parametrize("name", ["rf", "ri", "ef", "ei"])
def test_arrays_of_the_wrong_shape_are_rejected(snapshot: bytes, name: str) -> None:
    """A well-formed, checksummed snapshot whose receptor or edge arrays lack a
    row: refused with a reason, not read into the records."""
    bad = _with_array(snapshot, name, lambda a: a[:-1])
    with pytest.raises(CorruptSnapshotError, match=r"wrong shape|do not match"):
        Learner.from_bytes(bad)
    assert Learner.from_bytes(_with_array(snapshot, name, lambda a: a)).to_bytes() == snapshot


@pytest.mark.parametrize("name", ["ri", "ei"])
def test_indices_beyond_int32_are_rejected(snapshot: bytes, name: str) -> None:
    """Int fields are held as int32: a (checksummed) snapshot whose values do
    not fit is refused, not wrapped around into other receptors or edges."""

    def too_big(a):  # type: ignore[no-untyped-def]
        a = a.astype("int64")
        a[0, 0] = 2**31
        return a

    with pytest.raises(CorruptSnapshotError, match="out of range"):
        Learner.from_bytes(_with_array(snapshot, name, too_big))


@pytest.mark.parametrize(("name", "row"), [("ei", 0), ("ei", 1), ("ei", 4), ("ri", 5), ("ri", 8)])
def test_links_outside_the_arrays_are_rejected(snapshot: bytes, name: str, row: int) -> None:
    """An edge's ends and the list links must point into the snapshot's own
    arrays: one that points past them (checksum intact) is refused before any
    kernel follows it."""

    def past_the_end(a):  # type: ignore[no-untyped-def]
        a = a.copy()
        a[row, 0] = a.shape[1] + 1000
        return a

    with pytest.raises(CorruptSnapshotError, match="links point outside"):
        Learner.from_bytes(_with_array(snapshot, name, past_the_end))


@pytest.mark.parametrize("data", [b"", b"garbage", msgpack.packb([1, 2, 3]), "text"])
def test_garbage_is_rejected(data: object) -> None:
    with pytest.raises(SnapshotError):
        Learner.from_bytes(data)  # type: ignore[arg-type]


def _v1_stream(n: int, seed: int):  # type: ignore[no-untyped-def]
    """The stream tests/data/map-v1.msgpack was made from (400 events, seed 7)
    by the build before format version 2 (commit e776506)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    k = (np.arange(n) % 37 + rng.integers(0, 2, n)).astype(np.int64)
    s = rng.uniform(0.8, 1.0, n)
    pose = np.stack([np.arange(n) * 0.1, np.zeros(n), np.zeros(n)], axis=1)
    return t, k, s, pose


def test_version_1_snapshot_is_read_and_continues_exactly() -> None:
    """A map saved before the class blocks (version 1, with the class linked
    list) restores to the state the same stream builds now."""
    from pathlib import Path

    data = (Path(__file__).parent / "data" / "map-v1.msgpack").read_bytes()
    assert msgpack.unpackb(data, raw=False)["version"] == 1
    old = Learner.from_bytes(data)
    fresh = Learner(old.params, modality="v1test")
    fresh.feed_events(*_v1_stream(400, 7))
    assert old.to_json() == fresh.to_json()
    assert old.to_bytes() == fresh.to_bytes()
    t, k, s, pose = _v1_stream(600, 8)
    t = t + 1000.0
    assert old.feed_events(t, k, s, pose) == fresh.feed_events(t, k, s, pose)
    assert old.to_bytes() == fresh.to_bytes()


def test_version_2_snapshot_of_an_earlier_build_is_read_and_continues_exactly() -> None:
    """tests/data/map-v2.msgpack was written by commit 6df07b6, before receptors
    and edges became cache-line records in memory and before keyframes
    (version 3): this build reads it, and the map is the one the same stream
    builds now; rewritten, it is a version-3 snapshot of that map."""
    from pathlib import Path

    data = (Path(__file__).parent / "data" / "map-v2.msgpack").read_bytes()
    assert msgpack.unpackb(data, raw=False)["version"] == 2
    old = Learner.from_bytes(data)
    assert old.params == Params.model_validate(read_header(data)["params"])
    fresh = Learner(old.params, modality="v2test")
    fresh.feed_events(*_v1_stream(400, 7))
    assert old.to_bytes() == fresh.to_bytes()
    assert msgpack.unpackb(old.to_bytes(), raw=False)["version"] == 3
    assert old.to_json() == Learner.from_bytes(data).to_json()
    t, k, s, pose = _v1_stream(600, 8)
    t = t + 1000.0
    assert old.feed_events(t, k, s, pose) == fresh.feed_events(t, k, s, pose)


# A child process restores the snapshot in argv[1] and, if that succeeds,
# feeds it events: a kernel that reads outside the arrays ends the child with
# a signal (exit -11) instead of ending pytest.
_CHILD = """
import sys
from pathlib import Path
import numpy as np
from dtem.core import CorruptSnapshotError, Learner, RemoteHypothesis
try:
    lrn = Learner.from_bytes(Path(sys.argv[1]).read_bytes())
except CorruptSnapshotError as exc:
    print("refused:", exc)
    sys.exit(0)
t0 = (lrn.last_time or 0.0) + 1.0
for i in range(300):
    lrn.feed_remote("b", [RemoteHypothesis(i % 5, 1, 0.9)], t=t0 + i)
    lrn.feed_event(t0 + i, i % 40, 0.9)
    lrn.anticipate(t0 + i + 0.5)
lrn.to_bytes()
print("accepted")
sys.exit(3)
"""


def _hostile(snapshot: bytes, name: str, index: tuple[int, ...], value: int) -> bytes:
    def put(a):  # type: ignore[no-untyped-def]
        a = a.astype("int64")
        a[index] = value
        return a

    return _with_array(snapshot, name, put)


def _slow(*args: object) -> object:
    return pytest.param(*args, marks=pytest.mark.slow)


# each case is a child process (~1 s): the quick loop keeps issue 15's crash and
# the self-loop, `pytest -m slow` the rest
@pytest.mark.parametrize(
    ("name", "index", "value", "field"),
    [
        ("gs", (5,), 10**6, "gs[G_L]"),  # the crash of issue 15: the run's last receptor
        _slow("gs", (11,), 10**6, "gs[G_FREE]"),
        _slow("gs", (14,), 10**6, "gs[G_NMODS]"),
        _slow("gs", (7,), 10**6, "gs[G_ACT_N]"),
        _slow("gs", (10,), 10**6, "gs[G_NEXT_DST]"),
        _slow("gs", (13,), -(10**6), "gs[G_NFREE]"),
        _slow("gs", (9,), -5, "gs[G_IMAG_ROW]"),
        _slow("gs", (16,), 10**6, "gs[ACT]"),  # the first entry of the activity list
        _slow("ri", (4, 3), 200, "ri[RI_MOD]"),
        ("ei", (2, 0), 0, "ri[RL_IN]"),  # an edge that follows itself (a loop), not a tail
        _slow("clu_deg", (0,), 10**6, "clu_deg"),
        _slow("clu_nbr_id", (0, 0), 10**6, "clu_nbr_id"),
        _slow("clu_state", (1,), 10**6, "clu_state[prev_winner]"),
    ],
)
def test_hostile_field_with_valid_checksum_is_refused(
    snapshot: bytes, tmp_path, name: str, index: tuple[int, ...], value: int, field: str
) -> None:
    """Issue 15's hole: a snapshot whose checksum is right but whose scalar,
    index or link is out of range was restored and crashed the first event.
    Each is refused with a CorruptSnapshotError naming the field; a crash or a
    hang in the child fails the test instead of ending pytest."""
    import subprocess
    import sys

    path = tmp_path / "hostile.msgpack"
    path.write_bytes(_hostile(snapshot, name, index, value))
    child = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, timeout=120
    )
    assert child.returncode == 0, (child.returncode, child.stdout, child.stderr[-2000:])
    assert f"field {field}" in child.stdout, child.stdout


def test_snapshot_of_a_map_with_mirrors_and_free_slots_passes_the_checks() -> None:
    """The checks refuse no map the learner writes: one with a remote
    modality, removed edges (free slots) and anticipation."""
    from dtem.core import graph as g
    from streams import random_walk_events

    lrn = Learner(Params(), modality="a")
    for i, (t, k, s, pose) in enumerate(random_walk_events(5000, seed=3)):
        if i % 5 == 0:
            lrn.feed_remote("b", [RemoteHypothesis(i % 7, 1, 0.9)], t=t)
        lrn.feed_event(t, k, s, pose)
    assert int(lrn._g.gs[g.G_NFREE]) > 0 and int(lrn._g.gs[g.G_NMODS]) == 1
    data = lrn.to_bytes()
    assert Learner.from_bytes(data).to_bytes() == data


def test_a_loop_no_list_holds_is_found() -> None:
    """Links consistent both ways can still close a loop apart from every
    list (each slot's predecessor is another slot of the loop): pointer
    doubling finds the slots that never reach a list's end."""
    import numpy as np

    from dtem.core.snapshot_check import _all_reach

    #            0 <- 1 <- 2   and the loop 3 <- 4 <- 3
    link = np.array([-1, 0, 1, 4, 3])
    members = np.ones(5, dtype=bool)
    assert not _all_reach(link, members, link == -1)
    assert _all_reach(link[:3], members[:3], link[:3] == -1)
    long = np.arange(-1, 99_999)  # one chain of 100 000 links
    assert _all_reach(long, np.ones(long.size, dtype=bool), long == -1)
