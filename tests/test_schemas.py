"""Wire models: round trips, rejection reasons, JSON Schema drift."""

from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
import pytest

from dtem import wire as w
from dtem.core.errors import InputError, InvalidSampleError

ROOT = Path(__file__).resolve().parents[1]


def test_json_schemas_match_the_models():
    drift = w.check_json_schemas(ROOT / "schemas")
    assert not drift, f"regenerate with `dtem schemas --out schemas`: {drift}"
    assert (ROOT / "schemas" / "README.md").is_file()


def test_embedded_peer_config_is_router_config_peer():
    from dtem.mesh.session import EMBEDDED_PEER_JSON5

    text = (ROOT / "router_config" / "peer.json5").read_text(encoding="utf-8")
    assert text == EMBEDDED_PEER_JSON5


@pytest.mark.parametrize("dtype", ["<f4", "<f8", "<i4", "|u1"])
def test_sample_round_trip_keeps_dtype_shape_and_values(dtype):
    x = (np.arange(90) % 7).astype(dtype)
    s = w.Sample(t=1.5, x=x, pose=(1.0, 2.0, 0.5), seq=3, sync={"a": 2})
    back = w.decode(w.encode(s), (w.Sample,))
    assert back.x.dtype == np.dtype(dtype) and back.x.shape == (90,)
    np.testing.assert_array_equal(back.x, x)
    assert (back.t, back.pose, back.seq, back.sync) == (1.5, (1.0, 2.0, 0.5), 3, {"a": 2})


def test_array_layout_is_dtype_shape_bin():
    raw = msgpack.unpackb(w.encode(w.Sample(t=0.0, x=np.ones(4, np.float32))))
    assert raw["v"] == w.SCHEMA_VERSION and raw["type"] == "sample"
    assert raw["x"] == {"dtype": "<f4", "shape": [4], "data": np.ones(4, np.float32).tobytes()}


def test_hand_built_sample_from_another_language():
    payload = msgpack.packb(
        {
            "v": 1,
            "type": "sample",
            "t": 2.0,
            "x": {"dtype": "<f8", "shape": [3], "data": np.array([1.0, 2, 3]).tobytes()},
        },
        use_bin_type=True,
    )
    assert w.decode(payload, (w.Sample,)).x.tolist() == [1.0, 2.0, 3.0]


def test_every_message_round_trips():
    msgs = [
        w.Event(t=1.0, cls=3, similarity=0.5, modality="a", n=1, created=2, continuity=0.1),
        w.Landmark(t=1.0, label="door"),
        w.ActivityList(
            modality="a",
            seq=0,
            t=1.0,
            receptors=2,
            hypotheses=[w.HypothesisEntry(id=1, seq_id=0, activity=0.7)],
        ),
        w.Prediction(modality="a", t=1.0, id=1, seq_id=0, cls=2, activity=0.3, kept=True),
        w.Progress(modality="a", zid="z", samples=3, lists=1, peers=["b"]),
        w.MapSummary(modality="a", t=None, stats={"receptors": 1}),
        w.Snapshot(
            header=w.SnapshotHeader(
                mesh="m", modality="a", t=1.0, created=2.0, params={}, counts={}
            ),
            learner=b"\x00\x01",
        ),
    ]
    for m in msgs:
        assert w.decode(w.encode(m), max_size=None) == m


def _raw(**kw):
    base = {
        "v": 1,
        "type": "sample",
        "t": 1.0,
        "x": {"dtype": "<f4", "shape": [2], "data": bytes(8)},
    }
    base.update(kw)
    return msgpack.packb(base, use_bin_type=True)


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xc1", "decode_error"),
        (msgpack.packb([1, 2]), "decode_error"),
        (_raw(v=2), "schema_version"),
        (_raw(type="nope"), "wrong_type"),
        (_raw(type="landmark"), "wrong_type"),
        (_raw(t="soon"), "invalid_message"),
        (_raw(extra=1), "invalid_message"),
        (_raw(x={"dtype": "<f4", "shape": [3], "data": bytes(8)}), "invalid_message"),
        (_raw(x={"dtype": ">f4", "shape": [2], "data": bytes(8)}), "invalid_message"),
        (_raw(x={"dtype": "<f4", "shape": [2, 1], "data": bytes(8)}), "invalid_sample"),
        (
            _raw(
                x={
                    "dtype": "<f4",
                    "shape": [2],
                    "data": np.array([1, np.nan], np.float32).tobytes(),
                }
            ),
            "invalid_sample",
        ),
        (b"\x00" * (w.MAX_PAYLOAD + 1), "too_large"),
    ],
)
def test_bad_payloads_raise_with_their_reason(payload, reason):
    with pytest.raises(InputError) as info:
        w.decode(payload, (w.Sample, w.Event))
    assert info.value.reason == reason


def test_activity_list_naming_an_unknown_receptor():
    raw = msgpack.packb(
        {
            "v": 1,
            "type": "activity",
            "modality": "b",
            "seq": 0,
            "t": 1.0,
            "receptors": 2,
            "hypotheses": [{"id": 2, "seq_id": 0, "activity": 0.5}],
        }
    )
    with pytest.raises(w.UnknownReceptorError) as info:
        w.decode(raw, (w.ActivityList,))
    assert info.value.reason == "unknown_receptor"
    with pytest.raises(w.UnknownReceptorError):  # the node's fast path: the same error
        w.decode_list(raw)


def test_samples_batch_round_trip_and_rejections():
    x = np.arange(6 * 4, dtype=np.float32).reshape(6, 4)
    b = w.Samples(t=np.arange(6.0), x=x, pose=np.zeros((6, 3)), seq=7)
    back = w.decode(w.encode(b), (w.Samples,))
    np.testing.assert_array_equal(back.x, x)
    assert back.seq == 7 and back.t.tolist() == list(range(6))
    bad = x.copy()
    bad[2, 1] = np.inf
    with pytest.raises(InvalidSampleError):
        w.decode(w.encode(w.Samples.model_construct(t=np.arange(6.0), x=bad)), (w.Samples,))
    with pytest.raises(InvalidSampleError):
        w.decode(w.encode(w.Samples.model_construct(t=np.arange(5.0), x=x)), (w.Samples,))
    with pytest.raises(w.MessageError):
        w.decode(w.encode(w.Samples.model_construct(t=np.arange(6), x=x)), (w.Samples,))


def test_pack_gives_the_bytes_of_encode():
    """The node packs its own outputs without pydantic: same bytes as encode."""
    from dtem.mesh.node.outputs import pose_tuple as _pose

    h = {
        "id": 3,
        "seq_id": 1,
        "activity": 0.25,
        "confidence": 0.5,
        "verified": True,
        "offset": _pose((0.1, -0.2, 0.05)),
        "sensors": 2,
        "pose": _pose((1.0, 2.0, 0.5)),
        "label": None,
        "landmark": "door",
        "landmark_weight": 0.5,
    }
    lst = {
        "modality": "a",
        "zid": "z",
        "seq": 4,
        "t": 1.5,
        "receptors": 9,
        "continuity": 0.1,
        "hypotheses": [h],
    }
    ev = {
        "t": 1.5,
        "cls": 2,
        "similarity": 0.75,
        "pose": None,
        "sync": None,
        "modality": "a",
        "n": 7,
        "created": None,
        "continuity": 0.1,
    }
    assert w.pack(w.ActivityList, lst) == w.encode(w.ActivityList(**lst))
    assert w.pack(w.Event, ev) == w.encode(w.Event(**ev))
    pr = {"modality": "a", "t": 2.0, "id": 1, "seq_id": 0, "cls": 3, "activity": 0.5, "kept": True}
    assert w.pack(w.Prediction, pr) == w.encode(w.Prediction(**pr))


def _sample_variants() -> list[dict[str, object]]:
    """Unpacked sample messages: the plain case and ways of leaving it."""
    x = np.arange(4, dtype="<f8")
    arr = {"dtype": "<f8", "shape": [4], "data": x.tobytes()}
    base: dict[str, object] = {"v": w.SCHEMA_VERSION, "type": "sample", "t": 1.5, "x": arr}
    out = [
        base,
        {**base, "pose": [1.0, 2.0, 0.5], "seq": 7},
        {**base, "pose": [1.0, 2.0, float("nan")]},  # a pose may be NaN (the learner rejects it)
        {**base, "x": {**arr, "dtype": "<f4", "data": x.astype("<f4").tobytes()}},
        {**base, "sync": None},
    ]
    bad_x = np.array([0.0, np.nan, 1.0, 2.0])
    for change in [
        {"t": 2},  # int time: full validation accepts it
        {"t": float("inf")},
        {"t": "1.5"},
        {"seq": -1},
        {"seq": True},
        {"seq": 3.0},
        {"pose": [1, 2, 3]},
        {"pose": [1.0, 2.0]},
        {"pose": (1.0, 2.0, 3.0)},
        {"sync": {"b": 2}},
        {"extra": 1},
        {"x": {**arr, "data": bad_x.tobytes()}},
        {"x": {**arr, "shape": [2, 2]}},
        {"x": {**arr, "shape": [5]}},
        {"x": {**arr, "shape": [0], "data": b""}},
        {"x": {**arr, "dtype": "<i8"}},
        {"x": {**arr, "dtype": ">f8"}},
        {"x": {**arr, "more": 1}},
        {"x": [0.0, 1.0, 2.0, 3.0]},
    ]:
        out.append({**base, **change})
    return out


@pytest.mark.parametrize("raw", _sample_variants())
def test_plain_sample_path_agrees_with_full_validation(raw: dict[str, object]) -> None:
    """The fast path for plain samples accepts only what full validation
    accepts, and builds the same sample; everything else takes the full path."""
    plain = w.plain_sample(raw)
    try:
        full = w.Sample.model_validate(raw)
    except Exception:
        assert plain is None
        return
    if plain is None:
        return  # not the plain case: decoded by full validation
    assert (plain.t, plain.pose, plain.seq, plain.sync) == (full.t, full.pose, full.seq, full.sync)
    assert plain.x.dtype == full.x.dtype and plain.x.shape == full.x.shape
    assert np.array_equal(plain.x, full.x, equal_nan=True)


def test_plain_samples_take_the_fast_path() -> None:
    x = np.linspace(0.0, 1.0, 90)
    for sample in [w.Sample(t=3.0, x=x), w.Sample(t=3.0, x=x, pose=(1.0, 2.0, 3.0), seq=4)]:
        row = w.decode_input(w.encode(sample), (w.Sample, w.Event))
        assert isinstance(row, w.SampleRow)
        assert (row.t, row.pose, row.seq) == (sample.t, sample.pose, sample.seq)
        assert np.array_equal(row.x, x)
    # what is not plain takes full validation, and its errors
    synced = w.Sample(t=3.0, x=x, sync={"b": 1})
    assert isinstance(w.decode_input(w.encode(synced), (w.Sample,)), w.Sample)
    nan = msgpack.unpackb(w.encode(w.Sample(t=3.0, x=x)))
    nan["x"]["data"] = np.full(90, np.nan).tobytes()
    with pytest.raises(InvalidSampleError):
        w.decode_input(msgpack.packb(nan), (w.Sample,))


def _list_variants() -> list[dict[str, object]]:
    """Unpacked activity lists: the plain case, as a node packs it, and ways of leaving it."""
    entry: dict[str, object] = {
        "id": 3, "seq_id": 1, "activity": 0.25, "confidence": 0.5, "verified": False,
        "offset": None, "sensors": 2, "pose": [1.0, 2.0, 0.5], "label": None,
        "landmark": None, "landmark_weight": None,
    }  # fmt: skip
    base: dict[str, object] = {
        "v": w.SCHEMA_VERSION, "type": "activity", "modality": "b", "zid": "zb", "seq": 4,
        "t": 1.5, "receptors": 9, "continuity": 0.1, "hypotheses": [entry, {**entry, "id": 8}],
    }  # fmt: skip
    short = {"id": 1, "seq_id": 0, "activity": 0.5}  # an older sender's entry: the defaults
    out = [
        base,
        {**base, "hypotheses": []},
        {k: v for k, v in base.items() if k not in ("zid", "continuity")},
        {**base, "hypotheses": [short]},
        {**base, "hypotheses": [{**entry, "pose": [1.0, float("nan"), 0.0]}]},
    ]
    for change in [
        {"modality": ""},
        {"modality": 3},
        {"zid": None},
        {"seq": -1},
        {"seq": True},
        {"seq": 4.0},
        {"t": 2},  # int time: full validation accepts it
        {"t": float("nan")},
        {"t": "1.5"},
        {"receptors": -1},
        {"receptors": 8},  # entry 8 names an unknown receptor
        {"continuity": float("inf")},
        {"continuity": 1},
        {"hypotheses": None},
        {"hypotheses": [short] * 257},
        {"extra": 1},
    ]:
        out.append({**base, **change})
    for change in [
        {"id": -1},
        {"id": 9},
        {"id": 2.0},
        {"id": False},
        {"seq_id": -2},
        {"activity": 1},
        {"activity": float("inf")},
        {"confidence": 1.5},
        {"confidence": -0.1},
        {"confidence": float("nan")},
        {"confidence": 1},
        {"verified": 1},
        {"verified": "yes"},
        {"offset": [0.1, 0.2]},
        {"offset": [0, 0, 0]},
        {"pose": "here"},
        {"sensors": 0},
        {"sensors": 2.0},
        {"label": "door"},
        {"label": ""},
        {"label": "a\nb"},
        {"label": "x" * 300},
        {"label": 5},
        {"landmark": "hall"},
        {"landmark": "\t"},
        {"landmark_weight": 0.5},
        {"landmark_weight": float("nan")},
        {"landmark_weight": 1},
        {"more": 1},
    ]:
        out.append({**base, "hypotheses": [{**entry, **change}]})
    out.append({**base, "hypotheses": [{k: v for k, v in entry.items() if k != "activity"}]})
    out.append({**base, "hypotheses": [[3, 1, 0.25]]})
    return out


@pytest.mark.parametrize("raw", _list_variants())
def test_plain_list_path_agrees_with_full_validation(raw: dict[str, object]) -> None:
    """The fast path for activity lists accepts only what full validation
    accepts, and gives the same record; everything else takes the full path."""
    from dtem.tools.dev.fuzz import plain_list_agrees

    plain_list_agrees(raw)


def test_plain_lists_take_the_fast_path_and_others_full_validation() -> None:
    h = w.HypothesisEntry(id=2, seq_id=0, activity=0.5, label="door", pose=(1.0, 2.0, 3.0))
    lst = w.ActivityList(modality="b", zid="zb", seq=3, t=2.0, receptors=4, hypotheses=[h])
    raw = msgpack.unpackb(w.encode(lst))
    assert w.plain_list(raw) is not None
    got = w.decode_list(w.encode(lst))
    assert got == w.remote_list(lst)
    assert got.labels == ((2, "door"),) and got.hypotheses == ((2, 0, 0.5, 1),)
    raw["t"] = 2  # not plain: full validation, the same record
    assert w.plain_list(raw) is None
    assert w.decode_list(msgpack.packb(raw)) == w.remote_list(lst)
    raw["hypotheses"][0]["label"] = "a\x1b[2J"
    with pytest.raises(w.InvalidLabelError):
        w.decode_list(msgpack.packb(raw))
    with pytest.raises(w.WrongTypeError):
        w.decode_list(w.encode(w.Event(t=1.0, cls=0, similarity=0.5)))


def test_one_snapshot_format_name_and_old_headers_still_read():
    """The wire's snapshot header and the learner's bytes name one format; a
    header stored under the former wire name ("dtem-map") still decodes."""
    from dtem.core.snapshot import FORMAT

    header = {"mesh": "m", "modality": "a", "t": None, "created": 1.0, "params": {}, "counts": {}}
    assert w.SnapshotHeader(**header).format == FORMAT == "dtem.map"
    raw = {"v": w.SCHEMA_VERSION, "type": "snapshot", "learner": b"x"}
    old = msgpack.packb({**raw, "header": {**header, "format": "dtem-map"}}, use_bin_type=True)
    assert w.decode(old, (w.Snapshot,)).header.format == FORMAT
    bad = msgpack.packb({**raw, "header": {**header, "format": "other"}}, use_bin_type=True)
    with pytest.raises(w.MessageError):
        w.decode(bad, (w.Snapshot,))
