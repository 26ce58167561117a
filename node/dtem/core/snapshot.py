"""Snapshot codec: a learner's state as one msgpack document, restored bit for bit.

:func:`encode` takes a :class:`~.state.LearnerState` (``Learner.state()``)
and :func:`decode` gives one back, checked; ``Learner.from_state`` builds
the learner. The codec never sees a learner's attributes.

Layout (msgpack map)::

    {"format": "dtem.map", "version": 2,
     "header": {"modality", "time", "params", "counts", "remote_modalities"},
     "body": <bin: msgpack map of named arrays and scalars>,
     "crc32": <crc32 of body>}

Arrays in the body are ``{"dtype": str, "shape": [..], "data": <bin>}``
(little-endian). The header can be read without the body
(:func:`read_header`), e.g. to list maps. Only the live part of each array
is stored; capacities are not part of the state, nor are the class blocks,
which are rebuilt from the receptors' classes. Receptors are ``rf`` (rows:
activity, stimulation, trigger time, creation pose x, y, θ) and ``ri`` (rows
in the order of ``graph.SNAPSHOT_RI``), edges ``ef`` and ``ei`` (``graph``'s
``EF_*`` and ``EI_*`` order). Version 2 dropped the class
linked list of version 1 (``RI_NEXT_CLS``, receptor row 9, and ``cls_tab``);
version 1 snapshots are still read. Version 3 adds ``"recognition"`` to the
body where the modality verifies (docs/algorithm.md, change 6): the
keyframes' arrays (receptor ids, creation times, float16 ranges,
descriptors), the receptors' creation times ``born`` and the places being
followed ``track``, and (since change 12, absent before) the place
confirmed last, ``anchor``; versions 1 and 2 load without keyframes (their
parameters have no recognition, so the restored map verifies nothing, as
when it was saved).

Errors: :class:`~.errors.SnapshotVersionError` for another format or
version, :class:`~.errors.CorruptSnapshotError` for truncated or damaged bytes
and for any field :mod:`.snapshot_check` finds out of range (checked before a
kernel reads it: a checksum says the bytes are the ones written, not that a
learner wrote them).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgpack
import numpy as np

from . import graph as g
from .errors import CorruptSnapshotError, SnapshotVersionError
from .params import Params
from .snapshot_check import check
from .state import LearnerState, RecognitionState
from .types import SNAPSHOT_FORMAT

__all__ = ["FORMAT", "VERSION", "damage_is_corruption", "decode", "encode", "read_header"]

FORMAT = SNAPSHOT_FORMAT
VERSION = 3
READABLE = (1, 2, 3)
_V1_RI_NEXT_CLS = 9


def _arr(a: np.ndarray) -> dict[str, Any]:
    a = np.ascontiguousarray(a)
    return {
        "dtype": a.dtype.newbyteorder("<").str,
        "shape": list(a.shape),
        "data": a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes(),
    }


def _unarr(d: Any, name: str) -> np.ndarray:
    try:
        dtype = np.dtype(d["dtype"])
        shape = tuple(int(s) for s in d["shape"])
        if dtype.kind not in "fiu" or dtype.itemsize > 8 or min(shape, default=0) < 0:
            raise ValueError(f"dtype {dtype} or shape {shape} is not a snapshot array's")
        a = np.frombuffer(d["data"], dtype=dtype)
        return a.reshape(shape).astype(dtype.newbyteorder("="))
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptSnapshotError(f"snapshot array {name!r} is damaged: {exc}") from exc


def encode(state: LearnerState) -> bytes:
    """The snapshot of a learner's state (:meth:`~.learner.Learner.state`)."""
    body_state: dict[str, Any] = {}
    rec = state.recognition
    if rec is not None:
        kf = rec.keyframes
        body_state["recognition"] = {
            "keyframes": None if kf is None else {k: _arr(v) for k, v in kf.items()},
            "beams": rec.beams,
            "born": _arr(rec.born),
            "track": list(rec.track),
            "anchor": None if rec.anchor is None else list(rec.anchor),
        }
    body = msgpack.packb(
        {
            **body_state,
            "arrays": {k: _arr(v) for k, v in state.arrays.items()},
            "remote_index": state.remote_index,
            "sample_dim": state.sample_dim,
            "clusterer_dim": state.clusterer_dim,
            "last_time": state.last_time,
            "samples": state.samples,
        },
        use_bin_type=True,
    )
    header = {
        "modality": state.modality,
        "time": state.last_time,
        "params": state.params.model_dump(mode="json"),
        "counts": state.counts,
        "remote_modalities": state.remote_modalities,
    }
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "header": header,
        "body": body,
        "crc32": zlib.crc32(body),
    }
    return msgpack.packb(doc, use_bin_type=True)  # type: ignore[no-any-return]


def _outer(data: bytes) -> dict[str, Any]:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise CorruptSnapshotError(f"snapshot must be bytes, got {type(data).__name__}")
    try:
        doc = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise CorruptSnapshotError(f"snapshot is truncated or not msgpack: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise SnapshotVersionError(f"not a dtem map snapshot (format {got!r})")
    if doc.get("version") not in READABLE:
        raise SnapshotVersionError(
            f"snapshot version {doc.get('version')!r} is not readable by this build "
            f"(reads versions {', '.join(map(str, READABLE))})"
        )
    if not isinstance(doc.get("header"), dict) or not isinstance(doc.get("body"), bytes):
        raise CorruptSnapshotError("snapshot lacks its header or body")
    return doc


def read_header(data: bytes) -> dict[str, Any]:
    """The snapshot's header (modality, time, params, counts) without its arrays."""
    return dict(_outer(data)["header"])


@contextmanager
def damage_is_corruption() -> Iterator[None]:
    """Turn what damaged content raises while a state is read or a learner is
    built from it into a :class:`~.errors.CorruptSnapshotError`."""
    try:
        yield
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        if isinstance(exc, CorruptSnapshotError | SnapshotVersionError):
            raise
        raise CorruptSnapshotError(f"snapshot content is damaged: {exc}") from exc


def decode(data: bytes) -> LearnerState:
    """The learner's state in a snapshot, every field checked
    (:mod:`.snapshot_check`) before a kernel can read it."""
    doc = _outer(data)
    body = doc["body"]
    if zlib.crc32(body) != doc.get("crc32"):
        raise CorruptSnapshotError("snapshot checksum mismatch: the map is damaged")
    header = doc["header"]
    with damage_is_corruption():
        params = Params.model_validate(header["params"])
        modality = str(header["modality"])
        state = msgpack.unpackb(body, raw=False, strict_map_key=False)
        arrays = {k: _unarr(v, k) for k, v in state["arrays"].items()}
        if doc["version"] == 1:
            arrays["ri"] = np.delete(arrays["ri"], _V1_RI_NEXT_CLS, axis=0)
        check(arrays, state, params, modality, doc["version"])
        if arrays["rf"].shape[0] != len(g.SNAPSHOT_RF) + 3:  # the fields, then the pose
            raise CorruptSnapshotError("snapshot receptor arrays have the wrong shape")
        recognition = None
        if params.modality(modality).recognition is not None:
            recognition = _recognition(state.get("recognition"), arrays)
        return LearnerState(
            modality=modality,
            params=params,
            arrays=arrays,
            remote_index={str(k): int(v) for k, v in state["remote_index"].items()},
            sample_dim=state["sample_dim"],
            clusterer_dim=state["clusterer_dim"],
            last_time=state["last_time"],
            samples=int(state["samples"]),
            counts=dict(counts) if isinstance(counts := header.get("counts"), dict) else {},
            recognition=recognition,
            members_counted=doc["version"] != 1,  # an unused slot in version 1
        )


def _recognition(saved: Any, arrays: dict[str, np.ndarray]) -> RecognitionState | None:
    """Keyframes and tracking state of a version-3 body (None before)."""
    if saved is None:
        return None  # an older map: its parameters verified nothing
    if not isinstance(saved, dict):
        raise CorruptSnapshotError("snapshot recognition state is damaged")
    born = _unarr(saved["born"], "born")
    track = saved["track"]
    nlocal = int(arrays["gs"][g.G_NLOCAL])
    if born.ndim != 1 or born.dtype != np.float64:
        raise CorruptSnapshotError("snapshot receptor creation times are damaged")
    if not isinstance(track, list) or not all(_is_id(r) and 0 <= r < nlocal for r in track):
        raise CorruptSnapshotError("snapshot tracked places are not receptors of the map")
    kf = None
    if saved["keyframes"] is not None:
        kf = {k: _unarr(v, f"keyframes.{k}") for k, v in saved["keyframes"].items()}
        if kf["receptor"].size and int(kf["receptor"].max()) >= nlocal:
            raise CorruptSnapshotError("snapshot keyframes name receptors the map lacks")
    beams = None
    if kf is not None:
        beams, ranges = saved["beams"], kf["ranges"]
        # the keyframes' own width: a bare count could ask for any allocation
        if not isinstance(beams, int) or ranges.ndim != 2 or beams != ranges.shape[1]:
            raise CorruptSnapshotError("snapshot keyframe width does not fit its scans")
    anchor = _anchor(saved.get("anchor"), nlocal)  # absent before change 12
    return RecognitionState(kf, beams, born, list(track), anchor)


def _is_id(x: object) -> bool:
    """A receptor id as msgpack gives it: an int, and not a bool (True is 1 to Python)."""
    return isinstance(x, int) and not isinstance(x, bool)


def _anchor(saved: Any, nlocal: int) -> tuple[int, float, float] | None:
    """The place confirmed last: ``[receptor, time, confidence]`` or None."""
    if saved is None:
        return None
    if (
        not isinstance(saved, list)
        or len(saved) != 3
        or not _is_id(saved[0])
        or not 0 <= saved[0] < nlocal
        or not all(isinstance(x, float) and math.isfinite(x) for x in saved[1:])
        or not 0.0 <= saved[2] <= 1.0
    ):
        raise CorruptSnapshotError("snapshot route anchor is not a confirmed place of the map")
    return saved[0], saved[1], saved[2]
