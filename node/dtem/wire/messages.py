"""The wire messages as pydantic models, one class per ``type`` tag."""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from dtem.core.errors import InvalidSampleError
from dtem.core.types import Pose

from .errors import UnknownReceptorError
from .fields import Label, NDArray, Time

__all__ = [
    "MAX_BATCH",
    "MAX_PAYLOAD",
    "MESSAGE_TYPES",
    "SCHEMA_VERSION",
    "ActivityList",
    "Event",
    "HypothesisEntry",
    "Landmark",
    "MapSummary",
    "Message",
    "Prediction",
    "Progress",
    "Sample",
    "Samples",
    "Snapshot",
    "SnapshotHeader",
    "Status",
    "StoreStatus",
]

SCHEMA_VERSION = 1
"""Version of every message defined here; bumped on any incompatible change."""

MAX_PAYLOAD = 4 * 1024 * 1024
"""Default upper bound in bytes of one message on an input key (snapshots excepted)."""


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
    sync: dict[str, int] | None = Field(
        default=None,
        description="lock-step replay: before this landmark, apply this many activity lists "
        "of each named modality (as a sample's `sync`)",
    )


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
        description="what to threshold: the verification combined with the activity, "
        "calibrated to the share of such answers that are right (docs/algorithm.md "
        "change 16; the activity where the sender verifies nothing); lists are sorted "
        "by it. Absent from senders before it: then read the activity",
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

    format: Literal["dtem.map"] = Field(
        default="dtem.map", description="dtem.core.types.SNAPSHOT_FORMAT"
    )
    version: int = Field(default=1, description="version of this header")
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

    @field_validator("format", mode="before")
    @classmethod
    def _legacy_name(cls, value: object) -> object:
        # headers stored before the two snapshot names became one
        return "dtem.map" if value == "dtem-map" else value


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
