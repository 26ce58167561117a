"""msgpack in and out: :func:`encode` / :func:`pack` for what a node sends,
:func:`decode` / :func:`decode_input` for what it receives (every malformed
payload raises a :mod:`.errors` exception with its reason)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple, TypeVar

import msgpack
import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from dtem.core.errors import InputError
from dtem.core.types import Pose, RemoteHypothesis

from .errors import (
    DecodeError,
    MessageError,
    PayloadTooLargeError,
    SchemaVersionError,
    WrongTypeError,
)
from .fields import check_label
from .messages import (
    MAX_PAYLOAD,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ActivityList,
    HypothesisEntry,
    Message,
    Sample,
)

__all__ = [
    "RemoteList",
    "SampleRow",
    "decode",
    "decode_input",
    "decode_list",
    "encode",
    "pack",
    "peek_seq",
    "plain_list",
    "plain_sample",
    "remote_list",
]

M = TypeVar("M", bound=Message)


def encode(msg: Message) -> bytes:
    """The msgpack bytes of ``msg``."""
    return bytes(msgpack.packb(msg.model_dump(), use_bin_type=True))


def pack(cls: type[Message], fields: Mapping[str, Any]) -> bytes:
    """The bytes :func:`encode` gives for ``cls(**fields)``, without building and
    validating the model: for a node's own outputs on its hot path. ``fields``
    holds every field of ``cls`` but ``v`` and ``type``, in declaration order, as
    plain Python values (nested models as such maps); tests/test_schemas.py checks
    the bytes against :func:`encode`."""
    return bytes(
        msgpack.packb({"v": SCHEMA_VERSION, "type": cls.TYPE, **fields}, use_bin_type=True)
    )


_SAMPLE_KEYS = frozenset({"v", "type", "t", "x", "pose", "seq", "sync"})
_ARRAY_KEYS = {"dtype", "shape", "data"}
_FLOAT_SIZES = {"<f8": 8, "<f4": 4}


class SampleRow(NamedTuple):
    """One validated sample as a plain record: a row of a :class:`Samples` batch
    (validated whole) or a plain :class:`Sample` (:func:`plain_sample`)."""

    t: float
    x: npt.NDArray[Any]
    pose: Pose | None
    seq: int | None
    sync: None = None


def plain_sample(raw: dict[str, Any]) -> SampleRow | None:
    """The sample in ``raw`` (an unpacked ``sample`` message) as a :class:`SampleRow`,
    when it is the plain case a sensor sends every few ms: float time, 1-D float
    array, optional float pose and sequence number, no lock-step counts. Checked
    without pydantic, whose model costs ~9 µs a sample warm and several times
    that in a process that slept between samples, on the path to the activity
    list (docs/performance.md).

    None for anything else, which then goes through full validation and is
    accepted or rejected there with its reason. It never accepts what full
    validation rejects (tests/test_schemas.py compares the two).
    """
    if not raw.keys() <= _SAMPLE_KEYS or raw.get("sync") is not None:
        return None
    t, x, pose, seq = raw.get("t"), raw.get("x"), raw.get("pose"), raw.get("seq")
    if type(t) is not float or not math.isfinite(t):
        return None
    if seq is not None and (type(seq) is not int or seq < 0):
        return None
    if pose is not None:
        if type(pose) is not list or len(pose) != 3 or not all(type(c) is float for c in pose):
            return None
        pose = (pose[0], pose[1], pose[2])
    if type(x) is not dict or x.keys() != _ARRAY_KEYS:
        return None
    dtype, shape, data = x["dtype"], x["shape"], x["data"]
    size = _FLOAT_SIZES.get(dtype) if type(dtype) is str else None  # a list is unhashable
    if (
        size is None
        or type(shape) is not list
        or len(shape) != 1
        or type(shape[0]) is not int
        or shape[0] <= 0
        or type(data) is not bytes
        or len(data) != shape[0] * size
    ):
        return None
    arr = np.frombuffer(data, dtype=x["dtype"])
    if not np.isfinite(arr).all():
        return None
    return SampleRow(t, arr, pose, seq)


_LIST_ORDER = ("v", "type", *(k for k in ActivityList.model_fields if k not in ("v", "type")))
_ENTRY_ORDER = tuple(HypothesisEntry.model_fields)
_MAX_ENTRIES = 256  # ActivityList.hypotheses' max_length


class RemoteList(NamedTuple):
    """A validated activity list as a plain record: what a node fuses from a
    peer's list (its entries as the learner takes them) and the landmark
    labels the entries carry; from :func:`plain_list` or :func:`remote_list`."""

    modality: str
    zid: str
    seq: int
    t: float
    receptors: int
    continuity: float
    hypotheses: tuple[RemoteHypothesis, ...]
    labels: tuple[tuple[int, str], ...] = ()
    """``(receptor id, label)`` of the entries that carry a ``label``."""


def remote_list(msg: ActivityList) -> RemoteList:
    """``msg`` as a :class:`RemoteList`."""
    return RemoteList(
        msg.modality,
        msg.zid,
        msg.seq,
        msg.t,
        msg.receptors,
        msg.continuity,
        tuple(RemoteHypothesis(h.id, h.seq_id, h.activity, h.sensors) for h in msg.hypotheses),
        tuple((h.id, h.label) for h in msg.hypotheses if h.label is not None),
    )


def _pose_or_none(p: object) -> bool:
    # a pose may hold NaN (Pose's floats allow it); msgpack gives a list
    return p is None or (type(p) is list and len(p) == 3 and all(type(c) is float for c in p))


def _label_or_none(label: object) -> bool:
    if label is None:
        return True
    if type(label) is not str:
        return False
    try:
        check_label(label)
    except InputError:
        return False
    return True


def plain_list(raw: dict[str, Any]) -> RemoteList | None:
    """The list in ``raw`` (an unpacked ``activity`` message) as a
    :class:`RemoteList`, when it is the plain case a node sends (:func:`pack`:
    every field present, in declaration order, each of exactly its type).
    Checked without pydantic, which costs ~7 µs a list, and a node takes one
    per event of each peer (some 5 000/s at 10 000 samples/s a node).

    None for anything else, which then goes through full validation and is
    accepted or rejected there with its reason (an entry naming a receptor
    past ``receptors`` too: ``unknown_receptor``). It never accepts what full
    validation rejects (tests/test_schemas.py and tests/test_fuzz.py compare
    the two).
    """
    if tuple(raw) != _LIST_ORDER:
        return None
    v, kind, mod, zid, seq, t, receptors, continuity, entries = raw.values()
    if (
        type(v) is not int
        or v != SCHEMA_VERSION
        or kind != ActivityList.TYPE
        or type(mod) is not str
        or not mod
        or type(zid) is not str
        or type(seq) is not int
        or seq < 0
        or type(t) is not float
        or not math.isfinite(t)
        or type(receptors) is not int
        or receptors < 0
        or type(continuity) is not float
        or not math.isfinite(continuity)
        or type(entries) is not list
        or len(entries) > _MAX_ENTRIES
    ):
        return None
    hyps: list[RemoteHypothesis] = []
    labels: list[tuple[int, str]] = []
    for e in entries:
        if type(e) is not dict or tuple(e) != _ENTRY_ORDER:
            return None
        rid, seq_id, act, conf, verified, offset, sensors, pose, label, landmark, weight = (
            e.values()
        )
        if (
            type(rid) is not int
            or not 0 <= rid < receptors
            or type(seq_id) is not int
            or seq_id < 0
            or type(act) is not float
            or not math.isfinite(act)
            or (conf is not None and (type(conf) is not float or not 0.0 <= conf <= 1.0))
            or type(verified) is not bool
            or type(sensors) is not int
            or sensors < 1
            or (weight is not None and (type(weight) is not float or not math.isfinite(weight)))
            or not _pose_or_none(offset)
            or not _pose_or_none(pose)
            or not _label_or_none(label)
            or not _label_or_none(landmark)
        ):
            return None
        hyps.append(RemoteHypothesis(rid, seq_id, act, sensors))
        if label is not None:
            labels.append((rid, label))
    return RemoteList(mod, zid, seq, t, receptors, continuity, tuple(hyps), tuple(labels))


def _unpack(
    payload: bytes | bytearray | memoryview,
    expect: tuple[type[M], ...] | None,
    max_size: int | None,
) -> tuple[type[Message], dict[str, Any]]:
    """Size, msgpack, schema version and type checks: the message's class and map."""
    if max_size is not None and len(payload) > max_size:
        raise PayloadTooLargeError(f"payload of {len(payload)} bytes exceeds {max_size}")
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise DecodeError(f"not msgpack: {exc}") from None
    if not isinstance(raw, dict):
        raise DecodeError(f"a message is a msgpack map, got {type(raw).__name__}")
    v = raw.get("v")
    if v != SCHEMA_VERSION:
        raise SchemaVersionError(f"schema version {v!r}, this build reads {SCHEMA_VERSION}")
    cls = MESSAGE_TYPES.get(str(raw.get("type")))
    if cls is None or (expect is not None and cls not in expect):
        allowed = [m.TYPE for m in expect] if expect else sorted(MESSAGE_TYPES)
        raise WrongTypeError(f"message type {raw.get('type')!r}, expected one of {allowed}")
    return cls, raw


def _validate(cls: type[Message], raw: dict[str, Any]) -> Message:
    try:
        return cls.model_validate(raw)
    except ValidationError as exc:
        # errors raised by our own validators keep their type and reason
        for err in exc.errors():
            inner = (err.get("ctx") or {}).get("error")
            if isinstance(inner, InputError):
                raise inner from None
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise MessageError(f"{cls.TYPE}: {where}: {first['msg']}") from None


def decode(
    payload: bytes | bytearray | memoryview,
    expect: tuple[type[M], ...] | None = None,
    *,
    max_size: int | None = MAX_PAYLOAD,
) -> M:
    """Validate ``payload`` into a message of one of the ``expect`` types.

    Raises an :class:`~dtem.core.errors.InputError` subclass (see the module
    docstring) whose ``reason`` names what was wrong.
    """
    cls, raw = _unpack(payload, expect, max_size)
    return _validate(cls, raw)  # type: ignore[return-value]


def decode_input(
    payload: bytes | bytearray | memoryview,
    expect: tuple[type[M], ...] | None = None,
    *,
    max_size: int | None = MAX_PAYLOAD,
) -> M | SampleRow:
    """:func:`decode`, except that a plain sample (:func:`plain_sample`) comes
    back as a :class:`SampleRow`: what a node does with every sample it learns."""
    cls, raw = _unpack(payload, expect, max_size)
    if cls is Sample:
        row = plain_sample(raw)
        if row is not None:
            return row
    return _validate(cls, raw)  # type: ignore[return-value]


def decode_list(
    payload: bytes | bytearray | memoryview, *, max_size: int | None = MAX_PAYLOAD
) -> RemoteList:
    """An ``activity`` message as a :class:`RemoteList`: :func:`plain_list` when
    it is the plain case, else :func:`decode` (and its errors). What a node
    does with every list of its peers."""
    cls, raw = _unpack(payload, (ActivityList,), max_size)
    lst = plain_list(raw)
    if lst is not None:
        return lst
    return remote_list(_validate(cls, raw))  # type: ignore[arg-type]


def peek_seq(
    payload: bytes | bytearray | memoryview, max_size: int | None = MAX_PAYLOAD
) -> tuple[int, int] | None:
    """``(seq, rows)`` of a ``sample`` (one row) or ``samples`` message that
    carries a sequence number, without validating it: what a node's input
    callback counts arrivals and gaps by. None for anything else (no ``seq``,
    another type, too large, not msgpack): :func:`decode_input` judges those.
    A ``samples`` message's rows are the length of its ``t`` array."""
    if max_size is not None and len(payload) > max_size:
        return None
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:  # msgpack raises several unrelated types
        return None
    if type(raw) is not dict:
        return None
    seq, kind = raw.get("seq"), raw.get("type")
    if type(seq) is not int or seq < 0:
        return None
    if kind == "sample":
        return seq, 1
    t = raw.get("t")
    shape = t.get("shape") if kind == "samples" and type(t) is dict else None
    if type(shape) is list and len(shape) == 1 and type(shape[0]) is int and shape[0] > 0:
        return seq, shape[0]
    return None
