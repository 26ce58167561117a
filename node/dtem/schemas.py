"""Wire messages of the mesh: pydantic models, msgpack codec, JSON Schemas.

Every message is one msgpack map with a schema version ``v`` and a ``type``
tag (``"sample"``, ``"activity"``, ...). Numpy arrays travel as a map
``{"dtype": "<f4", "shape": [90], "data": <bin>}`` (C order, little-endian
dtype strings), so a publisher in any language can build them by hand; see
``schemas/README.md``. :func:`encode` and :func:`decode` are the only ways in
and out: :func:`decode` turns every malformed payload into an
:class:`~dtem.core.errors.InputError` subclass whose ``reason`` is what node
status counts.

Errors raised here::

    InputError
    ├── WireError                 the payload is not a message of this schema
    │   ├── PayloadTooLargeError  more bytes than the key accepts ("too_large")
    │   ├── DecodeError           not msgpack / not a map ("decode_error")
    │   ├── SchemaVersionError    ``v`` is not SCHEMA_VERSION ("schema_version")
    │   ├── WrongTypeError        a message type this key does not take ("wrong_type")
    │   └── MessageError          fields fail validation ("invalid_message")
    ├── InvalidSampleError        NaN / inf / non-1-D sample ("invalid_sample")
    ├── InvalidLabelError         an empty, too long or control-character landmark
    │                             label ("invalid_label"); also a ValueError
    └── InvalidRemoteError
        └── UnknownReceptorError  an activity list names an id >= its sender's
                                  receptor count ("unknown_receptor")
"""

from __future__ import annotations

import json
import math
import unicodedata
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, NamedTuple, TypeVar

import msgpack
import numpy as np
import numpy.typing as npt
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    PlainValidator,
    ValidationError,
    WithJsonSchema,
    model_validator,
)

from dtem.core.errors import InputError, InvalidRemoteError, InvalidSampleError

__all__ = [
    "MAX_BATCH",
    "MAX_LABEL_BYTES",
    "MAX_PAYLOAD",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "ActivityList",
    "DecodeError",
    "Event",
    "HypothesisEntry",
    "InvalidLabelError",
    "Landmark",
    "MapSummary",
    "Message",
    "MessageError",
    "PayloadTooLargeError",
    "Prediction",
    "Progress",
    "Sample",
    "SampleRow",
    "Samples",
    "SchemaVersionError",
    "Snapshot",
    "SnapshotHeader",
    "Status",
    "StoreStatus",
    "UnknownReceptorError",
    "WireError",
    "WrongTypeError",
    "check_json_schemas",
    "check_label",
    "decode",
    "decode_input",
    "encode",
    "json_schemas",
    "pack",
    "write_json_schemas",
]

SCHEMA_VERSION = 1
"""Version of every message defined here; bumped on any incompatible change."""

MAX_PAYLOAD = 4 * 1024 * 1024
"""Default upper bound in bytes of one message on an input key (snapshots excepted)."""

_ALLOWED_DTYPES = frozenset({"<f4", "<f8", "<i4", "<i8", "|u1", "<u2", "<i2", "|b1"})


# --------------------------------------------------------------------- errors


class WireError(InputError):
    """The payload is not a valid message of this schema."""

    reason = "invalid_message"


class PayloadTooLargeError(WireError):
    reason = "too_large"


class DecodeError(WireError):
    reason = "decode_error"


class SchemaVersionError(WireError):
    reason = "schema_version"


class WrongTypeError(WireError):
    reason = "wrong_type"


class MessageError(WireError):
    reason = "invalid_message"


class UnknownReceptorError(InvalidRemoteError):
    reason = "unknown_receptor"


class InvalidLabelError(InputError):
    """A landmark label that is empty, longer than :data:`MAX_LABEL_BYTES` in
    UTF-8, or holds control characters."""

    reason = "invalid_label"


# --------------------------------------------------------------------- labels

MAX_LABEL_BYTES = 256
"""Longest landmark label, in bytes of UTF-8."""


def check_label(label: object) -> str:
    """``label`` if it is a valid landmark label, else raise :class:`InvalidLabelError`.

    A label is a non-blank string of at most :data:`MAX_LABEL_BYTES` bytes of
    UTF-8 without control characters (Unicode categories Cc, Zl, Zp: newlines,
    tabs, escapes), so it prints on one line everywhere it is shown.
    """
    if not isinstance(label, str):
        raise InvalidLabelError(f"a landmark label is a string, got {type(label).__name__}")
    if not label.strip():
        raise InvalidLabelError("empty landmark label")
    try:
        size = len(label.encode("utf-8"))
    except UnicodeEncodeError:
        raise InvalidLabelError(f"landmark label {label!r} is not valid Unicode") from None
    if size > MAX_LABEL_BYTES:
        raise InvalidLabelError(
            f"landmark label of {size} bytes (UTF-8); at most {MAX_LABEL_BYTES}"
        )
    for i, c in enumerate(label):
        if unicodedata.category(c) in ("Cc", "Zl", "Zp"):
            raise InvalidLabelError(
                f"landmark label {label!r} holds a control character (U+{ord(c):04X} "
                f"at position {i})"
            )
    return label


# --------------------------------------------------------------------- arrays


def _array_from_wire(value: object) -> npt.NDArray[Any]:
    if isinstance(value, np.ndarray):
        return value
    if not isinstance(value, Mapping):
        raise ValueError("an array is a map {dtype, shape, data}")
    dtype = value.get("dtype")
    shape = value.get("shape")
    data = value.get("data")
    if not isinstance(dtype, str) or dtype not in _ALLOWED_DTYPES:
        raise ValueError(f"array dtype {dtype!r} not one of {sorted(_ALLOWED_DTYPES)}")
    if (
        not isinstance(shape, list | tuple)
        or len(shape) > 4
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
    ):
        raise ValueError(f"array shape {shape!r} is not a list of at most 4 sizes")
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ValueError("array data must be msgpack bin")
    dt = np.dtype(dtype)
    count = math.prod(shape)
    if len(data) != count * dt.itemsize:
        raise ValueError(
            f"array data has {len(data)} bytes, shape {list(shape)} needs {count * dt.itemsize}"
        )
    return np.frombuffer(data, dtype=dt).reshape(tuple(shape))


def _array_to_wire(arr: npt.NDArray[Any]) -> dict[str, Any]:
    a = np.ascontiguousarray(arr)
    dt = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
    return {"dtype": dt.str, "shape": list(a.shape), "data": a.astype(dt, copy=False).tobytes()}


_ARRAY_JSON_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "Array",
    "description": "A numpy array: C-order bytes of `shape` elements of `dtype` "
    "(numpy dtype string, little-endian: <f4, <f8, <i4, <i8, |u1, <u2, <i2, |b1).",
    "properties": {
        "dtype": {"type": "string", "enum": sorted(_ALLOWED_DTYPES)},
        "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}, "maxItems": 4},
        "data": {"type": "string", "format": "binary", "description": "msgpack bin"},
    },
    "required": ["dtype", "shape", "data"],
    "additionalProperties": False,
}

NDArray = Annotated[
    npt.NDArray[Any],
    PlainValidator(_array_from_wire),
    PlainSerializer(_array_to_wire, return_type=dict),
    WithJsonSchema(_ARRAY_JSON_SCHEMA),
]
"""A numpy array field: a numpy array in Python, ``{dtype, shape, data}`` on the wire."""

Pose = tuple[float, float, float]
Label = Annotated[
    str,
    Field(
        description="a landmark label: non-blank, at most 256 bytes of UTF-8, "
        "no control characters",
        # checked (in bytes) by check_label, so every bad label is "invalid_label"
        json_schema_extra={"minLength": 1, "maxLength": MAX_LABEL_BYTES},
    ),
    AfterValidator(check_label),
]
Time = Annotated[float, Field(allow_inf_nan=False, description="seconds, the stream's clock")]


# --------------------------------------------------------------------- messages


class Message(BaseModel):
    """Base of every wire message."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    TYPE: ClassVar[str] = ""
    v: int = Field(default=SCHEMA_VERSION, description="schema version")


class Sample(Message):
    """One raw sample into a node (``dtem/<m>/<mod>/samples``)."""

    TYPE: ClassVar[str] = "sample"
    type: Literal["sample"] = "sample"
    t: Time
    x: NDArray = Field(description="the raw sample, 1-D (e.g. the ranges of a scan)")
    pose: Pose | None = Field(default=None, description="ground-truth (x, y, θ), evaluation only")
    seq: int | None = Field(default=None, ge=0, description="index of the sample in its stream")
    sync: dict[str, int] | None = Field(
        default=None,
        description="lock-step feeding: before this sample, apply this many activity lists "
        "of each named modality (counted from the first list its node published)",
    )

    @model_validator(mode="after")
    def _finite(self) -> Sample:
        if self.x.ndim != 1 or self.x.size == 0:
            raise InvalidSampleError(f"sample at t={self.t} must be 1-D, got {self.x.shape}")
        if self.x.dtype.kind not in "fiub":
            raise InvalidSampleError(f"sample dtype {self.x.dtype} is not numeric")
        if self.x.dtype.kind == "f" and not bool(np.isfinite(self.x).all()):
            raise InvalidSampleError(f"sample at t={self.t} holds NaN or inf")
        return self


MAX_BATCH = 4096
"""Most samples one :class:`Samples` message may carry."""


class Samples(Message):
    """Consecutive samples of one stream in one message (``dtem/<m>/<mod>/samples``).

    Row ``i`` is the sample ``Sample(t=t[i], x=x[i], pose=pose[i], seq=seq + i)``.
    A feeder that publishes as fast as the mesh takes samples batches them, so
    the per-message costs (Zenoh, the hand-over to the learner thread,
    decoding) are paid once per batch. A node checks the rows one by one like
    single samples (time order); a batch holding a NaN, inf or a row of the
    wrong shape is rejected whole. Lock-step feeding (``sync``) sends single
    :class:`Sample` messages.
    """

    TYPE: ClassVar[str] = "samples"
    type: Literal["samples"] = "samples"
    t: NDArray = Field(description="the samples' times (seconds), 1-D float, n entries")
    x: NDArray = Field(description="the raw samples, 2-D: n rows of the same length")
    pose: NDArray | None = Field(
        default=None, description="ground-truth (x, y, θ) of each row, shape (n, 3)"
    )
    seq: int | None = Field(
        default=None, ge=0, description="index of the first row in its stream; row i is seq + i"
    )

    @model_validator(mode="after")
    def _rows(self) -> Samples:
        t, x, pose = self.t, self.x, self.pose
        if t.ndim != 1 or t.dtype.kind != "f" or not 1 <= t.size <= MAX_BATCH:
            raise ValueError(f"t must be 1-D float with 1..{MAX_BATCH} entries, got {t.shape}")
        if not bool(np.isfinite(t).all()):
            raise ValueError("t holds NaN or inf")
        n = t.size
        if x.ndim != 2 or x.shape[0] != n or x.shape[1] == 0:
            raise InvalidSampleError(f"batch x must be ({n}, d) with d > 0, got {x.shape}")
        if x.dtype.kind not in "fiub":
            raise InvalidSampleError(f"sample dtype {x.dtype} is not numeric")
        if x.dtype.kind == "f" and not bool(np.isfinite(x).all()):
            raise InvalidSampleError(f"batch at t={float(t[0])} holds NaN or inf")
        if pose is not None and (
            pose.shape != (n, 3) or pose.dtype.kind != "f" or not bool(np.isfinite(pose).all())
        ):
            raise ValueError(f"pose must be ({n}, 3) finite floats, got {pose.shape}")
        return self


class Event(Message):
    """An event (cluster transition). Into a node on its samples key (pre-computed
    events: ``t, cls, similarity``), and out of it on ``dtem/<m>/<mod>/events``."""

    TYPE: ClassVar[str] = "event"
    type: Literal["event"] = "event"
    t: Time
    cls: int = Field(ge=0, description="cluster (class) id")
    similarity: float = Field(ge=0.0, le=1.0, allow_inf_nan=False)
    pose: Pose | None = None
    sync: dict[str, int] | None = None
    modality: str | None = Field(default=None, description="set by the node that derived it")
    n: int | None = Field(default=None, ge=0, description="event counter of the node")
    created: int | None = Field(default=None, description="receptor created by this event")
    continuity: float | None = None


class Landmark(Message):
    """A manual landmark input (``dtem/<m>/landmarks/samples``): ``s = 1``."""

    TYPE: ClassVar[str] = "landmark"
    type: Literal["landmark"] = "landmark"
    t: Time
    label: Label
    pose: Pose | None = Field(default=None, description="where it was given, evaluation only")


class HypothesisEntry(BaseModel):
    """One entry of an activity list."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: int = Field(ge=0, description="receptor id in the sender's map")
    seq_id: int = Field(ge=0)
    activity: float = Field(allow_inf_nan=False)
    confidence: float | None = Field(
        default=None,
        ge=0.0,
        le=1.0,
        allow_inf_nan=False,
        description="what to threshold: the verification combined with the activity "
        "(the activity where the sender verifies nothing); lists are sorted by it. "
        "Absent from senders before it: then read the activity",
    )
    verified: bool = Field(
        default=False, description="the sender's scan was aligned to this receptor's keyframe"
    )
    offset: Pose | None = Field(
        default=None,
        description="where verified: the sender's current pose (dx, dy, dθ) in the frame of "
        "the receptor's keyframe (metres, radians)",
    )
    sensors: int = Field(default=1, ge=1)
    pose: Pose | None = None
    label: Label | None = Field(
        default=None,
        description="the landmark label of this receptor (lists of a landmark modality)",
    )
    landmark: Label | None = Field(
        default=None,
        description="the strongest landmark label associated with this receptor through "
        "cross edges from a landmark modality's mirrors (ALGORITHM §6)",
    )
    landmark_weight: float | None = Field(
        default=None, allow_inf_nan=False, description="ω of that cross edge"
    )


class ActivityList(Message):
    """The top hypotheses after an event (``dtem/<m>/<mod>/activity``)."""

    TYPE: ClassVar[str] = "activity"
    type: Literal["activity"] = "activity"
    modality: str = Field(min_length=1)
    zid: str = Field(default="", description="Zenoh id of the sending session")
    seq: int = Field(ge=0, description="lists this sender published before this one")
    t: Time = Field(description="time of the event (the sender's stream clock)")
    receptors: int = Field(ge=0, description="the sender's receptor count")
    continuity: float = Field(default=0.0, allow_inf_nan=False)
    hypotheses: list[HypothesisEntry] = Field(max_length=256)

    @model_validator(mode="after")
    def _known(self) -> ActivityList:
        for h in self.hypotheses:
            if h.id >= self.receptors:
                raise UnknownReceptorError(
                    f"activity list {self.modality}#{self.seq} names receptor {h.id}, "
                    f"the sender has {self.receptors}"
                )
        return self


class Prediction(Message):
    """An anticipated event (``dtem/<m>/<mod>/prediction``)."""

    TYPE: ClassVar[str] = "prediction"
    type: Literal["prediction"] = "prediction"
    modality: str
    t: Time
    id: int = Field(ge=0)
    seq_id: int = Field(ge=0)
    cls: int
    activity: float
    kept: bool


class Progress(Message):
    """How far a node is (``dtem/<m>/<mod>/progress``): after every processed input
    while a lock-step feeder drives it, on each change of peers, and as a heartbeat."""

    TYPE: ClassVar[str] = "progress"
    type: Literal["progress"] = "progress"
    modality: str
    zid: str
    samples: int = Field(ge=0, description="inputs processed (accepted or rejected)")
    seq: int | None = Field(default=None, description="`seq` of the last processed sample")
    t: float | None = Field(default=None, description="time of the last processed input")
    lists: int = Field(ge=0, description="activity lists published so far")
    rejected: int = Field(default=0, ge=0)
    queued: int = Field(default=0, ge=0)
    peers: list[str] = Field(default_factory=list, description="live remote modalities")
    storage: bool = Field(default=False, description="a storage matches the node's maps key")
    final: bool = Field(default=False, description="the node is leaving")


class Status(Message):
    """Reply of ``dtem/<m>/<mod>/status``."""

    TYPE: ClassVar[str] = "status"
    type: Literal["status"] = "status"
    mesh: str
    modality: str
    zid: str
    clock: Literal["source", "receipt"]
    uptime: float
    samples: int
    events: int
    lists_out: int
    lists_in: int
    predictions: int
    sample_rate: float = Field(description="samples/s over the last seconds")
    event_rate: float
    rejected: dict[str, int] = Field(description="rejected inputs by reason")
    peers: dict[str, list[str]] = Field(description="live modality -> Zenoh ids")
    peers_seen: list[str] = Field(description="every modality seen since start")
    last_event_t: float | None
    last_sample_t: float | None
    snapshot_age: float | None = Field(description="seconds since the last snapshot put")
    snapshots: int
    restored: bool
    queued: int
    stats: dict[str, Any] = Field(description="the learner's stats()")
    t: float | None = Field(default=None, description="time of the last published list")
    continuity: float | None = Field(default=None, description="continuity after it")
    top: list[HypothesisEntry] = Field(
        default_factory=list,
        description="its hypotheses, best first, with their landmark labels where known",
    )
    labels: dict[str, int] = Field(
        default_factory=dict, description="landmark label -> class (a landmark node)"
    )
    max_delay: float | None = Field(
        default=None,
        description="the learner's max_delay (s): a pause longer than this starts a new run",
    )


class StoreStatus(Message):
    """Reply of ``dtem/<m>/@stores/<zid>/status`` (``dtem store``)."""

    TYPE: ClassVar[str] = "store_status"
    type: Literal["store_status"] = "store_status"
    mesh: str | None = Field(description="the mesh stored, None for every mesh")
    zid: str
    db: str
    uptime: float
    keep: int = Field(description="versions kept per key")
    max_bytes: int | None = Field(description="the database's size limit, if one is set")
    puts: int = Field(description="puts stored since start")
    failed: dict[str, int] = Field(description="puts not stored, by reason (disk_full ...)")
    last_error: str | None
    last_error_at: float | None = Field(description="wall-clock time of it (Unix seconds)")
    queries: int = Field(description="gets answered since start")
    queued: int = Field(description="puts and gets waiting for the writer")


class MapSummary(Message):
    """Reply of ``dtem/<m>/<mod>/map?format=summary``."""

    TYPE: ClassVar[str] = "map_summary"
    type: Literal["map_summary"] = "map_summary"
    modality: str
    t: float | None
    stats: dict[str, Any]


class SnapshotHeader(BaseModel):
    """What a snapshot is, readable without loading the learner."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    format: Literal["dtem-map"] = "dtem-map"
    version: int = 1
    mesh: str
    modality: str
    t: float | None = Field(description="time of the last input (stream clock)")
    created: float = Field(description="wall-clock time of the snapshot (Unix seconds)")
    params: dict[str, Any]
    counts: dict[str, Any] = Field(description="the learner's stats()")
    samples: int = Field(default=0, ge=0)
    labels: dict[str, int] = Field(default_factory=dict, description="landmark label -> class")
    remote_labels: dict[str, dict[str, str]] = Field(
        default_factory=dict,
        description="landmark labels learned from other modalities' activity lists: "
        "modality -> {receptor id (decimal): label}",
    )


class Snapshot(Message):
    """A persisted map (``dtem/<m>/maps/<mod>``): header plus the learner's bytes."""

    TYPE: ClassVar[str] = "snapshot"
    type: Literal["snapshot"] = "snapshot"
    header: SnapshotHeader
    learner: bytes = Field(description="Learner.to_bytes()")


MESSAGE_TYPES: dict[str, type[Message]] = {
    m.TYPE: m
    for m in (
        Sample,
        Samples,
        Event,
        Landmark,
        ActivityList,
        Prediction,
        Progress,
        Status,
        StoreStatus,
        MapSummary,
        Snapshot,
    )
}

# --------------------------------------------------------------------- codec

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


# --------------------------------------------------------------------- JSON Schema


def json_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schema of every message, by file name (``sample.schema.json`` ...)."""
    out: dict[str, dict[str, Any]] = {}
    for name, cls in MESSAGE_TYPES.items():
        schema = cls.model_json_schema()
        schema["$id"] = f"https://dtem.invalid/schemas/v{SCHEMA_VERSION}/{name}.schema.json"
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        out[f"{name}.schema.json"] = schema
    return out


def _render(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write_json_schemas(directory: str | Path) -> list[Path]:
    """Write :func:`json_schemas` into ``directory``; return the files written."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    written = []
    for name, schema in json_schemas().items():
        p = d / name
        p.write_text(_render(schema), encoding="utf-8")
        written.append(p)
    return written


def check_json_schemas(directory: str | Path) -> list[str]:
    """Names of the schema files in ``directory`` that differ from the models (or are
    missing, or are left over)."""
    d = Path(directory)
    want = {name: _render(s) for name, s in json_schemas().items()}
    drift = [
        name
        for name, text in want.items()
        if not (d / name).is_file() or (d / name).read_text(encoding="utf-8") != text
    ]
    drift += sorted(p.name for p in d.glob("*.schema.json") if p.name not in want)
    return drift
