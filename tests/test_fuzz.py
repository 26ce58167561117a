"""Property-based fuzzing of every decoder at the edge, a bounded number of
examples each (``tools/dev/fuzz.py`` runs the same properties for minutes, in
child processes with numba's bounds checking on). The property: a typed dtem
error or a correct result, and a refused input leaves the map unchanged;
see ``dtem.tools.dev.fuzz``. Crashes the fuzzer found are kept below as cases."""

from __future__ import annotations

import tracemalloc
import zlib
from typing import Any

import msgpack
import numpy as np
import pytest
from dtem.tools.dev import fuzz
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dtem import wire as w
from dtem.core import CorruptSnapshotError, Learner, Params, RemoteHypothesis, SnapshotError
from dtem.core.errors import InputError, InvalidRemoteError
from dtem.core.reference import ReferenceLearner

pytestmark = [pytest.mark.fuzz, pytest.mark.timeout(120)]

# examples per decoder: the whole file well under a minute once numba is warm
EXAMPLES = {"snapshot_fields": 60, "export": 25, "query": 40, "reference_snapshot": 60}
DEFAULT = 80


@pytest.mark.parametrize("name", sorted(fuzz.DECODERS))
def test_decoder_gives_a_typed_error_or_a_correct_result(name: str) -> None:
    dec = fuzz.DECODERS[name]
    outcomes: dict[str, int] = {}

    @settings(
        max_examples=EXAMPLES.get(name, DEFAULT),
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(dec.strategy())
    def prop(example: object) -> None:
        out = dec.check(example)
        outcomes[out] = outcomes.get(out, 0) + 1

    prop()
    assert sum(outcomes.values()) >= 10  # the examples ran, not only rejections of setup


# ----------------------------------------------------------------- kept cases
_PLAIN_LIST = msgpack.unpackb(
    w.encode(
        w.ActivityList(
            modality="b", zid="zb", seq=4, t=1.5, receptors=9, continuity=0.1,
            hypotheses=[
                w.HypothesisEntry(id=3, seq_id=1, activity=0.25, confidence=0.5, sensors=2,
                                  pose=(1.0, 2.0, 0.5), label="door"),
                w.HypothesisEntry(id=8, seq_id=0, activity=0.5, landmark="hall",
                                  landmark_weight=0.5),
            ],
        )
    )
)  # fmt: skip


@settings(max_examples=300, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(fuzz.mutated_doc(_PLAIN_LIST))
def test_the_activity_list_fast_path_never_accepts_what_validation_refuses(raw: object) -> None:
    """A node decodes its peers' lists with ``plain_list`` (no pydantic): on a
    hostile edit it gives up (full validation decides) or gives what full
    validation gives."""
    fuzz.plain_list_agrees(raw)


# found by `tools/dev/fuzz.py --decoder wire_activity` (10 minutes): a seq_id
# of 2**31 as a float passed full validation and overflowed the mirror's int32
# field in the learner (OverflowError, not a typed error)
_SEQ_ID_2_31 = (
    b"\x89\xa1v\x01\xa4type\xa8activity\xa8modality\xa1\x00\xa3zid\xa0\xa3seq\x00\xa1t"
    b"\xcb\x00\x00\x00\x00\x00\x00\x00\x00\xa9receptors\x01\xaacontinuity"
    b"\xcb\x00\x00\x00\x00\x00\x00\x00\x00\xaahypotheses\x91\x8b\xa2id\x00\xa6seq_id"
    b"\xcbA\xe0\x00\x00\x00\x00\x00\x00\xa8activity\xcb\x00\x00\x00\x00\x00\x00\x00"
    b"\x01\xaaconfidence\x00\xa8verified\x00\xa6offset\xc0\xa7sensors\x01\xa4pose\xc0"
    b"\xa5label\xc0\xa8landmark\xc0\xaflandmark_weight\x00"
)


def test_a_remote_id_past_int32_is_refused_by_the_learner() -> None:
    assert fuzz.check("wire_activity", _SEQ_ID_2_31) == "refused by the learner"
    lrn = Learner(Params(), modality="a")
    for rid, seq in ((2**31, 0), (0, 2**31), (0, -(2**31) - 1), (2**40, 2**40)):
        with pytest.raises(InvalidRemoteError, match="ids above"):
            lrn.feed_remote("b", [RemoteHypothesis(rid, seq, 0.5)], t=1.0)
    lrn.feed_remote("b", [RemoteHypothesis(2**31 - 1, 2**31 - 1, 0.5)], t=1.0)


def test_a_length_field_of_2_31_does_not_allocate() -> None:
    """An array header claiming 2**31 elements (16 GB of float64) with a few
    bytes of data: refused, and the decoder allocates nothing of that size."""
    good = msgpack.unpackb(fuzz._messages()["sample"], raw=False)
    good["x"] = {"dtype": "<f8", "shape": [2**31], "data": b"\0" * 8}
    snap = fuzz.resign(fuzz.base("snapshot"))
    doc = msgpack.unpackb(snap, raw=False)
    body = msgpack.unpackb(doc["body"], raw=False)
    body["arrays"]["ef"] = {"dtype": "<f8", "shape": [5, 2**31], "data": b"\0" * 8}
    doc["body"] = msgpack.packb(body)
    doc["crc32"] = zlib.crc32(doc["body"])
    tracemalloc.start()
    try:
        with pytest.raises(InputError):
            w.decode(msgpack.packb(good), (w.Sample,))
        with pytest.raises(CorruptSnapshotError):
            Learner.from_bytes(msgpack.packb(doc))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20, f"peak {peak / 2**20:.0f} MB"


def test_the_base_snapshot_is_accepted_and_exercised() -> None:
    """The structured examples start from a map the checks accept; the
    verifying one holds every part of the recognition state."""
    assert fuzz.check_snapshot(fuzz.base("snapshot")) == "accepted"
    assert fuzz.check_reference(fuzz.base("reference")) == "accepted"
    assert fuzz.check_snapshot(fuzz.base("verifying")) == "accepted"
    rec = _recognition_of(fuzz.base("verifying"))
    assert rec["anchor"] is not None and rec["track"] and rec["keyframes"]["receptor"]["shape"][0]


def _recognition_of(snapshot: bytes) -> dict[str, Any]:
    body = msgpack.unpackb(msgpack.unpackb(snapshot, raw=False)["body"], raw=False)
    return dict(body["recognition"])


def test_a_descriptor_that_overflows_float32_is_refused() -> None:
    """Found by the fuzzer (snapshot_recognition): a keyframe descriptor
    finite as float64 (1e300) was accepted, stored as float32 inf, and the
    restored map then refused its own snapshot."""
    rec = _recognition_of(fuzz.base("verifying"))
    kf = dict(rec["keyframes"])
    desc = np.frombuffer(kf["desc"]["data"], dtype=kf["desc"]["dtype"]).astype(np.float64)
    desc = desc.reshape(kf["desc"]["shape"]).copy()
    desc[0, 0] = 1e300
    kf["desc"] = {"dtype": "<f8", "shape": list(desc.shape), "data": desc.tobytes()}
    with pytest.raises(CorruptSnapshotError, match="finite"):
        Learner.from_bytes(
            fuzz.resign(fuzz.base("verifying"), recognition={**rec, "keyframes": kf})
        )


@pytest.mark.parametrize("beams", [float("inf"), 2**40, 90, "x", None])
def test_a_keyframe_width_other_than_its_scans_is_refused(beams: object) -> None:
    """Found by the fuzzer (snapshot_recognition): ``beams`` = inf raised
    OverflowError; a huge count must not size an allocation either."""
    rec = _recognition_of(fuzz.base("verifying"))
    with pytest.raises(CorruptSnapshotError, match="keyframe width"):
        Learner.from_bytes(fuzz.resign(fuzz.base("verifying"), recognition={**rec, "beams": beams}))


def test_pickle_handed_to_the_reference_restore_does_not_run(tmp_path) -> None:
    """Issue 15's second hole, at the restore function: a payload whose
    unpickling would create a file is refused with a typed error, unread."""
    marker = tmp_path / "ran"
    with pytest.raises(SnapshotError):
        ReferenceLearner.from_bytes(fuzz.pickle_payload(str(marker)))
    assert not marker.exists()


@pytest.mark.parametrize(
    "edit",
    [
        {"remote_index": []},  # a list where a map goes
        {"sample_dim": 2**40},
        {"clusterer_dim": 3},  # out of step with the samples
        {"last_time": float("nan")},
        {"samples": -1},
    ],
)
def test_hostile_body_scalars_are_refused(edit: dict[str, object]) -> None:
    with pytest.raises(CorruptSnapshotError, match="field"):
        Learner.from_bytes(fuzz.resign(fuzz.base("snapshot"), **edit))


@pytest.mark.parametrize("members", [2**31 - 1, 2**31, 2**32])
def test_a_class_block_count_past_its_receptors_does_not_allocate(members: int) -> None:
    """Found by the fuzzer (fourteenth session): ``gs[G_MEMBERS]`` at 2**31
    sized the restored class blocks by it, 32 GB, a MemoryError. Refused by
    name now, without allocating."""
    from dtem.core import graph as g

    gs = fuzz.snapshot_array(fuzz.base("snapshot"), "gs").astype(np.int64)
    gs[g.G_MEMBERS] = members
    tracemalloc.start()
    try:
        with pytest.raises(CorruptSnapshotError, match=r"gs\[G_MEMBERS\]"):
            Learner.from_bytes(fuzz.resign(fuzz.base("snapshot"), {"gs": gs}))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20, f"peak {peak / 2**20:.0f} MB"


@pytest.mark.parametrize("seq", [2**31 - 2, 2**31 - 1])
def test_a_sequence_count_past_its_receptors_is_refused(seq: int) -> None:
    """Found by the fuzzer (fourteenth session): ``gs[G_SEQ]`` just below 2**31
    was accepted, the next run's new sequence went past int32, and the learner
    wrote a map it then refused (``ri`` out of range). A sequence begins with
    a receptor, so more sequences than local receptors are refused by name."""
    from dtem.core import graph as g

    gs = fuzz.snapshot_array(fuzz.base("snapshot"), "gs").astype(np.int64)
    assert 0 < gs[g.G_SEQ] <= gs[g.G_NLOCAL]  # the base map, as the learner wrote it
    gs[g.G_SEQ] = seq
    with pytest.raises(CorruptSnapshotError, match=r"gs\[G_SEQ\]"):
        Learner.from_bytes(fuzz.resign(fuzz.base("snapshot"), {"gs": gs}))


@given(st.integers(0, 2**31), st.sampled_from(["gs", "ri", "ei", "clu_nbr_id"]))
@settings(max_examples=30, deadline=None, database=None)
def test_any_int_in_an_index_array_gives_a_typed_error_or_a_map(value: int, name: str) -> None:
    a = fuzz.snapshot_array(fuzz.base("snapshot"), name).astype(np.int64)
    a.reshape(-1)[value % a.size] = value
    fuzz.check_snapshot(fuzz.resign(fuzz.base("snapshot"), {name: a}))


@pytest.mark.parametrize("dtype", [[], {}, [1, 2]])
def test_sample_whose_dtype_is_a_list_is_rejected(dtype: object) -> None:
    """Found by the fuzzer: a plain sample whose array dtype was a msgpack
    list or map raised TypeError (unhashable) in the fast path of
    decode_input, an untyped error out of the node's input callback."""
    raw = msgpack.unpackb(fuzz._messages()["sample"], raw=False)
    raw["x"]["dtype"] = dtype
    with pytest.raises(InputError):
        w.decode_input(msgpack.packb(raw), (w.Sample,))


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("graph", "act"), [-2]),  # a negative index would wrap around to another receptor
        (("graph", "L"), 10**6),
        (("graph", "bundle"), "local"),  # a local receptor where a mirror goes
        (("edges",), [[0, 0, 1.0, 1.0, 0.5, 0.5, 1.0]]),  # an edge into its own source
        (("clusterer", "links"), [[0, 0, 1.0]]),
        (("learner", "remote_index"), {"b": 5}),
        (("receptors",), "not a list"),
    ],
)
def test_hostile_reference_fields_are_refused(path: tuple[str, ...], value: object) -> None:
    doc = msgpack.unpackb(fuzz.base("reference"), raw=False)
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value == "local":
        value = [[next(i for i, r in enumerate(doc["receptors"]) if r[5] == -1)]]
    node[path[-1]] = value
    with pytest.raises(CorruptSnapshotError, match=r"field|damaged"):
        ReferenceLearner.from_bytes(msgpack.packb(doc))


@pytest.mark.parametrize("eps", [2.0**56, pytest.param(7.2e16, marks=pytest.mark.slow), 1e300])
def test_a_huge_eps_makes_a_learner(eps: float) -> None:
    """Found by the fuzzer in a --params file: eps above 2**56 made the skip
    exponent negative and the learner's constructor raised ValueError (math
    domain error, from P_LATE's square root) instead of mapping."""
    from dtem.core import Params

    lrn = Learner(Params(eps=eps), modality="a")
    ups = lrn.feed_events([1.0, 2.0, 3.0], [0, 1, 0], [0.9, 0.9, 0.9])
    assert len(ups) == 3


def test_params_that_are_not_finite_are_refused(tmp_path) -> None:
    """Found by the fuzzer (a bit flip in a snapshot's header): sigma_0 = inf
    was accepted and made a learner whose edges were inf from the first."""
    from dtem.core import Params, ParamsError

    path = tmp_path / "p.json"
    for text in ('{"sigma_0": Infinity}', '{"c_a": NaN}', '{"max_delay": -Infinity}'):
        path.write_text(text, encoding="utf-8")
        with pytest.raises(ParamsError):
            Params.from_file(path)


def test_a_map_that_overflowed_to_inf_still_restores() -> None:
    """A map the learner writes must restore: finite but extreme parameters
    overflow edge floats to inf (sigma_0 = 1e308 times a delay), and the
    snapshot checks, which hold no float to a range but poses and the
    continuity, read it back."""
    from dtem.core import Params
    from dtem.core import graph as g

    lrn = Learner(Params(sigma_0=1e308), modality="a")
    lrn.feed_events(np.arange(1.0, 41.0) * 3.0, np.arange(40) % 7, np.full(40, 0.9))
    assert np.isinf(lrn._g.ef[g.EF_SIGMA, : int(lrn._g.gs[g.G_HWM])]).any()
    data = lrn.to_bytes()
    assert Learner.from_bytes(data).to_bytes() == data


def test_reference_weights_outside_0_1_are_refused() -> None:
    """Found by the fuzzer: a bit flip gave an edge λ = 9e307; accepted, the
    map diverged to NaN. ω and λ stay in [0, 1] under the procedure."""
    doc = msgpack.unpackb(fuzz.base("reference"), raw=False)
    doc["edges"][0][5] = 8.98846567431158e307
    with pytest.raises(CorruptSnapshotError, match="edges"):
        ReferenceLearner.from_bytes(msgpack.packb(doc))


def test_nan_in_the_smoothing_window_is_refused() -> None:
    """Found by the fuzzer once the checks let floats be: a NaN in the
    window made the next smoothed vector NaN, no centre was nearest, and the
    clustering kernel linked centre -1 (a write through a negative index)."""
    window = fuzz.snapshot_array(fuzz.base("snapshot"), "pre_window")
    window[1, 0] = np.nan
    with pytest.raises(CorruptSnapshotError, match="pre_window"):
        Learner.from_bytes(fuzz.resign(fuzz.base("snapshot"), {"pre_window": window}))


@pytest.mark.parametrize(("scale", "big"), [(1e-300, 1e300), (1.0, 1e200), (1.0, 4.1e154)])
def test_a_sample_that_overflows_the_clustering_is_refused(scale: float, big: float) -> None:
    """Found by the fuzzer (a window value of 4e154 in a snapshot): a finite
    value whose square overflows made every distance inf, no centre nearest,
    and the clustering kernel linked centre -1. A sample whose scaled values
    pass MAX_VALUE (or overflow to inf over a tiny scale) is refused, the
    learner unchanged."""
    from dtem.core import InvalidSampleError, Params

    lrn = Learner(Params(default_modality={"preprocess": {"scale": scale}}), modality="a")
    lrn.feed_sample(0.0, [1e-300, 2e-300])
    before = lrn.to_bytes()
    with pytest.raises(InvalidSampleError, match="overflows"):
        lrn.feed_sample(1.0, [big, 2.0])
    assert lrn.to_bytes() == before


def test_reference_anticipation_set_in_part_is_refused() -> None:
    """Found by the fuzzer: a reference snapshot whose next_expect was None
    while next_t was set was accepted, and the next anticipation failed the
    reference's own assert."""
    doc = msgpack.unpackb(fuzz.base("reference"), raw=False)
    assert doc["graph"]["next_t"] is not None
    doc["graph"]["next_expect"] = None
    with pytest.raises(CorruptSnapshotError, match="next_t"):
        ReferenceLearner.from_bytes(msgpack.packb(doc))


def test_an_event_count_past_2_31_restores() -> None:
    """Found by the fuzzer: the event counter G_N (a node may run for months)
    is copied into receptors as RF_N, a float the snapshot stores in ri; the
    int32 bound of ri's index rows refused it once past 2**31."""
    from dtem.core import graph as g

    lrn = Learner(modality="a")
    lrn._g.gs[g.G_N] = 2**31 + 5  # as after 2**31 events
    lrn.feed_events([1.0, 2.0, 3.0], [0, 1, 0], [0.9, 0.9, 0.9])
    assert lrn._g.rf[g.RF_N, : lrn._g.n_receptors].max() > 2**31
    data = lrn.to_bytes()
    assert Learner.from_bytes(data).to_bytes() == data


def test_a_sample_count_at_the_bound_restores_and_past_it_is_refused() -> None:
    """Found by the fuzzer: a hostile snapshot's sample count at 2**63 - 1
    was accepted, counted on past what an int64 holds, and the map it wrote
    was refused. Counters are read up to 2**62, room to count on forever."""
    data = fuzz.resign(fuzz.base("snapshot"), samples=2**62)
    assert Learner.from_bytes(data).samples == 2**62
    with pytest.raises(CorruptSnapshotError, match="field samples"):
        Learner.from_bytes(fuzz.resign(fuzz.base("snapshot"), samples=2**63 - 1))


@pytest.mark.parametrize("sigma", [0.0, -0.0, 1e-200])
def test_a_reference_edge_whose_2_sigma_squared_is_0_is_refused(sigma: float) -> None:
    """Found by the fuzzer: a reference edge with σ = 0 (or so small that 2σ²
    underflows to 0) was accepted and the next event raised
    ZeroDivisionError in the edge's activity."""
    doc = msgpack.unpackb(fuzz.base("reference"), raw=False)
    doc["edges"][0][3] = sigma
    with pytest.raises(CorruptSnapshotError, match="sigma"):
        ReferenceLearner.from_bytes(msgpack.packb(doc))
