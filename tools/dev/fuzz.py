"""Property-based fuzzing of every decoder at dtem's edge (a developer tool).

    python tools/dev/fuzz.py --minutes N [--decoder NAME ...]

Each decoder takes bytes (or text) from outside the process: wire messages on
every key a node reads or answers, the numba and reference learners'
snapshots, ``--params`` files, CARMEN / g2o log lines, and the map exports.
The property, for every example `hypothesis <https://hypothesis.works>`_
draws: a typed dtem error (:class:`~dtem.core.errors.DtemError`) or a
correct result, and a rejected input leaves the map as it was; never another
exception, a crash, a hang or an allocation out of proportion to the input.
Examples are random bytes, truncations and bit flips of good payloads, and
structurally valid payloads (for snapshots: with a valid checksum) whose
fields hold hostile values (-1, 2**31, NaN, huge lengths, wrong types).

``tests/test_fuzz.py`` runs every decoder for a bounded number of examples;
this script runs each for ``--minutes`` in a child process of its own, with
numba's bounds checking on (``NUMBA_BOUNDSCHECK=1``: an index out of range
raises instead of reading another object's memory, so an accepted snapshot
that would make a kernel stray is found even when it does not segfault) and
its address space limited (``--memory-mb``), so that a crash, a hang
(``--hang-seconds`` without an example finishing) or a huge allocation is
reported as a failure of that decoder instead of ending the run. It prints
one JSON document: examples tried, accepted and rejected per decoder, and
the failures with the example that caused each.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dtem import wire as w
from dtem.core import Learner, Params, RemoteHypothesis
from dtem.core.errors import DtemError, InputError, SnapshotError
from dtem.core.reference import ReferenceLearner
from dtem.core.snapshot_check import ARRAY_KINDS
from dtem.mesh import keys

__all__ = ["DECODERS", "Decoder", "check", "plain_list_agrees", "resign"]

# ------------------------------------------------------------------ hostile values
EDGE_INTS = [-(2**63), -(2**31) - 1, -(2**31), -2, -1, 0, 1, 2, 3, 7, 2**31 - 1, 2**31, 2**32]
EDGE_INTS += [2**62, 2**63 - 1, 10**6]
EDGE_FLOATS = [math.nan, math.inf, -math.inf, -1.0, -0.0, 0.0, 1e-300, 0.5, 1.0, 2.0, 1e308]

hostile_int = st.one_of(st.sampled_from(EDGE_INTS), st.integers(-(2**63), 2**63 - 1))
hostile_float = st.one_of(st.sampled_from(EDGE_FLOATS), st.floats())
hostile_array = st.fixed_dictionaries(
    {
        "dtype": st.sampled_from(["<f8", "<f4", "<i8", "|u1", "|O", "<U8", "V8", "(2,)f8", ""]),
        "shape": st.lists(st.sampled_from([0, 1, 3, 2**31, 2**62, -1]), max_size=5),
        "data": st.binary(max_size=64),
    }
)
leaf = st.one_of(
    st.none(),
    st.booleans(),
    hostile_int,
    hostile_float,
    st.text(max_size=12),
    st.binary(max_size=32),
    hostile_array,
)
hostile_value = st.recursive(
    leaf,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=8,
)


def _flip(data: bytes, flips: list[tuple[int, int]]) -> bytes:
    b = bytearray(data)
    for pos, bit in flips:
        if b:
            b[pos % len(b)] ^= 1 << bit
    return bytes(b)


def damaged(base: bytes) -> st.SearchStrategy[bytes]:
    """Random bytes, truncations and bit flips of ``base``."""
    return st.one_of(
        st.binary(max_size=256),
        st.integers(0, max(len(base) - 1, 0)).map(lambda n: base[:n]),
        st.lists(st.tuples(st.integers(0, 2**31), st.integers(0, 7)), min_size=1, max_size=6).map(
            lambda f: _flip(base, f)
        ),
    )


def _replace_path(doc: Any, path: list[int], value: Any) -> Any:
    """``doc`` with the node at ``path`` (indices into keys/items, taken modulo
    their count) replaced by ``value``."""
    if not path or not isinstance(doc, dict | list) or not doc:
        return value
    if isinstance(doc, dict):
        out = dict(doc)
        k = list(out)[path[0] % len(out)]
        out[k] = _replace_path(out[k], path[1:], value)
        return out
    lst = list(doc)
    i = path[0] % len(lst)
    lst[i] = _replace_path(lst[i], path[1:], value)
    return lst


def mutated_doc(doc: Any) -> st.SearchStrategy[Any]:
    """``doc`` (plain msgpack values) with 1-3 nodes replaced by hostile values."""
    one = st.tuples(st.lists(st.integers(0, 2**16), min_size=1, max_size=6), hostile_value)

    def apply(edits: list[tuple[list[int], Any]]) -> Any:
        out = doc
        for path, value in edits:
            out = _replace_path(out, path, value)
        return out

    return st.lists(one, min_size=1, max_size=3).map(apply)


def _packb(doc: Any) -> bytes:
    try:
        return bytes(msgpack.packb(doc, use_bin_type=True))
    except (OverflowError, TypeError, ValueError):
        return b"\xc1"  # a value msgpack cannot hold: the reserved byte


# ------------------------------------------------------------------ the base maps
def _base_learner() -> Learner:
    """A map with every kind of state: a clusterer and a smoothing window
    (samples), mirrors and bundles (a remote modality), free edge slots
    (removed edges), anticipation."""
    rng = np.random.default_rng(5)
    lrn = Learner(Params(default_modality={"preprocess": {"smooth": 3}}), modality="a")
    centres = rng.uniform(0, 1, (12, 6))
    place, t = 0, 0.0
    for i in range(1500):
        if rng.random() < 0.3:
            place = (place + 1) % len(centres)
        t += 0.25
        if i % 5 == 0:
            lrn.feed_remote("b", [RemoteHypothesis(i % 7, 1, 0.9)], t=t)
        lrn.feed_sample(t, centres[place] + 0.02 * rng.standard_normal(6), (float(place), 0, 0))
    for _ in range(3000):
        t += 1.0 + 0.1 * rng.standard_normal() ** 2
        lrn.feed_event(t, int(rng.integers(0, 15)), float(rng.uniform(0.55, 1.0)))
    return lrn


def _verifying_learner() -> Learner:
    """A ``laser`` map with every kind of recognition state: keyframes,
    creation times, followed places and a route anchor (2.5 minutes of the
    simulator's ``loop`` world: later laps revisit the first)."""
    from dtem.tools.sim import SimConfig, simulate

    cfg = SimConfig(duration=150.0)
    p = Params()
    laser = p.modalities["laser"]
    assert laser.recognition is not None
    # the simulated laser reads its range where nothing is hit: no return
    rec = laser.recognition.model_copy(update={"max_range": cfg.laser_range})
    laser = laser.model_copy(update={"recognition": rec})
    lrn = Learner(
        p.model_copy(update={"modalities": {**p.modalities, "laser": laser}}), modality="laser"
    )
    for t, x, pose in simulate("loop", cfg).steps(["laser"]):
        lrn.feed_sample(t, x["laser"], pose)
    return lrn


_BASE: dict[str, Any] = {}


def base(name: str) -> Any:
    """The good payloads the structured examples start from (built once)."""
    if not _BASE:
        lrn = _base_learner()
        ref = ReferenceLearner(lrn.params, modality="a")
        for i in range(300):
            if i % 5 == 0:
                ref.feed_remote("b", [RemoteHypothesis(i % 7, 1, 0.9)], t=float(i))
            ref.feed_event(float(i), i % 13, 0.9, (float(i), 0.0, 0.0))
        _BASE.update(snapshot=lrn.to_bytes(), reference=ref.to_bytes(), dim=6)
        _BASE.update(verifying=_verifying_learner().to_bytes())
    return _BASE[name]


def _as_array(a: np.ndarray) -> dict[str, Any]:
    """An array as a snapshot body holds it (little-endian bytes, dtype, shape)."""
    a = np.ascontiguousarray(a)
    a = a.astype(a.dtype.newbyteorder("<"))
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


def _from_array(d: dict[str, Any]) -> np.ndarray:
    return np.frombuffer(d["data"], dtype=d["dtype"]).reshape(d["shape"]).copy()


def resign(snapshot: bytes, arrays: dict[str, np.ndarray] | None = None, **state: Any) -> bytes:
    """``snapshot`` with some arrays and body fields replaced, its checksum
    made valid again: what a writer that means harm would send."""
    doc = msgpack.unpackb(snapshot, raw=False)
    body = msgpack.unpackb(doc["body"], raw=False)
    for name, a in (arrays or {}).items():
        body["arrays"][name] = _as_array(a)
    body.update(state)
    doc["body"] = _packb(body)
    doc["crc32"] = zlib.crc32(doc["body"])
    return _packb(doc)


def snapshot_array(snapshot: bytes, name: str) -> np.ndarray:
    body = msgpack.unpackb(msgpack.unpackb(snapshot, raw=False)["body"], raw=False)
    return _from_array(body["arrays"][name])


@st.composite
def hostile_snapshot(draw: st.DrawFn) -> bytes:
    """A structurally valid snapshot with a valid checksum, 1-3 fields hostile."""
    snap: bytes = base("snapshot")
    arrays: dict[str, np.ndarray] = {}
    state: dict[str, Any] = {}
    for _ in range(draw(st.integers(1, 3))):
        what = draw(st.sampled_from([*ARRAY_KINDS, "state", "header"]))
        if what == "state":
            key = draw(
                st.sampled_from(
                    ["remote_index", "sample_dim", "clusterer_dim", "last_time", "samples"]
                )
            )
            state[key] = draw(hostile_value)
            continue
        if what == "header":
            doc = msgpack.unpackb(snap, raw=False)
            doc["header"] = draw(mutated_doc(doc["header"]))
            snap = _packb(doc)
            continue
        a = arrays.get(what, snapshot_array(snap, what))
        if draw(st.integers(0, 9)) == 0:  # a shape of its own
            a = a.reshape(-1)[: draw(st.integers(0, a.size))]
        elif a.size:
            flat = a.reshape(-1).astype(np.int64 if a.dtype.kind in "iu" else np.float64)
            i = draw(st.integers(0, a.size - 1))
            flat[i] = draw(hostile_int if a.dtype.kind in "iu" else hostile_float)
            a = flat.reshape(a.shape)
        arrays[what] = a
    try:
        return resign(snap, arrays, **state)
    except Exception:  # the header mutation left no body to re-sign
        return snap


@st.composite
def hostile_recognition(draw: st.DrawFn) -> bytes:
    """A verifying map's snapshot, checksum valid, 1-3 fields of its
    recognition state (keyframes, creation times, followed places, route
    anchor) hostile."""
    snap: bytes = base("verifying")
    body = msgpack.unpackb(msgpack.unpackb(snap, raw=False)["body"], raw=False)
    rec = dict(body["recognition"])
    kf = dict(rec["keyframes"])
    for _ in range(draw(st.integers(1, 3))):
        what = draw(st.sampled_from(["born", *sorted(kf), "track", "anchor", "beams", "whole"]))
        if what in ("track", "anchor", "beams", "whole"):
            value = draw(hostile_value)
            if what == "anchor" and draw(st.booleans()):  # the right shape, one field hostile
                value = list(body["recognition"]["anchor"] or [0, 1.0, 0.5])
                value[draw(st.integers(0, 2))] = draw(st.one_of(hostile_int, hostile_float))
            if what == "whole":
                return resign(snap, recognition=value)
            rec[what] = value
            continue
        a = _from_array(rec["born"] if what == "born" else kf[what])
        if draw(st.integers(0, 9)) == 0:  # a shape of its own
            a = a.reshape(-1)[: draw(st.integers(0, a.size))]
        elif a.size:
            flat = a.reshape(-1).astype(np.int64 if a.dtype.kind in "iu" else np.float64)
            flat[draw(st.integers(0, a.size - 1))] = draw(
                hostile_int if a.dtype.kind in "iu" else hostile_float
            )
            a = flat.reshape(a.shape)
        if what == "born":
            rec["born"] = _as_array(a)
        else:
            kf[what] = _as_array(a)
    rec["keyframes"] = kf
    return resign(snap, recognition=rec)


# ------------------------------------------------------------------ exercising
_COUNTERS = ("samples", "clu_state[visit stamp]", "gs[G_N]", "learner.samples", "graph.n")


def exercise(lrn: Any, dim: int | None, rng_seed: int = 0) -> str:
    """Feed an accepted map events, samples and lists: inputs may be refused
    (a dtem error), nothing else may go wrong; it must snapshot and restore."""
    rng = np.random.default_rng(rng_seed)
    t = float(lrn.last_time or 0.0) + 1.0
    for i in range(40):
        t += float(rng.uniform(0.1, 2.0))
        with contextlib.suppress(DtemError):
            lrn.feed_remote("b", [RemoteHypothesis(i % 9, 1, float(rng.uniform(0, 1)))], t=t)
        try:
            lrn.anticipate(t)
            lrn.feed_event(t, int(rng.integers(0, 20)), float(rng.uniform(0.3, 1.0)))
            if dim is not None:
                lrn.feed_sample(t + 0.01, rng.uniform(0, 1, dim))
        except DtemError:
            pass
    lrn.to_json()
    try:
        again = type(lrn).from_bytes(lrn.to_bytes())
    except SnapshotError as exc:
        # a counter a hostile snapshot set at the checks' bound (2**62
        # samples, 2**53 events) and the run above pushed past it: the one
        # refusal of a map the learner wrote that is no bug
        if not any(f"field {c} " in str(exc) for c in _COUNTERS):
            raise
        return "accepted; a counter at its bound ran past it"
    if again.to_bytes() != lrn.to_bytes():
        raise AssertionError("a restored map does not snapshot to the same bytes")
    return "accepted"


def _sample_dim(data: bytes) -> int | None:
    try:
        dim = msgpack.unpackb(msgpack.unpackb(data, raw=False)["body"], raw=False)["sample_dim"]
        return int(dim) if isinstance(dim, int) else None
    except Exception:
        return None


def check_snapshot(data: bytes) -> str:
    try:
        lrn = Learner.from_bytes(data)
    except SnapshotError:
        return "rejected"
    return exercise(lrn, lrn.sample_dim)


class _Evil:
    """Unpickled, it would create the file named ``path``."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self) -> tuple[Any, ...]:
        return (open, (self.path, "w"))


def pickle_payload(marker: str) -> bytes:
    return pickle.dumps(_Evil(marker))


_MARKER = str(Path(tempfile.gettempdir()) / f"dtem-fuzz-pickle-ran-{os.getpid()}")


def check_reference(data: bytes) -> str:
    try:
        lrn = ReferenceLearner.from_bytes(data)
    except SnapshotError:
        result = "rejected"
    else:
        result = exercise(lrn, lrn.sample_dim)
    if os.path.exists(_MARKER):
        raise AssertionError("a pickle payload ran")
    return result


# ------------------------------------------------------------------ wire messages
def _messages() -> dict[str, bytes]:
    # times after the wire learner's last (200 s): a good message is learned
    x = np.linspace(0.5, 5.0, 36).astype(np.float32)
    hyp = w.HypothesisEntry(id=1, seq_id=0, activity=0.8)
    return {
        "sample": w.encode(w.Sample(t=1000.0, x=x, pose=(1.0, 2.0, 0.5), seq=3)),
        "samples": w.encode(
            w.Samples(t=np.array([1000.0, 1000.1]), x=np.stack([x, x]), pose=None, seq=3)
        ),
        "event": w.encode(w.Event(t=1000.0, cls=3, similarity=0.9)),
        "landmark": w.encode(w.Landmark(t=1000.0, label="door")),
        "activity": w.encode(
            w.ActivityList(modality="b", seq=0, t=1000.0, receptors=5, hypotheses=[hyp])
        ),
        "prediction": w.encode(
            w.Prediction(modality="b", t=1000.0, id=1, seq_id=0, cls=2, activity=0.5, kept=True)
        ),
    }


_INPUTS = (w.Sample, w.Samples, w.Event, w.Landmark)


class _WireLearner:
    """A small learner the decoded inputs are fed to, as a node feeds them."""

    def __init__(self) -> None:
        self.lrn = Learner(Params(), modality="a")
        t = 0.0
        for i in range(200):
            t += 1.0
            self.lrn.feed_sample(t, np.linspace(0.5, 5.0, 36) * (1 + (i % 7) / 10))


_WIRE: list[_WireLearner] = []


def check_wire(kind: str, payload: bytes) -> str:
    """Decode as the key of ``kind`` does; feed what decodes to a learner; a
    refusal leaves the learner's map unchanged."""
    expect: tuple[type[w.Message], ...]
    expect = (
        _INPUTS
        if kind in ("sample", "samples", "event", "landmark")
        else (w.ActivityList if kind == "activity" else w.Prediction,)
    )
    if kind == "activity":
        return _check_list(payload)
    try:
        msg = w.decode_input(payload, expect) if expect is _INPUTS else w.decode(payload, expect)
    except InputError:
        return "rejected"
    if not _WIRE:
        _WIRE.append(_WireLearner())
    lrn = _WIRE[0].lrn
    feeds: list[Callable[[], object]] = []
    if isinstance(msg, w.SampleRow | w.Sample):
        feeds.append(lambda: lrn.feed_sample(msg.t, msg.x, msg.pose))
    elif isinstance(msg, w.Samples):  # a node queues a batch's rows one by one
        feeds += [
            lambda i=i: lrn.feed_sample(float(msg.t[i]), msg.x[i])  # type: ignore[misc]
            for i in range(msg.t.size)
        ]
    elif isinstance(msg, w.Event):
        feeds.append(lambda: lrn.feed_event(msg.t, msg.cls, msg.similarity, msg.pose))
    outcome = "accepted"
    for feed in feeds:
        before = lrn.to_bytes()
        try:
            feed()
        except DtemError:
            if lrn.to_bytes() != before:
                raise AssertionError("a refused input changed the map") from None
            outcome = "refused by the learner"
    if outcome == "accepted" and feeds:
        _WIRE.clear()  # it learned: the next example starts from a fresh map
    return outcome


def plain_list_agrees(raw: object) -> None:
    """Assert that ``wire.plain_list`` gives up on ``raw`` (an unpacked
    message) or gives what full validation gives, each field of the same
    type; full validation refusing it, that the fast path refused it too."""
    if not isinstance(raw, dict):
        return
    plain = w.plain_list(raw)
    try:
        full = w.remote_list(w.ActivityList.model_validate(raw))
    except Exception:
        assert plain is None, f"the fast path took what full validation refuses: {plain}"
        return
    if plain is not None:  # else not the plain case: decoded by full validation
        assert plain == full, (plain, full)
        assert [type(v) for v in plain] == [type(v) for v in full]


def _check_list(payload: bytes) -> str:
    """A peer's list as a node decodes it (``wire.decode_list``, its fast
    path where it applies), which must agree with full validation, then fused
    into a learner; a refusal leaves the map unchanged."""
    try:
        full: w.RemoteList | None = w.remote_list(w.decode(payload, (w.ActivityList,)))
    except InputError:
        full = None
    try:
        lst = w.decode_list(payload)
    except InputError:
        if full is not None:
            raise AssertionError("decode_list refused a list full validation takes") from None
        return "rejected"
    if lst != full:
        raise AssertionError(f"decode_list gave {lst}, full validation {full}")
    if not _WIRE:
        _WIRE.append(_WireLearner())
    lrn = _WIRE[0].lrn
    before = lrn.to_bytes()
    try:
        lrn.feed_remote(lst.modality, lst.hypotheses, t=lst.t)
    except DtemError:
        if lrn.to_bytes() != before:
            raise AssertionError("a refused input changed the map") from None
        return "refused by the learner"
    _WIRE.clear()  # it learned: the next example starts from a fresh map
    return "accepted"


def wire_strategy(kind: str) -> st.SearchStrategy[bytes]:
    good = _messages()[kind]
    return st.one_of(damaged(good), mutated_doc(msgpack.unpackb(good, raw=False)).map(_packb))


# ------------------------------------------------------------------ queries
class _Queries:
    """A node and a store on an in-process bus, answering fuzzed selectors."""

    def __init__(self) -> None:
        from dtem.mesh.node import MapperNode, NodeConfig
        from dtem.mesh.store import MapStore
        from dtem.mesh.transport import MemoryBus

        self.tmp = tempfile.TemporaryDirectory()
        bus = MemoryBus()
        self.store = MapStore(bus.transport(), Path(self.tmp.name) / "maps.db", mesh="f")
        self.store.start()
        cfg = NodeConfig(mesh="f", modality="a", restore=False, snapshot_every=None)
        self.node = MapperNode(bus.transport(), cfg)
        self.node.start()
        self.tp = bus.transport()
        self.maps = keys.stored_map("f", "a")
        self.tp.put(self.maps, base("snapshot")[:1000])
        self.tp.put(self.maps, b"second")


_QUERIES: list[_Queries] = []


def check_query(target: str, params: str) -> str:
    if not _QUERIES:
        _QUERIES.append(_Queries())
    q = _QUERIES[0]
    key = {"map": keys.live_map("f", "a"), "status": keys.status("f", "a")}.get(target, q.maps)
    replies = q.tp.get(f"{key}?{params}", timeout=10)
    if not replies and target != "store":  # the store answers nothing for an absent version
        raise AssertionError(f"no reply to {key}?{params}")
    if not q.node.running or not q.tp.get(f"{q.maps}?meta", timeout=10):
        raise AssertionError("the node or the store stopped answering")
    return "accepted" if replies and all(r.ok for r in replies) else "rejected"


param_text = st.text(
    alphabet=st.sampled_from(list("=;&?%*$#/\\0123456789-abcdefghijklmnopqrstuvwxyz")),
    max_size=40,
)
query_params = st.one_of(
    param_text,
    st.tuples(
        st.sampled_from(["format", "snapshot", "version", "versions", "meta"]),
        st.one_of(
            st.sampled_from(["snapshot", "summary", "graphml", "json", "put", "", "-1", "0"]),
            st.integers(-(2**70), 2**70).map(str),
            param_text,
        ),
    ).map(lambda kv: f"{kv[0]}={kv[1]}"),
)


# ------------------------------------------------------------------ params files
def check_params(text: str) -> str:
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False, encoding="utf-8") as f:
        f.write(text)
    try:
        p = Params.from_file(f.name)
    except DtemError:
        return "rejected"
    finally:
        os.unlink(f.name)
    lrn = Learner(p, modality="a")
    for i in range(20):
        with contextlib.suppress(DtemError):
            lrn.feed_sample(float(i), np.linspace(0.5, 5.0, 36) * (1 + (i % 5) / 10))
    lrn.feed_event(100.0, 3, 0.9)
    return "accepted"


def _params_text(doc: Any) -> str:
    try:
        return json.dumps(doc, allow_nan=True)
    except (TypeError, ValueError):
        return "{"


params_strategy = st.one_of(
    st.text(max_size=200),
    mutated_doc(Params().model_dump(mode="json")).map(_params_text),
    st.integers(0, 4000).map(lambda n: _params_text(Params().model_dump(mode="json"))[:n]),
)


# ------------------------------------------------------------------ log lines
_FLASER = "FLASER 5 1.0 2.0 3.0 4.0 5.0 0.1 0.2 0.3 0.1 0.2 0.3 {t} host {t}"
_ROBOTLASER = (
    "ROBOTLASER1 0 -1.5707 3.1415 0.7853 81.9 0.01 0 5 1.0 2.0 3.0 4.0 5.0 0 "
    "0.1 0.2 0.3 0.1 0.2 0.3 0 0 0.55 0.375 1000000 {t} host {t}"
)
_TOKENS = ["nan", "inf", "-inf", "-1", "0", "1e309", "2147483648", "-2147483649", "", "1", "x"]


@st.composite
def log_text(draw: st.DrawFn) -> str:
    lines = []
    for i in range(draw(st.integers(0, 8))):
        line = draw(st.sampled_from([_FLASER, _ROBOTLASER])).format(t=10.0 + i)
        tokens = line.split()
        for _ in range(draw(st.integers(0, 3))):
            j = draw(st.integers(0, len(tokens) - 1))
            tokens[j] = draw(st.one_of(st.sampled_from(_TOKENS), st.text(max_size=8)))
        if draw(st.booleans()):
            tokens = tokens[: draw(st.integers(0, len(tokens)))]
        lines.append(" ".join(tokens))
    if draw(st.booleans()):
        lines.append(draw(st.text(max_size=80)))
    return "\n".join(lines) + "\n"


def check_log(text: str) -> str:
    from dtem.tools.logs import read_scans

    with tempfile.NamedTemporaryFile("w", suffix=".log", delete=False, encoding="utf-8") as f:
        f.write(text)
    try:
        scans = list(read_scans(f.name))
    except DtemError:
        return "rejected"
    finally:
        os.unlink(f.name)
    times = [s.t for s in scans]
    if times != sorted(times) or not all(math.isfinite(t) for t in times):
        raise AssertionError(f"scan times not a finite, non-decreasing clock: {times}")
    for s in scans:
        if not (np.all(np.isfinite(s.ranges)) and np.all(s.ranges >= 0) and s.ranges.size):
            raise AssertionError("a scan with a range that is not finite and non-negative")
    return "accepted"


# ------------------------------------------------------------------ exports
events_strategy = st.lists(
    st.tuples(st.floats(0.01, 5.0), st.integers(0, 30), st.floats(0.0, 1.0), st.booleans()),
    max_size=200,
)


def check_export(events: list[tuple[float, int, float, bool]]) -> str:
    """A map's JSON through json text and its GraphML through networkx give
    the same receptors and edges back."""
    import networkx as nx

    lrn = Learner(Params(), modality="a")
    t = 0.0
    for i, (dt, k, s, remote) in enumerate(events):
        t += dt
        if remote:
            lrn.feed_remote("b", [RemoteHypothesis(i % 4, 0, s)], t=t)
        lrn.feed_event(t, k, s, (t, -t, 0.0) if i % 2 else None)
    m = lrn.to_json()
    if json.loads(json.dumps(m, allow_nan=False)) != m:
        raise AssertionError("the JSON export does not round-trip")
    graph = nx.parse_graphml(lrn.to_graphml())
    nodes = len(m["receptors"]) + len(m["mirrors"])
    links = len(m["edges"]) + len(m["cross_edges"])
    if graph.number_of_nodes() != nodes or graph.number_of_edges() != links:
        raise AssertionError(
            f"GraphML holds {graph.number_of_nodes()} nodes and {graph.number_of_edges()} "
            f"edges, the map {nodes} and {links}"
        )
    return "accepted"


# ------------------------------------------------------------------ the table
@dataclass(frozen=True)
class Decoder:
    strategy: Callable[[], st.SearchStrategy[Any]]
    check: Callable[[Any], str]


def _wire(kind: str) -> Decoder:
    return Decoder(lambda: wire_strategy(kind), lambda p: check_wire(kind, p))


DECODERS: dict[str, Decoder] = {
    **{f"wire_{k}": _wire(k) for k in _messages()},
    "snapshot_bytes": Decoder(lambda: damaged(base("snapshot")), check_snapshot),
    "snapshot_fields": Decoder(hostile_snapshot, check_snapshot),
    "snapshot_recognition": Decoder(hostile_recognition, check_snapshot),
    "reference_snapshot": Decoder(
        lambda: st.one_of(
            damaged(base("reference")),
            mutated_doc(msgpack.unpackb(base("reference"), raw=False)).map(_packb),
            st.just(pickle_payload(_MARKER)),
        ),
        check_reference,
    ),
    "query": Decoder(
        lambda: st.tuples(st.sampled_from(["map", "status", "store"]), query_params),
        lambda tp: check_query(*tp),
    ),
    "params_file": Decoder(lambda: params_strategy, check_params),
    "log_lines": Decoder(log_text, check_log),
    "export": Decoder(lambda: events_strategy, check_export),
}


def check(name: str, example: Any) -> str:
    """Run decoder ``name``'s property on one example: its outcome, or the error."""
    return DECODERS[name].check(example)


# ------------------------------------------------------------------ the runner
def _run_child(name: str, seconds: float, report: Path, current: Path) -> None:
    """Fuzz one decoder in this process for ``seconds``; counts to ``report``."""
    import logging

    logging.disable(logging.WARNING)  # bad lines and inputs are logged by design
    counts: dict[str, Any] = {"examples": 0, "outcomes": {}, "failures": []}
    dec = DECODERS[name]
    base("snapshot")  # the base maps, and the kernels compiled, before the clock runs
    exercise(Learner.from_bytes(base("snapshot")), base("dim"))
    end = time.monotonic() + seconds

    def save() -> None:
        report.write_text(json.dumps(counts))

    @settings(
        max_examples=200,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
        derandomize=False,
    )
    @given(dec.strategy())
    def prop(example: Any) -> None:
        current.write_text(repr(example)[:4000])
        outcome = dec.check(example)
        counts["examples"] += 1
        counts["outcomes"][outcome] = counts["outcomes"].get(outcome, 0) + 1
        current.write_text("")

    while time.monotonic() < end:
        try:
            prop()
        except Exception as exc:
            notes = "\n".join(getattr(exc, "__notes__", []))
            error = f"{type(exc).__name__}: {exc}"[:1000]
            seen = [f for f in counts["failures"] if f["error"] == error]
            if seen:
                seen[0]["times"] += 1
            else:
                counts["failures"].append({"error": error, "times": 1, "example": notes[:1500]})
        save()
    save()


def _limit_memory(mb: int) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (mb * 2**20, mb * 2**20))


def run(names: list[str], minutes: float, memory_mb: int, hang_seconds: float) -> dict[str, Any]:
    out: dict[str, Any] = {"minutes_per_decoder": minutes, "decoders": {}}
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1")
    with tempfile.TemporaryDirectory() as tmp:
        # a cache of its own: bounds-checked kernels must not replace the fast ones
        env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba-cache")
        for name in names:
            report, current = Path(tmp) / f"{name}.json", Path(tmp) / f"{name}.current"
            errors = Path(tmp) / f"{name}.stderr"
            cmd = [sys.executable, __file__, "--child", name, "--minutes", str(minutes)]
            cmd += ["--report", str(report), "--current", str(current)]
            cmd += ["--memory-mb", str(memory_mb)]
            started = time.monotonic()
            with errors.open("wb") as err:
                child = subprocess.Popen(cmd, env=env, stderr=err)
                rc, hung = _wait(child, current, hang_seconds, minutes * 60 + 900)
            res: dict[str, Any] = json.loads(report.read_text()) if report.exists() else {}
            res.setdefault("examples", 0)
            res.setdefault("failures", [])
            res["seconds"] = round(time.monotonic() - started, 1)
            if rc != 0:
                last = current.read_text() if current.exists() else ""
                why = "hung" if hung else f"exit {rc}"
                tail = errors.read_text(errors="replace")[-2000:]
                res["failures"].append({"error": f"child {why}: {tail}", "example": last})
            out["decoders"][name] = res
    out["failures"] = sum(len(d["failures"]) for d in out["decoders"].values())
    return out


def _wait(
    child: subprocess.Popen[bytes], current: Path, hang: float, limit: float
) -> tuple[int, bool]:
    """The child's exit code, and whether it was killed for one example
    running longer than ``hang`` seconds (or the whole run past ``limit``)."""
    start = time.monotonic()
    busy_since: float | None = None
    while True:
        try:
            return int(child.wait(1.0)), False
        except subprocess.TimeoutExpired:
            pass
        try:
            busy = bool(current.read_text())
        except OSError:
            busy = False
        now = time.monotonic()
        busy_since = (busy_since or now) if busy else None
        if (busy_since is not None and now - busy_since > hang) or now - start > limit:
            child.kill()
            return int(child.wait()), True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python tools/dev/fuzz.py", description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=1.0, help="time per decoder (default 1)")
    p.add_argument(
        "--decoder",
        action="append",
        choices=sorted(DECODERS),
        help="fuzz only this decoder (repeatable; default all)",
    )
    p.add_argument("--memory-mb", type=int, default=4096, help="address space of a child (MB)")
    p.add_argument(
        "--hang-seconds", type=float, default=120.0, help="an example running longer hangs"
    )
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--report", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--current", type=Path, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        _limit_memory(args.memory_mb)
        _run_child(args.child, args.minutes * 60, args.report, args.current)
        return 0
    names = args.decoder or sorted(DECODERS)
    result = run(names, args.minutes, args.memory_mb, args.hang_seconds)
    print(json.dumps(result, indent=2))
    return 1 if result["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
